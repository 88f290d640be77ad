"""``gs_qn``: GS, then L-BFGS on the amplitude cost through the same model.

Variable: the phase of each pupil pixel (wrapped at the hand-off, moved
continuously by L-BFGS: the cost is 2 pi periodic per pixel, so it is
unwrapped afterwards like GS's). Cost: ``C = 1/2 sum (|D A e^{i phi}| - sqrt(I))**2``,
the amplitude cost whose alternating projection GS is (Fienup 1982's
error-reduction is steepest descent on it); its gradient
``-Im(conj(psi) D^H P_a(E))`` costs one forward and one back-propagation,
one iteration-equivalent, as one GS iteration.

Why a hand-off: from a flat phase L-BFGS falls into local minima at large
phases, where GS's projections do not; after GS has found the basin,
L-BFGS's curvature model converges where GS's fixed step crawls. Budget ``b``
spends ``h = min(handoff, floor(handoff_fraction * b))`` GS iterations and
``b - h`` cost evaluations.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.costs import AmplitudeCost, PupilPhaseObjective, detector_amplitude, gs_run_cost
from pipeline.reconstruct.solvers.handoff import check_handoff, handoffs, refine
from pipeline.reconstruct.solvers.solver import Solver


class GSQuasiNewton(Solver):
    """GS for the hand-off, then L-BFGS on the detector amplitude cost over the pupil-pixel phase."""

    name = "gs_qn"
    variable = "pupil-pixel phase (wrapped at the hand-off)"
    unwraps = True
    defaults = {"handoff": 20, "handoff_fraction": 0.8, "memory": 10}

    def _check_options(self):
        check_handoff(self)

    def _solve(self, meas, budgets, starts):
        o = self.options
        groups = handoffs(budgets, o["handoff"], o["handoff_fraction"])
        hs = sorted(groups)
        frames = meas.for_gs(self.gs.energy)
        wrapped = self.gs_phases(frames, hs, meas.support, starts)          # (len(hs), B, P, P)
        prop = Propagation(self.model, self.gs.fft, separable=self.gs.separable)
        objective = PupilPhaseObjective(prop, np.asarray(self.gs.pupil_amplitude))
        inside = objective.inside
        amp = detector_amplitude(frames, self.gs.energy, self.model.real_dtype, meas.support)
        p = self.model.n_pupil
        out = np.zeros((len(budgets), frames.shape[0], p, p), np.float64)
        cost = np.zeros((len(budgets), frames.shape[0]))
        where = {b: i for i, b in enumerate(budgets)}
        for f in range(frames.shape[0]):
            objective.cost = AmplitudeCost(amp[f], meas.support)
            for j, h in enumerate(hs):
                x0 = wrapped[j, f][inside].astype(np.float64)
                for b, (x, s) in zip(groups[h], refine(objective, h, groups[h], [x0], o["memory"])):
                    out[where[b], f][inside] = x
                    cost[where[b], f] = gs_run_cost(h) + s
        return self.unwrap(np.angle(np.exp(1j * out)) * inside), cost


__all__ = ["GSQuasiNewton"]
