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
from pipeline.reconstruct.solvers.base import AmplitudeCost, PupilPhaseObjective, detector_amplitude
from pipeline.reconstruct.solvers.lbfgs import minimize_within
from pipeline.reconstruct.solvers.solver import Solver


def handoffs(budgets, handoff: int, fraction: float) -> dict:
    """``{h: [budgets]}``: the GS iterations each budget hands off after (budgets sharing one run)."""
    out: dict = {}
    for b in budgets:
        h = max(1, min(int(handoff), int(np.floor(fraction * b))))
        out.setdefault(min(h, b), []).append(b)
    return out


def check_handoff(solver: Solver) -> None:
    """Refuse a solver's impossible ``handoff``, ``handoff_fraction`` or ``memory`` (the GS hand-off and L-BFGS)."""
    o = solver.options
    if int(o["handoff"]) != o["handoff"] or o["handoff"] < 1:
        solver._refuse("handoff", "GS iterations before L-BFGS must be an integer >= 1")
    if not 0 < o["handoff_fraction"] <= 1:
        solver._refuse("handoff_fraction", "must be in (0, 1]")
    if int(o["memory"]) != o["memory"] or o["memory"] < 1:
        solver._refuse("memory", "must be an integer >= 1")


class GSQuasiNewton(Solver):
    """GS for the hand-off, then L-BFGS on the detector amplitude cost over the pupil-pixel phase."""

    name = "gs_qn"
    variable = "pupil-pixel phase (wrapped at the hand-off)"
    unwraps = True
    defaults = {"handoff": 20, "handoff_fraction": 0.8, "memory": 10}

    def _check_options(self):
        check_handoff(self)

    def _solve(self, frames, budgets, support, starts, flux):
        o = self.options
        groups = handoffs(budgets, o["handoff"], o["handoff_fraction"])
        hs = sorted(groups)
        wrapped = self.gs_phases(frames, hs, support, starts)              # (len(hs), B, P, P)
        a_pupil = np.asarray(self.gs.pupil_amplitude)
        prop = Propagation(self.model, self.gs.fft)
        objective = PupilPhaseObjective(prop, a_pupil)
        inside = objective.inside
        amp = detector_amplitude(frames, self.gs.energy, self.model.real_dtype, support)
        p = self.model.n_pupil
        out = np.zeros((len(budgets), frames.shape[0], p, p), np.float64)
        cost = np.zeros((len(budgets), frames.shape[0]))
        where = {b: i for i, b in enumerate(budgets)}
        for f in range(frames.shape[0]):
            objective.cost = AmplitudeCost(amp[f], support)
            for j, h in enumerate(hs):
                evals = [b - h for b in groups[h]]
                x0 = wrapped[j, f][inside].astype(np.float64)
                if evals[-1] == 0:
                    points, spent = [x0] * len(evals), [0] * len(evals)
                else:
                    positive = [e for e in evals if e > 0]
                    pts, sp = minimize_within(objective, x0, positive, int(o["memory"]))
                    got = dict(zip(positive, zip(pts, sp)))
                    points = [got[e][0] if e > 0 else x0 for e in evals]
                    spent = [got[e][1] if e > 0 else 0 for e in evals]
                for b, x, s in zip(groups[h], points, spent):
                    out[where[b], f][inside] = x
                    cost[where[b], f] = h + s
        return self.unwrap(np.angle(np.exp(1j * out)) * inside), cost


__all__ = ["GSQuasiNewton", "check_handoff", "handoffs"]
