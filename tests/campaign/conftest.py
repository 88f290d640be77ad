import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from pipeline.config import register


@pytest.fixture
def make_cfg():
    """Compose the app's config as the CLI would, with overrides."""
    register()

    def _make(*overrides):
        GlobalHydra.instance().clear()
        with initialize_config_module(config_module="conf", version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))

    yield _make
    GlobalHydra.instance().clear()


def run_counting_writes(cfg) -> list:
    """``engine.run(cfg)`` in this process; returns the regions it wrote (batches recomputed)."""
    from pipeline.campaign import engine, store

    written, original = [], store.write_region

    def spy(path, region, *args, **kw):
        written.append(dict(region))
        return original(path, region, *args, **kw)

    store.write_region = spy
    try:
        engine.run(cfg)
    finally:
        store.write_region = original
    return written


def run_cli(*args, cwd=None, timeout=300):
    """Run ``python -m pipeline`` in a subprocess; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True,
                          cwd=cwd or Path.cwd(), timeout=timeout)
