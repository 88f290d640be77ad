import json
import shutil

import pytest

from tests.campaign.conftest import make_cfg  # noqa: F401  (shared fixture)


@pytest.fixture
def redraw(smoke_copy, make_cfg):  # noqa: F811
    """``redraw(study)``: ``figures_only=true`` (in this process) on a copy of the study's folder of the shared
    smoke campaign, its figures deleted first; asserts that the same summary and the same figure files come back
    from the store alone, and returns the copy."""
    from studies import run as run_study

    def _redraw(study):
        out = smoke_copy(study)
        before = json.loads((out / "summary.json").read_text())
        drawn = sorted(p.name for p in (out / "figures").iterdir())
        shutil.rmtree(out / "figures")
        run_study(make_cfg(f"study={study}", "scale=smoke", f"results_dir={out}", "figures_only=true"))
        assert json.loads((out / "summary.json").read_text()) == before
        assert sorted(p.name for p in (out / "figures").iterdir()) == drawn and drawn
        return out

    return _redraw
