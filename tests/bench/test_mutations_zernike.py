"""Property test for Zernike WFS recordings: mutated at random, each replays or is refused in one line.

As ``test_mutations.py`` does for the pyramid: one thing a ZWFS bench can get wrong at a time (its clear frame
dark, noisy, shifted off the detector, flat or scaled; the reference dark; the manifest's nominal dot or
diameter), then the checks the study runs before it writes anything (read, calibrate); what passes must go
through the dot's fit, the replay model, GS, the unwrapping, the analytic formula and the projections with
finite numbers.
"""

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from astropy.io import fits
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.bench.procedure import calibrate_and_fit, calibrate_only, kept_model
from pipeline.bench.recording import MANIFEST, read_recording
from pipeline.bench.replay import BenchReplay

N_FFT = 80
OUTCOMES = {"replayed": 0, "refused": 0}


def _mutate(path: Path, data) -> None:
    m = yaml.safe_load((path / MANIFEST).read_text())
    kind = data.draw(st.sampled_from(["dot", "diameter", "clear", "reference"]))
    dark = fits.getdata(path / m["detector"]["dark"]).astype(np.float64)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    if kind == "dot":
        key = data.draw(st.sampled_from(["dot_diameter", "dot_phase"]))
        values = [0.3, 0.8, 1.5, 3.0, 25.0] if key == "dot_diameter" else [0.2, 1.0, 2.5, 3.1416, 5.0]
        m["sensor"][key] = data.draw(st.sampled_from(values))
    elif kind == "diameter":
        m["pupil"]["diameter_px"] = data.draw(st.sampled_from([12, 18, 19, 21, 24, 30]))
        for s in m["sets"]:
            s.pop("truth", None)                # its P x P grid follows diameter_px
    else:
        name = path / m["calibration"]["clear_pupil" if kind == "clear" else "reference"]
        frame = fits.getdata(name).astype(np.float64)
        edit = data.draw(st.sampled_from(["dark", "noise_only", "off_edge", "gain", "flat", "shift"]))
        if edit == "dark":
            frame = dark + rng.normal(0, 2, dark.shape)
        elif edit == "noise_only":
            frame = dark + np.abs(rng.normal(0, 30, dark.shape))
        elif edit == "off_edge":
            frame = np.roll(frame, data.draw(st.integers(8, 20)), axis=data.draw(st.integers(0, 1)))
        elif edit == "gain":
            frame = dark + (frame - dark) * data.draw(st.sampled_from([0.01, 3.0, 100.0]))
        elif edit == "flat":
            frame = dark + np.median(frame - dark) + 50
        else:
            frame = np.roll(frame, data.draw(st.integers(1, 3)), axis=1)
        fits.PrimaryHDU(frame.astype(np.float32)).writeto(name, overwrite=True)
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def _replay(path: Path) -> str:
    try:
        rec = read_recording(path)
        calibrate_only(rec, N_FFT)               # what the study's validate runs
    except ValueError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        return "refused"
    arrays = calibrate_and_fit(rec, N_FFT, max_nfev=3)
    rp = BenchReplay(kept_model(arrays, rec, N_FFT), rec.pupil_px, 10)
    for s in rec.sets:
        _, unwrapped = rp.reconstruct(s.frames[:1], record_at=[1, 3])
        analytic, clipped = rp.analytic(s.frames[:1])
        for x in (unwrapped, rp.project(unwrapped[-1]), rp.to_truth_grid(unwrapped[-1]), analytic,
                  rp.image_residual(unwrapped[-1], s.frames[:1])):
            assert np.all(np.isfinite(x))
        assert clipped.shape == (1,) and clipped[0] >= 0
    return "replayed"


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_every_zernike_mutation_replays_or_is_refused_in_one_line(tiny_recordings, data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rec"
        shutil.copytree(tiny_recordings["zernike"], path)
        _mutate(path, data)
        OUTCOMES[_replay(path)] += 1


def test_the_zernike_mutations_ran_both_ways():
    if sum(OUTCOMES.values()) == 0:
        pytest.skip("the property test did not run in this session")
    print(f"mutations: {OUTCOMES['replayed']} replayed, {OUTCOMES['refused']} refused")
    assert OUTCOMES["replayed"] > 0 and OUTCOMES["refused"] > 0, OUTCOMES
