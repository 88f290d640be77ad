"""The bench-recording/1 reader refuses each defect the format lists, in one line naming file and key."""

import numpy as np
import pytest
import yaml
from astropy.io import fits

from pipeline.bench.recording import MANIFEST, RecordingError, read_recording
from tests.campaign.conftest import run_cli


def _manifest(rec):
    return yaml.safe_load((rec / MANIFEST).read_text())


def _write(rec, m):
    (rec / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def _refused(rec, *needles):
    with pytest.raises(RecordingError) as info:
        read_recording(rec)
    msg = str(info.value)
    assert "\n" not in msg, msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


def _edit(rec, path, value=None, delete=False):
    m = _manifest(rec)
    node = m
    *head, last = path
    for k in head:
        node = node[k]
    if delete:
        del node[last]
    else:
        node[last] = value
    _write(rec, m)


def _fits(rec, name, data):
    (rec / name).unlink(missing_ok=True)
    fits.PrimaryHDU(np.asarray(data, np.float32)).writeto(rec / name)


def test_valid_recording_reads(tiny_recording):
    r = read_recording(tiny_recording)
    assert r.detector_shape == (50, 50) and r.pupil_frames.shape == (4, 50, 50)
    assert [s.name for s in r.sets] == ["z19", "turbulence_dr0_4", "turbulence_dr0_16"]
    assert r.set("z19").amplitudes.tolist() == [-0.5, 0.0, 0.5]
    assert r.set("turbulence_dr0_4").truth.shape == (2, 20, 20)
    assert r.set("turbulence_dr0_16").focal_frames.shape[0] == 2 and r.focal_sampling == 2.3
    assert len(r.digest) == 64


def test_missing_format(copy_recording):
    rec = copy_recording()
    _edit(rec, ["format"], delete=True)
    _refused(rec, "recording.yaml", "format", "missing")


def test_unknown_format(copy_recording):
    rec = copy_recording()
    _edit(rec, ["format"], "bench-recording/3")
    _refused(rec, "recording.yaml", "format", "bench-recording/3")


def test_version_2_needs_its_sensor_block(copy_recording):
    """A version-1 pyramid relabelled version 2 lacks sensor.kind; with it, it reads as the same recording."""
    rec = copy_recording()
    _edit(rec, ["format"], "bench-recording/2")
    _refused(rec, "recording.yaml", "sensor", "missing")
    m = _manifest(rec)
    _write(rec, {"format": m.pop("format"), "sensor": {"kind": "pyramid"}, **m})
    r = read_recording(rec)
    assert (r.version, r.sensor, r.pupil_frames.shape[0]) == (2, "pyramid", 4)


@pytest.mark.parametrize("path, key", [
    (["wavelength"], "wavelength"), (["detector", "shape"], "detector.shape"),
    (["pupil", "diameter_px"], "pupil.diameter_px"), (["calibration", "pupil_frames"], "calibration.pupil_frames"),
    (["calibration", "pupil_quadrants"], "calibration.pupil_quadrants"),
    (["calibration", "reference"], "calibration.reference"), (["sets"], "sets"),
    (["sets", 0, "frames"], "sets[0].frames"), (["sets", 0, "noll"], "sets[0].noll"),
    (["sets", 0, "amplitudes"], "sets[0].amplitudes"), (["sets", 1, "kind"], "sets[1].kind"),
    (["focal_camera", "sampling"], "focal_camera.sampling"),
])
def test_missing_required_key(copy_recording, path, key):
    rec = copy_recording()
    _edit(rec, path, delete=True)
    _refused(rec, "recording.yaml", key, "missing")


def test_file_that_does_not_exist(copy_recording):
    rec = copy_recording()
    (rec / "reference.fits").unlink()
    _refused(rec, "reference.fits", "calibration.reference", "does not exist")


def test_file_that_is_not_fits(copy_recording):
    rec = copy_recording()
    (rec / "z19.fits").write_bytes(b"this is not a FITS file\n" * 200)
    _refused(rec, "z19.fits", "sets[0].frames", "not readable FITS")


def test_frame_shape_differs_from_detector(copy_recording):
    rec = copy_recording()
    _fits(rec, "reference.fits", np.ones((50, 48)))
    _refused(rec, "reference.fits", "calibration.reference", "detector.shape")


def test_cube_shape_differs_from_detector(copy_recording):
    rec = copy_recording()
    _fits(rec, "turbulence_dr0_4.fits", np.ones((2, 40, 50)))
    _refused(rec, "turbulence_dr0_4.fits", "sets[1].frames", "detector.shape")


def test_frame_count_differs_from_amplitudes(copy_recording):
    rec = copy_recording()
    _edit(rec, ["sets", 0, "amplitudes"], [-0.5, 0.5])
    _refused(rec, "z19.fits", "sets[0].frames", "amplitudes")


def test_truth_count_differs_from_frames(copy_recording):
    rec = copy_recording()
    _fits(rec, "turbulence_dr0_4_truth.fits", np.ones((3, 20, 20)))
    _refused(rec, "turbulence_dr0_4_truth.fits", "sets[1].truth", "3 frames")


def test_focal_count_differs_from_frames(copy_recording):
    rec = copy_recording()
    data = fits.getdata(rec / "turbulence_dr0_16_psf.fits")
    _fits(rec, "turbulence_dr0_16_psf.fits", data[:1])
    _refused(rec, "turbulence_dr0_16_psf.fits", "focal_camera.frames.turbulence_dr0_16", "1 frames")


def test_pupil_cube_not_four_frames(copy_recording):
    rec = copy_recording()
    data = fits.getdata(rec / "pupil_calibration.fits")
    _fits(rec, "pupil_calibration.fits", data[:3])
    _refused(rec, "pupil_calibration.fits", "calibration.pupil_frames", "4 frames")


def test_unknown_quadrant_label(copy_recording):
    rec = copy_recording()
    _edit(rec, ["calibration", "pupil_quadrants"], ["+x+y", "-x+y", "-x-y", "+y-x"])
    _refused(rec, "recording.yaml", "calibration.pupil_quadrants", "+y-x")


def test_repeated_quadrant_label(copy_recording):
    rec = copy_recording()
    _edit(rec, ["calibration", "pupil_quadrants"], ["+x+y", "-x+y", "-x-y", "+x+y"])
    _refused(rec, "recording.yaml", "calibration.pupil_quadrants", "repeated")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_or_infinite_pixels(copy_recording, bad):
    rec = copy_recording()
    data = fits.getdata(rec / "z19.fits").astype(np.float32)
    data[1, 10, 10] = bad
    _fits(rec, "z19.fits", data)
    _refused(rec, "z19.fits", "sets[0].frames", "NaN or infinite")


def test_frame_all_zeros(copy_recording):
    rec = copy_recording()
    data = fits.getdata(rec / "turbulence_dr0_4.fits").astype(np.float32)
    data[1] = 0
    _fits(rec, "turbulence_dr0_4.fits", data)
    _refused(rec, "turbulence_dr0_4.fits", "sets[1].frames", "frame 1 is all zeros")


def test_duplicate_set_name(copy_recording):
    rec = copy_recording()
    _edit(rec, ["sets", 2, "name"], "turbulence_dr0_4")
    _refused(rec, "recording.yaml", "sets[2].name", "duplicate")


def test_bad_set_name(copy_recording):
    rec = copy_recording()
    _edit(rec, ["sets", 1, "name"], "../Turb")
    _refused(rec, "recording.yaml", "sets[1].name", "[a-z0-9_]+")


@pytest.mark.parametrize("value, why", [("../outside.fits", "leaves the recording directory"),
                                        ("sub/../../outside.fits", "leaves the recording directory"),
                                        ("/etc/passwd", "absolute path")])
def test_path_that_leaves_the_recording(copy_recording, value, why):
    rec = copy_recording()
    _fits(rec.parent, "outside.fits", np.ones((50, 50)))   # it exists, and still must not be read
    _edit(rec, ["calibration", "reference"], value)
    _refused(rec, "calibration.reference", why)


def test_yaml_is_read_with_a_safe_loader(copy_recording, tmp_path):
    rec = copy_recording()
    marker = tmp_path / "executed"
    text = (rec / MANIFEST).read_text()
    (rec / MANIFEST).write_text(text + f"exploit: !!python/object/apply:os.system ['touch {marker}']\n")
    _refused(rec, "recording.yaml", "not valid YAML")
    assert not marker.exists()


def test_truth_of_the_wrong_size(copy_recording):
    rec = copy_recording()
    _fits(rec, "turbulence_dr0_4_truth.fits", np.ones((2, 21, 21)))
    _refused(rec, "turbulence_dr0_4_truth.fits", "sets[1].truth", "P = pupil.diameter_px")


def test_refused_recording_writes_nothing(copy_recording, tmp_path):
    """Through the CLI: exit 2, one line naming file and key, no store and no synthesised recording."""
    rec = copy_recording()
    _edit(rec, ["calibration", "pupil_quadrants"], ["+x+y", "-x+y", "-x-y", "+x+y"])
    out = tmp_path / "results"
    res = run_cli("study=bench_replay", "scale=smoke", f"study.recording={rec}", f"results_dir={out}",
                  "progress=false")
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "calibration.pupil_quadrants" in lines[0] and "recording.yaml" in lines[0], res.stderr
    assert not (out / "data.zarr").exists() and not (out / "recording").exists()
    assert not list(out.glob("*.zarr*"))
