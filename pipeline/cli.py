"""Command line: ``python -m pipeline study=<name> scale=<smoke|quick|paper> ...`` (Hydra).

Bad input ends the run with one line on stderr naming the key or file and
exit status 2; Hydra itself refuses unknown keys and wrong types (exit 1)
before any work starts.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, open_dict

from pipeline.config import register

log = logging.getLogger("pipeline")
register()


def _fail(message: str) -> None:
    sys.stderr.write(f"error: {message}\n")
    sys.exit(2)


def _run_all(cfg: DictConfig, root: Path) -> None:
    """``study=all``: compose and run every study with the same overrides, one folder each."""
    from hydra import compose

    from pipeline.campaign.engine import run
    from studies import REGISTRY

    overrides = [o for o in HydraConfig.get().overrides.task
                 if not o.split("=", 1)[0].lstrip("+~") in ("study", "results_dir", "cache_dir")]
    cache = cfg.cache_dir or str(root / ".cache")
    for name in REGISTRY:
        sub = compose(config_name="config", overrides=overrides + [f"study={name}", f"results_dir={root / name}",
                                                                   f"cache_dir={cache}"])
        log.info("study %s -> %s", name, root / name)
        run(sub)


@hydra.main(config_path="pkg://conf", config_name="config", version_base="1.3")
def _main(cfg: DictConfig) -> None:
    from pipeline.campaign.engine import CampaignError, run

    # In a multirun each job writes under its own sweep folder.
    root = Path(HydraConfig.get().runtime.output_dir)
    with open_dict(cfg):
        cfg.results_dir = str(root)
        if cfg.cache_dir is None:
            cfg.cache_dir = str(root / ".cache")
    try:
        if cfg.study.name == "all":
            _run_all(cfg, root)
        else:
            out = run(cfg)
            log.info("results in %s", out)
    except (ValueError, CampaignError, FileNotFoundError) as exc:
        _fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)


def main() -> None:
    """Console-script entry point (``gs-npwfs``)."""
    _main()
