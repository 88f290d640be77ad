"""The synthesiser's command line writes a valid recording with the bench errors it promises."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from pipeline.bench.recording import read_recording
from tests.campaign.conftest import make_cfg  # noqa: F401 (the fixture)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "pipeline.bench.synthesize", *args], capture_output=True, text=True,
                          timeout=300)


def test_cli_writes_a_valid_recording(tmp_path):
    out = tmp_path / "rec"
    res = _cli(str(out), "--seed", "4", "--orientation", "mirrored", "--pupil-px", "20", "--detector-px", "50",
               "--oversample", "2", "--n-modes", "20", "--n-screens", "2", "--d-over-r0", "4", "16",
               "--focal-camera-set", "16", "--z-amplitudes", "-0.5", "0.5")
    assert res.returncode == 0, res.stderr
    rec = read_recording(out)
    truth = yaml.safe_load((out / "synthesis.yaml").read_text())
    assert rec.detector_shape == (50, 50) and 50 < 4 * rec.pupil_px      # smaller than the FFT grid
    assert all(s.truth is not None for s in rec.sets if s.kind == "phase")
    assert rec.set("turbulence_dr0_16").focal_frames is not None
    assert rec.dark is not None and rec.dark.mean() > 50
    assert truth["spec"]["orientation"] == "mirrored"
    t = np.asarray(truth["tilts_px"])
    assert t[0, 0] < 0 and t[0, 1] < 0           # mirrored: the face pushed to +x+y images at -x-y
    assert 0.05 < np.hypot(*truth["psf_offset"]) < 0.15 and truth["diameter_px"] != 20
    seps = np.abs(t / (1.2 * truth["diameter_px"] / 2))
    assert np.all(np.abs(seps - 1) <= 0.015 + 1e-9) and np.any(np.abs(seps - 1) > 0.001)   # face errors


def test_cli_refuses_an_existing_directory(tmp_path):
    out = tmp_path / "rec"
    out.mkdir()
    res = _cli(str(out), "--pupil-px", "20", "--detector-px", "50", "--n-modes", "20")
    assert res.returncode == 2 and "already exists" in res.stderr and res.stderr.count("\n") == 1
    assert not any(out.iterdir())


def test_cli_refuses_a_detector_too_small(tmp_path):
    res = _cli(str(tmp_path / "rec"), "--pupil-px", "20", "--detector-px", "30", "--n-modes", "20")
    assert res.returncode == 2 and "detector_px" in res.stderr
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize("scale, pupil_px", [("smoke", 24), ("quick", 106)])
def test_the_default_detector_holds_every_kinds_pupil_images(make_cfg, scale, pupil_px):
    """``study.synthetic.detector_px`` null: each kind's window, widened where a small pupil's images need more
    (the smoke scale once refused the 3-sided pyramid: 60 px for its 69-px span); SEAL's 240 / 300 px kept."""
    from pipeline.bench.sensors import BENCH_SENSORS
    from pipeline.bench.synthesize import spec_from

    for kind in BENCH_SENSORS:
        cfg = make_cfg("study=bench_replay", f"scale={scale}", f"system.mask.kind={kind}")
        assert cfg.study.synthetic.detector_px is None and cfg.system.pupil_px == pupil_px
        spec = spec_from(cfg.system, cfg.study.synthetic)
        spec.check()                                   # the window holds the images
        span = BENCH_SENSORS[kind].span(spec)
        assert span <= spec.detector_px and spec.detector_px % 2 == 0
        if pupil_px == 106:
            assert spec.detector_px == {"pyramid3": 300}.get(kind, 240)
        else:
            assert spec.detector_px <= max(round(24 * BENCH_SENSORS[kind].detector_over_pupil), span + 2)
