"""The ``dynamic_range`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import numpy as np

from pipeline.claims.dynamic_range import PAPER


THRESHOLD = 0.10   # the paper's 'satisfying reconstruction' error


MATCH_MARGIN = 0.02


def _range(x, mean_err) -> float:
    """Largest input rms up to which the mean error stays <= THRESHOLD (0 if the first level fails)."""
    bad = np.nonzero(~(np.asarray(mean_err) <= THRESHOLD))[0]
    return float(x[-1]) if bad.size == 0 else (float(x[bad[0] - 1]) if bad[0] > 0 else 0.0)


def _match(x, gs, mod) -> float:
    """Largest input rms at which GS's mean error is within MATCH_MARGIN of the modulated PWFS's (0 if none)."""
    ok = np.nonzero(np.asarray(gs) <= np.asarray(mod) + MATCH_MARGIN)[0]
    return float(x[ok[-1]]) if ok.size else 0.0


def _match_from_zero(x, gs, mod) -> float:
    """The same, but holding at every tested level from the smallest up."""
    bad = np.nonzero(~(np.asarray(gs) <= np.asarray(mod) + MATCH_MARGIN))[0]
    return float(x[-1]) if bad.size == 0 else (float(x[bad[0] - 1]) if bad[0] > 0 else 0.0)


def summary(ds) -> dict:
    x = ds["input_rms"].values
    mean = ds["error"].mean("screen")
    rng = {str(r): _range(x, mean.sel(reconstructor=r).values) for r in ds["reconstructor"].values}
    mean_int = ds["error_interior"].mean("screen")
    rng_int = {str(r): _range(x, mean_int.sel(reconstructor=r).values) for r in ds["reconstructor"].values}
    ratio = (lambda a, b: round(a / b, 3) if a is not None and b else None)
    has = set(ds["reconstructor"].values.tolist())
    gs_n = [n for n in ("25", "200") if f"gs_unwrap_{n}" in has]
    mod = mean.sel(reconstructor="modulated").values if "modulated" in has else None
    return {
        "range": rng,
        "range_interior": rng_int,
        "range_ratio_gs25_vs_linear": ratio(rng.get("gs_unwrap_25"), rng.get("linear")),
        "range_ratio_gs200_vs_linear": ratio(rng.get("gs_unwrap_200"), rng.get("linear")),
        "gs_matches_modulated_up_to": {n: _match(x, mean.sel(reconstructor=f"gs_unwrap_{n}").values, mod)
                                       for n in gs_n} if mod is not None else {},
        "gs_matches_modulated_from_zero_up_to": {
            n: _match_from_zero(x, mean.sel(reconstructor=f"gs_unwrap_{n}").values, mod)
            for n in gs_n} if mod is not None else {},
        "mean_error": {str(r): {f"{v:g}": round(float(e), 4) for v, e in zip(x, mean.sel(reconstructor=r).values)}
                       for r in ds["reconstructor"].values},
        "mean_error_interior": {str(r): {f"{v:g}": round(float(e), 4)
                                         for v, e in zip(x, mean_int.sel(reconstructor=r).values)}
                                for r in ds["reconstructor"].values},
        "definitions": {
            "range": f"largest input rms (rad) up to which the mean eps over screens stays <= {THRESHOLD}",
            "gs_matches_modulated_up_to": f"largest input rms where GS's mean eps <= modulated's + {MATCH_MARGIN}",
            "gs_matches_modulated_from_zero_up_to": "the same, holding at every smaller tested rms too",
        },
        "paper": PAPER,
    }
