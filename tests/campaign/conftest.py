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


def run_cli(*args, cwd=None, timeout=300):
    """Run ``python -m pipeline`` in a subprocess; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True,
                          cwd=cwd or Path.cwd(), timeout=timeout)
