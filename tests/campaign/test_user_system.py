"""A user's own system from their own config folder (Hydra's ``--config-dir``), and every shipped system."""

from pathlib import Path

import yaml
import pytest

from pipeline.system import build_sensors, structured_pupil, validate_system
from tests.campaign.conftest import make_cfg, run_cli  # noqa: F401 (make_cfg: the fixture)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(p.stem for p in (ROOT / "conf" / "system").glob("*.yaml") if p.stem != "system_schema")


def test_a_users_system_yaml_in_their_own_folder_runs_a_study(tmp_path):
    (tmp_path / "mine" / "system").mkdir(parents=True)
    (tmp_path / "mine" / "system" / "mytel.yaml").write_text(
        "defaults:\n  - system_schema\n  - _self_\nname: mytel\nobstruction: 0.14\n"
        "pupil:\n  segments_across: 5\n  gap: 0.01\n  vanes: 3\n  vane_width: 0.02\n")
    out = tmp_path / "out"
    res = run_cli("--config-dir", str(tmp_path / "mine"), "system=mytel", "study=convergence", "scale=smoke",
                  "progress=false", f"results_dir={out}", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    stored = yaml.safe_load((out / "config.yaml").read_text())["system"]
    assert stored["pupil"]["segments_across"] == 5 and stored["pupil"]["vanes"] == 3 and stored["obstruction"] == 0.14
    assert (out / "summary.json").exists()


def test_a_users_system_with_a_bad_key_is_refused_naming_it(tmp_path):
    (tmp_path / "mine" / "system").mkdir(parents=True)
    (tmp_path / "mine" / "system" / "bad.yaml").write_text(
        "defaults:\n  - system_schema\n  - _self_\nname: bad\npupil:\n  vanes: 3\n  vane_width: 0.5\n")
    out = tmp_path / "out"
    res = run_cli("--config-dir", str(tmp_path / "mine"), "system=bad", "study=convergence", "scale=smoke",
                  f"results_dir={out}", cwd=tmp_path)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "system.pupil.vane_width" in lines[0], res.stderr[-2000:]
    assert not out.exists()


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_system_validates_and_builds_at_smoke_size(make_cfg, name):
    cfg = make_cfg("study=convergence", "scale=smoke", f"system={name}")
    validate_system(cfg.system)
    s = build_sensors(cfg.system)
    assert s.model.pupil.shape == (24, 24) and s.simulator.pupil.sum() > 0
    assert structured_pupil(cfg.system) == (name in ("keck", "elt"))
