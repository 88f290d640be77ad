"""The GS hand-off and the L-BFGS refinement after it, shared by ``gs_qn`` and ``ml``.

A budget ``b`` spends ``h = max(1, min(handoff, floor(handoff_fraction b)))``
GS iterations, then ``b - h`` evaluations of a cost and its gradient. Budgets
with the same ``h`` share one GS run and one L-BFGS run
(:func:`~pipeline.reconstruct.solvers.lbfgs.minimize_within` records every
budget), and the point of each budget is what a run stopped at that budget
returns, its evaluations counted the same way.

Several candidate starts (``ml``: GS after ``h`` iterations and after one) are
each evaluated, counted against the budget, and the lowest-cost one is kept;
a budget too small to evaluate them all starts from the first, as a run of
that budget alone would.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.solvers.lbfgs import minimize_within


def handoffs(budgets, handoff: int, fraction: float) -> dict:
    """``{h: [budgets]}``: the GS iterations each budget hands off after (budgets sharing one run)."""
    out: dict = {}
    for b in budgets:
        h = max(1, min(int(handoff), int(np.floor(fraction * b))))
        out.setdefault(min(h, b), []).append(b)
    return out


def check_handoff(solver) -> None:
    """Refuse a solver's impossible ``handoff``, ``handoff_fraction`` or ``memory`` (the GS hand-off and L-BFGS)."""
    o = solver.options
    if int(o["handoff"]) != o["handoff"] or o["handoff"] < 1:
        solver._refuse("handoff", "GS iterations before L-BFGS must be an integer >= 1")
    if not 0 < o["handoff_fraction"] <= 1:
        solver._refuse("handoff_fraction", "must be in (0, 1]")
    if int(o["memory"]) != o["memory"] or o["memory"] < 1:
        solver._refuse("memory", "must be an integer >= 1")


def refine(objective, h: int, budgets, candidates, memory: int) -> list[tuple[np.ndarray, int]]:
    """``[(point, evaluations)]`` per budget of one hand-off ``h``: L-BFGS within ``b - h`` evaluations.

    Parameters
    ----------
    objective : callable
        ``x -> (f, grad)``: one call is one evaluation (one iteration-equivalent here).
    h : int
        GS iterations before the hand-off (already spent; not counted here).
    budgets : sequence of int
        Increasing budgets (iteration-equivalents) that hand off after ``h``.
    candidates : sequence of ndarray
        Starts (float64); with more than one, each is evaluated and the lowest-cost kept.
    memory : int
        L-BFGS's correction pairs.

    Returns
    -------
    list
        Per budget, the point and the evaluations it spent (<= ``b - h``).
    """
    evals = [int(b) - int(h) for b in budgets]
    first = np.asarray(candidates[0], np.float64)
    n_c = len(candidates)
    out: dict = {}
    small = {e for e in evals if e == 0 or (n_c > 1 and e < n_c)}
    for e in sorted(small):               # too small to choose: from the first start, as a run of e alone
        out[e] = (first, 0) if e == 0 else _lbfgs(objective, first, [e], memory)[e]
    rest = [e for e in evals if e not in out]
    if rest:
        known, spent0 = None, 0
        x0 = first
        if n_c > 1:
            values = [objective(np.asarray(c, np.float64)) for c in candidates]
            best = int(np.argmin([v[0] for v in values]))
            x0, known, spent0 = np.asarray(candidates[best], np.float64), values[best], n_c
        left = [e - spent0 for e in rest]
        got = _lbfgs(objective, x0, [v for v in left if v > 0], memory, known)
        for e, v in zip(rest, left):
            x, s = got.get(v, (x0, 0))
            out[e] = (x, s + spent0)
    return [out[e] for e in evals]


def _lbfgs(objective, x0, evals, memory, known=None) -> dict:
    if not evals:
        return {}
    points, spent = minimize_within(objective, x0, evals, int(memory), known=known)
    return dict(zip(evals, zip(points, spent)))


__all__ = ["check_handoff", "handoffs", "refine"]
