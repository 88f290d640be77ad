"""``gs``: the paper's Gerchberg–Saxton, unchanged, then unwrapping.

Variable: the wrapped pupil phase (GS's estimate of iteration ``k`` is its
step-2 pupil phase); budget ``k`` is ``k`` iterations, four FFTs each but the
last's propagation, which the certificate's takes.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.reconstruct.solvers.costs import gs_run_cost
from pipeline.reconstruct.solvers.solver import Solver, tick
from pipeline.reconstruct.unwrap import unwrap_phase


class GS(Solver):
    """The paper's GS (:class:`pipeline.reconstruct.gs.GerchbergSaxton`) at each budget, unwrapped."""

    name = "gs"
    variable = "wrapped pupil phase"
    unwraps = True
    warm_starts = (False, "detector", "predicted")
    focal_plane = True
    defaults: dict = {}

    def _solve(self, meas, budgets, starts):
        wrapped = self.gs_phases(meas.for_gs(self.gs.energy), budgets, meas.support, starts)   # (n_budgets, B, P, P)
        cost = np.broadcast_to(np.array([gs_run_cost(b) for b in budgets])[:, None], wrapped.shape[:2])
        return self.unwrap(wrapped), cost

    def frame(self, image, budget, unit="relative", photons=np.inf, read_noise=0.0, start=None, clock=None,
              return_start=False, focal_amplitude=None, focal_support=None):
        """One loop frame (:meth:`Solver.frame`): ``budget`` GS iterations (f-GS with ``focal_amplitude``, the
        focal camera's sqrt intensity on ``focal_support``), then the unwrapping, timed apart; the phase in
        float64 as the unwrapping gives it, GS's iterations as the cost. GS scales each frame to the pupil's
        energy itself: the frame's unit and flux do not enter."""
        kw = {} if focal_amplitude is None else dict(focal_amplitude=focal_amplitude, focal_support=focal_support)
        t0 = time.perf_counter()
        out = self.gs.reconstruct(image, n_iter=int(budget), start=start, return_start=return_start, **kw)
        wrapped, end = out if return_start else (out, None)
        t0 = tick(clock, "reconstruction", t0)
        phase = unwrap_phase(wrapped, self.model.pupil, self.unwrap_method)
        tick(clock, "unwrap", t0)
        return phase, int(budget), end


__all__ = ["GS"]
