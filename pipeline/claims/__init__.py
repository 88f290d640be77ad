"""The paper's claims, each judged against a study's ``summary.json``.

A claim names the summary numbers it reads, states its tolerance in words
and computes its verdict from those numbers: nothing is typed by hand after
a run. A study's claims and the paper's targets for it are
``pipeline/claims/<study>.py``'s ``CLAIMS`` and ``PAPER`` (its declaration
passes them on: ``Study(paper=..., claims=...)``); this module holds what they
share. Like the figures, they read stored data only (a summary). Verdicts:

- ``✔`` reproduced: within the tight tolerance;
- ``≈`` within tolerance: the looser one (or reproduced only at a reduced
  scale, e.g. 1000 iterations where the paper ran 4000);
- ``✘`` not reproduced;
- ``—`` not run: the study's summary, or the number the claim reads, is
  missing.

Tolerances are what a reader of the paper's figures can tell apart: one
grid step of the tested amplitudes, ±15 % on a ratio read off a log plot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

REPRODUCED, WITHIN, NOT_REPRODUCED, NOT_RUN = "✔", "≈", "✘", "—"
VERDICTS = {REPRODUCED: "reproduced", WITHIN: "within tolerance", NOT_REPRODUCED: "not reproduced",
            NOT_RUN: "not run"}


class Missing(LookupError):
    """A number a claim reads is not in the summary."""


class NothingMeasured(Missing):
    """The numbers a claim compares are all zero: the run measured nothing to judge (e.g. a range on one level)."""


def at_least_twice(a: float, b: float, what: str) -> str:
    """``✔`` where ``a >= 2 b``, ``≈`` where ``a > b``, else ``✘``, for two non-negative numbers (ranges,
    fractions); :class:`NothingMeasured`, naming ``what``, where both are 0 (``0 >= 2 × 0`` proves nothing)."""
    if a == 0 and b == 0:
        raise NothingMeasured(f"{what}: both 0")
    return REPRODUCED if a >= 2 * b else WITHIN if a > b else NOT_REPRODUCED


@dataclass(frozen=True)
class Claim:
    """One claim of the paper.

    ``judge(summary)`` returns ``(verdict, ours)``: the verdict and our
    number(s) as text; it raises :class:`Missing` when the summary lacks a
    number it needs.
    """

    study: str
    claim: str
    paper: str
    tolerance: str
    judge: Callable[[dict], tuple[str, str]]


@dataclass(frozen=True)
class Row:
    """A judged claim."""

    study: str
    claim: str
    paper: str
    ours: str
    tolerance: str
    verdict: str


def get(summary: dict, *path) -> Any:
    """``summary[path[0]][path[1]]...``; :class:`Missing` names the path when a key is absent."""
    node = summary
    for key in path:
        if not isinstance(node, dict) or str(key) not in node or node[str(key)] is None:
            raise Missing("/".join(str(p) for p in path))
        node = node[str(key)]
    return node


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "none"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    return f"{x:.{digits}g}"


def banded(value: float, ok: float, near: float) -> str:
    """✔ when ``|value| <= ok``, ≈ when ``<= near``, ✘ otherwise (NaN: ✘)."""
    if not math.isfinite(value):
        return NOT_REPRODUCED
    return REPRODUCED if abs(value) <= ok else WITHIN if abs(value) <= near else NOT_REPRODUCED


def kendall_distance(ours: list, paper: list) -> int:
    """Adjacent swaps between two orderings of the same items (len + 1 if the items differ)."""
    if sorted(ours) != sorted(paper):
        return len(paper) + 1
    pos = {k: i for i, k in enumerate(ours)}
    p = [pos[k] for k in paper]
    return sum(1 for i in range(len(p)) for j in range(i + 1, len(p)) if p[i] > p[j])


# -- judges more than one study uses -----------------------------------------------------------

def ratio(path, target, ok=0.15, near=0.35, unit=""):
    def judge(s):
        r = get(s, *path)
        return banded(r / target - 1.0, ok, near), f"{fmt(r)}{unit}"
    return judge


def amplitude_within(path, target, step=0.25):
    def judge(s):
        a = get(s, *path)
        return banded(a - target, step, 2 * step), f"{fmt(a)} rad"
    return judge


def ordering(case, flux, key="ordering"):
    def judge(s):
        ours = list(get(s, key, case, flux))
        paper = list(get(s, "paper", "ordering", case, flux))
        d = kendall_distance(ours, paper)
        return (REPRODUCED if d == 0 else WITHIN if d == 1 else NOT_REPRODUCED), " < ".join(ours) + (
            f" at {fmt(get(s, 'flux', flux))} photons")
    return judge


def judge(claims, summary: dict | None) -> list[Row]:
    """Every claim of ``claims`` (a study's :attr:`~pipeline.campaign.study.Study.claims`) judged on ``summary``.

    ``summary`` None: the study was not run.
    """
    rows = []
    for c in claims:
        if summary is None:
            verdict, ours = NOT_RUN, "not run"
        else:
            try:
                verdict, ours = c.judge(summary)
            except NothingMeasured as exc:
                verdict, ours = NOT_RUN, f"nothing measured ({exc})"
            except Missing as exc:
                verdict, ours = NOT_RUN, f"not in summary.json ({exc})"
        rows.append(Row(c.study, c.claim, c.paper, ours, c.tolerance, verdict))
    return rows
