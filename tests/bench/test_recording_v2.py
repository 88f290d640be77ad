"""bench-recording/2: a sensor block naming the mask, its calibration frames, and every refusal the format lists."""

import shutil

import numpy as np
import pytest
from astropy.io import fits

from pipeline.bench.recording import FORMAT_2, read_recording
from tests.bench.test_recording import _manifest, _refused, _write


def _copy(src, tmp_path):
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def test_version_2_recordings_read(tiny_recordings):
    p3 = read_recording(tiny_recordings["pyramid3"])
    assert (p3.version, p3.sensor, p3.pupil_frames.shape[0]) == (2, "pyramid3", 3)
    assert p3.pupil_directions == (90.0, 210.0, 330.0) and p3.pupil_quadrants == () and p3.clear_pupil is None
    z = read_recording(tiny_recordings["zernike"])
    assert (z.sensor, z.pupil_frames, z.clear_pupil.shape) == ("zernike", None, z.detector_shape)
    assert z.dot_diameter == pytest.approx(1.06) and z.dot_phase == pytest.approx(np.pi / 2)
    assert "turbulence_rms_0p1" in [s.name for s in z.sets]


def test_version_1_reads_as_a_pyramid(tiny_recording):
    r = read_recording(tiny_recording)
    assert (r.version, r.sensor, r.pupil_directions, r.clear_pupil) == (1, "pyramid", (), None)


@pytest.mark.parametrize("kind, edit, needles", [
    ("zernike", lambda m: m.pop("sensor"), ["sensor", "missing"]),
    ("zernike", lambda m: m["sensor"].pop("kind"), ["sensor.kind", "missing"]),
    ("zernike", lambda m: m["sensor"].update(kind="shack"), ["sensor.kind", "shack"]),
    ("zernike", lambda m: m["sensor"].update(dot_diameter=0.0), ["sensor.dot_diameter", "> 0"]),
    ("zernike", lambda m: m["sensor"].update(dot_diameter=-1.0), ["sensor.dot_diameter"]),
    ("zernike", lambda m: m["sensor"].update(dot_phase=0.0), ["sensor.dot_phase", "(0, 2 pi)"]),
    ("zernike", lambda m: m["sensor"].update(dot_phase=7.0), ["sensor.dot_phase"]),
    ("zernike", lambda m: m["calibration"].pop("clear_pupil"), ["calibration.clear_pupil", "missing"]),
    ("zernike", lambda m: m["calibration"].update(pupil_frames="reference.fits"),
     ["calibration.pupil_frames", "clear_pupil"]),
    ("pyramid3", lambda m: m["calibration"].update(pupil_directions=[90, 210]),
     ["calibration.pupil_directions", "3 directions"]),
    ("pyramid3", lambda m: m["calibration"].update(pupil_directions=[90, 90, 330]),
     ["calibration.pupil_directions", "distinct"]),
    ("pyramid3", lambda m: m["calibration"].update(pupil_directions=[90, 210, 360]),
     ["calibration.pupil_directions", "[0, 360)"]),
    ("pyramid3", lambda m: m["calibration"].update(pupil_quadrants=["+x+y", "-x+y", "-x-y"]),
     ["calibration.pupil_quadrants", "pupil_directions"]),
    ("pyramid3", lambda m: m["sensor"].update(kind="pyramid"), ["calibration.pupil_frames", "expected 4 frames"]),
    ("pyramid3", lambda m: m["sensor"].update(dot_phase=1.0), ["sensor.dot_phase", "only a zernike"]),
    ("pyramid3", lambda m: m["calibration"].update(clear_pupil="reference.fits"), ["calibration.clear_pupil"]),
])
def test_version_2_refusals(tiny_recordings, tmp_path, kind, edit, needles):
    """Each refusal of the format's version-2 list, in one line naming the file (the manifest, or the cube it
    names) and the key."""
    rec = _copy(tiny_recordings[kind], tmp_path)
    m = _manifest(rec)
    edit(m)
    _write(rec, m)
    _refused(rec, str(rec), *needles)


def test_a_pyramid_frame_cube_labelled_with_directions(tiny_recording, tmp_path):
    """Directions on a 4-sided pyramid's frames are refused (its frames are labelled by quadrant)."""
    rec = _copy(tiny_recording, tmp_path)
    m = _manifest(rec)
    m["format"] = FORMAT_2
    m = {"format": m.pop("format"), "sensor": {"kind": "pyramid"}, **m}
    m["calibration"]["pupil_directions"] = [0, 90, 180, 270]
    _write(rec, m)
    _refused(rec, "calibration.pupil_directions", "pupil_quadrants")


def test_pyramid3_cube_of_four_frames(tiny_recordings, tmp_path):
    rec = _copy(tiny_recordings["pyramid3"], tmp_path)
    cube = fits.getdata(rec / "pupil_calibration.fits")
    (rec / "pupil_calibration.fits").unlink()
    fits.PrimaryHDU(np.concatenate([cube, cube[:1]])).writeto(rec / "pupil_calibration.fits")
    _refused(rec, "pupil_calibration.fits", "calibration.pupil_frames", "expected 3 frames")


def test_a_clear_pupil_of_zeros_or_wrong_shape(tiny_recordings, tmp_path):
    rec = _copy(tiny_recordings["zernike"], tmp_path)
    shape = fits.getdata(rec / "clear_pupil.fits").shape
    (rec / "clear_pupil.fits").unlink()
    fits.PrimaryHDU(np.zeros(shape, np.float32)).writeto(rec / "clear_pupil.fits")
    _refused(rec, "clear_pupil.fits", "calibration.clear_pupil", "all zeros")
    (rec / "clear_pupil.fits").unlink()
    fits.PrimaryHDU(np.ones((shape[0] + 1, shape[1]), np.float32)).writeto(rec / "clear_pupil.fits")
    _refused(rec, "clear_pupil.fits", "calibration.clear_pupil", "differs from detector.shape")
