"""``gs``: the paper's Gerchberg–Saxton, unchanged, then unwrapping.

Variable: the wrapped pupil phase (GS's estimate of iteration ``k`` is its
step-2 pupil phase); budget ``k`` is ``k`` iterations, four FFTs each but the
last's propagation, which the certificate's takes.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.solvers.base import gs_run_cost
from pipeline.reconstruct.solvers.solver import Solver


class GS(Solver):
    """The paper's GS (:class:`pipeline.reconstruct.gs.GerchbergSaxton`) at each budget, unwrapped."""

    name = "gs"
    variable = "wrapped pupil phase"
    unwraps = True
    defaults: dict = {}

    def _solve(self, meas, budgets, starts):
        wrapped = self.gs_phases(meas.for_gs(self.gs.energy), budgets, meas.support, starts)   # (n_budgets, B, P, P)
        cost = np.broadcast_to(np.array([gs_run_cost(b) for b in budgets])[:, None], wrapped.shape[:2])
        return self.unwrap(wrapped), cost


__all__ = ["GS"]
