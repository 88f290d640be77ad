"""The ``bench_replay`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import logging

from pipeline.bench import stored
from pipeline.claims.bench_replay import PAPER
from pipeline.figures.common import FAILED, SOLVED


log = logging.getLogger(__name__)


def summary(tree) -> dict:
    out = stored.summary(tree, stored.CALIBRATION_GROUP, SOLVED, FAILED)
    cal = out["calibration"]
    if cal["fit_limit_reached"]:
        log.warning("bench_replay: the model fit stopped at its evaluation limit (%d evaluations, "
                    "study.fit_max_nfev), not at a minimum; the %s model is kept (reference residual %s)",
                    cal["fit_evaluations"], cal["model_kept"], cal["reference_residual_after"])
    out["paper"] = PAPER
    return out
