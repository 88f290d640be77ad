"""``gs``: the paper's Gerchberg–Saxton, unchanged, then unwrapping.

Variable: the wrapped pupil phase (GS's estimate of iteration ``k`` is its
step-2 pupil phase); budget ``k`` is ``k`` iterations, four FFTs each.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.solvers.solver import Solver


class GS(Solver):
    """The paper's GS (:class:`pipeline.reconstruct.gs.GerchbergSaxton`) at each budget, unwrapped."""

    name = "gs"
    variable = "wrapped pupil phase"
    unwraps = True
    defaults: dict = {}

    def _solve(self, frames, budgets, support, starts, flux):
        wrapped = self.gs_phases(frames, budgets, support, starts)          # (n_budgets, B, P, P)
        cost = np.broadcast_to(np.asarray(budgets, float)[:, None], wrapped.shape[:2])
        return self.unwrap(wrapped), cost


__all__ = ["GS"]
