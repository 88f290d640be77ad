"""Numbers as ``summary.json`` holds them: JSON has no NaN, so a number that is not finite is written null."""

from __future__ import annotations

import math


def finite(x):
    """``x`` as a float, or None where it is not finite."""
    x = float(x)
    return x if math.isfinite(x) else None


def rounded(x, nd: int = 4):
    """``x`` rounded to ``nd`` digits, or None where it is not finite."""
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


__all__ = ["finite", "rounded"]
