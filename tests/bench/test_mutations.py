"""Property test: a valid recording, mutated at random, either replays or is refused in one line.

Each mutation changes one thing a real recording can get wrong: a manifest value, the
contents of a frame (dark, NaNs, two faces lit, the image pushed off the detector, a gain),
a cube's shape or frame count, the order of the quadrant labels. The recording is read
and calibrated, the steps the study runs before it writes anything (``validate``); what
passes them must then go through the fit, the replay model, a few GS iterations, the
unwrapping and the projections without raising: an error past the checks would leave a
half-written store.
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

N_FFT = 80      # the tiny recording's 20-px pupil at q = 4
N_MODES = 20
OUTCOMES = {"replayed": 0, "refused": 0}

MANIFEST_EDITS = st.sampled_from([
    ("pupil", "diameter_px", [14, 18, 19.5, 21, 23, 30, 40]),
    ("calibration", "offset_lambda_over_d", [0.5, 2, 4, 10, 50]),
    ("", "wavelength", [400e-9, 635e-9, 2e-6]),
])
FRAME_EDITS = st.sampled_from(["dark", "nan", "two_faces", "off_edge", "gain", "flat", "noise_only", "reference_dark"])


def _mutate(path: Path, kind: str, data) -> None:
    m = yaml.safe_load((path / MANIFEST).read_text())
    cal_file = path / m["calibration"]["pupil_frames"]
    if kind == "manifest":
        section, key, values = data.draw(MANIFEST_EDITS)
        node = m[section] if section else m
        node[key] = data.draw(st.sampled_from(values))
        if key == "diameter_px":
            for s in m["sets"]:
                s.pop("truth", None)            # its P x P grid follows diameter_px
    elif kind == "labels":
        perm = data.draw(st.permutations(range(4)))
        m["calibration"]["pupil_quadrants"] = [m["calibration"]["pupil_quadrants"][i] for i in perm]
    elif kind == "frames":
        edit = data.draw(FRAME_EDITS)
        k = data.draw(st.integers(0, 3))
        cube = fits.getdata(cal_file).astype(np.float64)
        dark = fits.getdata(path / m["detector"]["dark"]).astype(np.float64)
        rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
        if edit == "dark":
            cube[k] = dark + rng.normal(0, 2, dark.shape)
        elif edit == "nan":
            cube[k, rng.integers(0, cube.shape[1]), rng.integers(0, cube.shape[2])] = np.nan
        elif edit == "two_faces":
            cube[k] = cube[k] + cube[(k + data.draw(st.integers(1, 3))) % 4] - dark
        elif edit == "off_edge":
            shift = data.draw(st.integers(5, 30)) * data.draw(st.sampled_from([-1, 1]))
            cube[k] = np.roll(cube[k], shift, axis=data.draw(st.integers(0, 1)))
        elif edit == "gain":
            cube[k] = dark + (cube[k] - dark) * data.draw(st.sampled_from([0.01, 0.3, 3.0, 100.0]))
        elif edit == "flat":
            cube[k] = dark + np.median(cube[k] - dark) + 50
        elif edit == "noise_only":
            cube[k] = dark + np.abs(rng.normal(0, 30, dark.shape))
        elif edit == "reference_dark":
            ref = path / m["calibration"]["reference"]
            fits.PrimaryHDU((dark + rng.normal(0, 2, dark.shape)).astype(np.float32)).writeto(ref, overwrite=True)
        fits.PrimaryHDU(cube.astype(np.float32)).writeto(cal_file, overwrite=True)
    elif kind == "shapes":
        which = data.draw(st.sampled_from(["crop", "frames", "set_count"]))
        if which == "crop":
            cube = fits.getdata(cal_file)
            fits.PrimaryHDU(cube[:, :-2, :]).writeto(cal_file, overwrite=True)
        elif which == "frames":
            cube = fits.getdata(cal_file)
            fits.PrimaryHDU(cube[:3]).writeto(cal_file, overwrite=True)
        else:
            s = m["sets"][0]
            s["amplitudes"] = s["amplitudes"][:-1]
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def replay_or_refuse(path: Path, n_fft: int = N_FFT, n_modes: int = N_MODES) -> str:
    """'refused' (a one-line ValueError before anything would be written) or 'replayed' (any sensor's recording:
    GS, unwrapping, projections, residuals, and a Zernike WFS's analytic formula, all finite)."""
    try:
        rec = read_recording(path)
        calibrate_only(rec, n_fft)               # what the study's validate runs
    except ValueError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        return "refused"
    arrays = calibrate_and_fit(rec, n_fft, max_nfev=3)
    rp = BenchReplay(kept_model(arrays, rec, n_fft), rec.pupil_px, n_modes)
    for s in rec.sets:
        wrapped, unwrapped = rp.reconstruct(s.frames[:1], record_at=[1, 3])
        assert np.all(np.isfinite(unwrapped)) and np.all(np.isfinite(rp.project(unwrapped[-1])))
        assert np.all(np.isfinite(rp.to_truth_grid(unwrapped[-1])))
        assert np.all(np.isfinite(rp.image_residual(unwrapped[-1], s.frames[:1])))
        if rp.is_zernike:
            analytic, clipped = rp.analytic(s.frames[:1])
            assert np.all(np.isfinite(analytic)) and clipped.shape == (1,) and clipped[0] >= 0
    return "replayed"


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_every_mutation_replays_or_is_refused_in_one_line(tiny_recording, data):
    kind = data.draw(st.sampled_from(["manifest", "labels", "frames", "shapes"]))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "rec"
        shutil.copytree(tiny_recording, path)
        _mutate(path, kind, data)
        OUTCOMES[replay_or_refuse(path)] += 1


def test_the_mutations_ran_both_ways():
    """Runs after the property test (file order): both outcomes occurred (the count is in -rA output)."""
    if sum(OUTCOMES.values()) == 0:
        pytest.skip("the property test did not run in this session")
    print(f"mutations: {OUTCOMES['replayed']} replayed, {OUTCOMES['refused']} refused")
    assert OUTCOMES["replayed"] > 0 and OUTCOMES["refused"] > 0, OUTCOMES
