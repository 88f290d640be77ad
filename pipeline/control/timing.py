"""What one closed-loop frame costs, by part: the fastest of a few timings of a controller's ``frame``."""

from __future__ import annotations

import math

import numpy as np

from pipeline.control.controllers import PARTS


def time_frame(controller, image: np.ndarray, n: int, repeats: int = 5) -> dict:
    """Seconds of one frame's reconstruction into commands, in all and by part, fastest of ``repeats``.

    Parameters
    ----------
    controller
        A controller of :mod:`pipeline.control.controllers` (anything with ``frame(image, n, clock=...)``).
    image : ndarray
        The frame (a closed-loop residual's: the unwrapping's cost depends on it).
    n : int
        GS iterations (a solver's iteration-equivalents; the linear controller ignores it).
    repeats : int
        Timings; the fastest is kept (the others met a busy core), of the whole and of each part alone.

    Returns
    -------
    dict
        ``total`` and each of :data:`~pipeline.control.controllers.PARTS` (NaN: a part the controller has not),
        seconds; ``total`` is the fastest whole frame, not the sum of the fastest parts.
    """
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats: must be an integer >= 1, got {repeats!r}")
    best = dict.fromkeys(("total",) + PARTS, math.inf)
    for _ in range(int(repeats)):
        clock = {}
        controller.frame(image, int(n), clock=clock)
        clock["total"] = sum(clock.values())
        for key, t in clock.items():
            best[key] = min(best[key], t)
    return {key: (np.nan if t == math.inf else t) for key, t in best.items()}


__all__ = ["time_frame"]
