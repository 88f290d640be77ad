"""L-BFGS within a budget of cost evaluations, recording the best point at each budget of one run.

Limited-memory BFGS (Nocedal 1980; Liu & Nocedal 1989): the two-loop
recursion over the last ``memory`` steps and gradient changes, the initial
inverse Hessian scaled by ``s.y / y.y``, and a backtracking line search on
the Armijo condition (each cut to the minimiser of the quadratic through
``f(0)``, ``f'(0)`` and ``f(alpha)``, kept within ``[0.1, 0.5] alpha``). A
pair with ``s.y <= 0`` is not kept (it would spoil positive definiteness). A
line search along the quasi-Newton direction that finds no decrease is
followed by one along steepest descent; one along steepest descent that finds
none ends the run (repeating it would spend the same evaluations again).

Written for this use rather than taken from scipy's L-BFGS-B: every
evaluation is counted against the budget (a line search's too), and the
recursion costs ``4 memory n`` multiply-adds, small beside one evaluation
(scipy's bounded version adds a fixed cost per call, of an evaluation's
order at a pupil's size). The point
recorded at budget ``k`` is exactly what a run stopped after ``k``
evaluations returns, so one run serves every budget.
"""

from __future__ import annotations

from collections import deque
from typing import Callable

import numpy as np

#: Armijo's sufficient-decrease constant.
C1 = 1e-4
#: Most step cuts in one line search.
MAX_CUTS = 12
#: Converged: an accepted step lowered the cost by less than this fraction of it.
FTOL = 1e-12


class _Counted:
    """The objective, counting evaluations, keeping the best point and recording it at the budgets."""

    def __init__(self, objective, budgets):
        self.objective, self.budgets, self.last = objective, set(budgets), max(budgets)
        self.n, self.f_best, self.x_best, self.records = 0, np.inf, None, {}

    @property
    def spent(self) -> bool:
        return self.n >= self.last

    def __call__(self, x):
        f, g = self.objective(x)
        self.n += 1
        if np.isfinite(f) and f < self.f_best:
            self.f_best, self.x_best = f, x.copy()
        if self.n in self.budgets:
            self.records[self.n] = self.x_best.copy()
        return f, np.asarray(g, dtype=np.float64)


def _direction(g, pairs):
    """``-H g`` by the two-loop recursion over ``pairs`` of ``(s, y, 1 / y.s)``."""
    q = g.copy()
    alphas = []
    for s, y, rho in reversed(pairs):
        a = rho * float(s @ q)
        q -= a * y
        alphas.append(a)
    if pairs:
        s, y, rho = pairs[-1]
        q *= float(s @ y) / float(y @ y)
    for (s, y, rho), a in zip(pairs, reversed(alphas)):
        q += (a - rho * float(y @ q)) * s
    return -q


def quadratic_cut(f0: float, slope: float, alpha: float, f_alpha: float) -> float:
    """The step minimising the quadratic through ``f(0) = f0``, ``f'(0) = slope`` (< 0) and ``f(alpha)``,
    kept within ``[0.1, 0.5] alpha``; ``alpha / 2`` where that quadratic has no minimum (or ``f(alpha)`` is
    not finite).

    The quadratic is ``f0 + slope t + c t**2`` with ``c = (f_alpha - f0 - slope alpha) / alpha**2``; its
    minimiser is ``-slope / (2 c) = -slope alpha**2 / (2 (f_alpha - f0 - slope alpha))``.
    """
    denom = 2 * (f_alpha - f0 - slope * alpha)
    cut = -slope * alpha * alpha / denom if np.isfinite(f_alpha) and denom > 0 else 0.5 * alpha
    return float(np.clip(cut, 0.1 * alpha, 0.5 * alpha))


def minimize_within(objective: Callable, x0: np.ndarray, budgets, memory: int = 10,
                    first_step: float = 0.1, known: tuple | None = None) -> tuple[list, list]:
    """Minimise ``objective`` (``x -> (f, grad)``) by L-BFGS from ``x0``, at most ``max(budgets)`` evaluations.

    Parameters
    ----------
    objective : callable
        ``x (float64, (n,)) -> (float, ndarray (n,))``; one call is one evaluation.
    x0 : ndarray, shape (n,)
        Start; its own evaluation is the first one.
    budgets : sequence of int
        Increasing evaluation counts at which to record the best point so far (>= 1).
    memory : int
        Correction pairs kept (L-BFGS's ``m``).
    first_step : float
        Largest change of any variable on the first (steepest-descent) step, in the variable's unit
        (0.1 rad for a phase).
    known : (float, ndarray), optional
        ``objective(x0)`` already evaluated (and counted) by the caller: not evaluated again, and the
        budgets count only the evaluations after it.

    Returns
    -------
    points : list of ndarray
        The best point after each budget.
    spent : list of int
        Evaluations spent at each budget: the budget, or fewer where the method stopped first
        (a zero gradient, a step that lowered the cost by less than :data:`FTOL` of it, or a line search along
        steepest descent that found no decrease), in which case the point is the final best.
    """
    budgets = sorted(int(b) for b in budgets)
    fun = _Counted(objective, budgets)
    x = np.asarray(x0, dtype=np.float64).copy()
    if known is None:
        f, g = fun(x)
    else:
        f, g = float(known[0]), np.asarray(known[1], dtype=np.float64)
        fun.f_best, fun.x_best = f, x.copy()
    pairs: deque = deque(maxlen=int(memory))
    while not fun.spent:
        gnorm = float(np.max(np.abs(g))) if g.size else 0.0
        if gnorm == 0 or not np.isfinite(gnorm):
            break
        if pairs:
            p = _direction(g, list(pairs))
            alpha = 1.0
        else:
            p, alpha = -g, first_step / gnorm
        slope = float(g @ p)
        if slope >= 0:                       # not a descent direction: restart from steepest descent
            pairs.clear()
            p, alpha, slope = -g, first_step / gnorm, -float(g @ g)
        steepest = not pairs
        accepted = False
        for _ in range(MAX_CUTS):
            if fun.spent:
                break
            x_new = x + alpha * p
            f_new, g_new = fun(x_new)
            if np.isfinite(f_new) and f_new <= f + C1 * alpha * slope:
                accepted = True
                break
            alpha = quadratic_cut(f, slope, alpha, f_new)
        if not accepted:
            if steepest or fun.spent:
                break
            pairs.clear()                    # the next search goes along steepest descent
            continue
        converged = f - f_new <= FTOL * abs(f)
        s, yv = x_new - x, g_new - g
        sy = float(s @ yv)
        if sy > 1e-12 * float(yv @ yv):
            pairs.append((s, yv, 1.0 / sy))
        x, f, g = x_new, f_new, g_new
        if converged:
            break
    points, spent = [], []
    for b in budgets:
        if b in fun.records:
            points.append(fun.records[b])
            spent.append(b)
        else:
            points.append(fun.x_best.copy())
            spent.append(fun.n)
    return points, spent


__all__ = ["minimize_within", "quadratic_cut"]
