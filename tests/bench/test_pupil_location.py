"""Pupil location refuses what is not one pupil image, and calibration checks itself against the manifest.

Frames come from the tiny synthetic recording (this package's 2x binned simulator), altered
the way real recordings go wrong: a dark frame, two faces lit at once, the image pushed off
the detector, a wrong nominal diameter, labels swapped.
"""

import numpy as np
import pytest
import yaml
from astropy.io import fits

from pipeline.bench.calibration import calibrate, pupil_images
from pipeline.bench.pupil_location import check_layout, locate_pupil
from pipeline.bench.recording import MANIFEST, read_recording


def _frame(rec, k=0):
    return rec.pupil_frames[k] - rec.dark


def test_a_dark_frame_is_refused(tiny_recording):
    rec = read_recording(tiny_recording)
    noise = np.random.default_rng(0).normal(0, 3.0, rec.detector_shape)
    f0 = _frame(rec, 0)
    faint = f0 / np.percentile(f0, 99) * 15 + noise                   # a pupil at ~5 sigma: not a calibration
    for frame in (noise, noise - 20, faint):
        with pytest.raises(ValueError, match=r"^frame 7: no illuminated pupil image") as exc:
            locate_pupil(frame, name="frame 7")
        assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match=r"^frame 7: no pupil image: 100% of the frame is lit"):
        locate_pupil(noise + 100, name="frame 7")           # a bias left in


def test_two_lit_pupils_are_refused(tiny_recording):
    rec = read_recording(tiny_recording)
    with pytest.raises(ValueError, match=r"^f: two pupil images are lit: one at \(.*another at") as exc:
        locate_pupil(_frame(rec, 0) + _frame(rec, 2), name="f", diameter_guess=rec.diameter_px)
    assert "\n" not in str(exc.value)


def test_a_pupil_cut_by_the_detector_edge_is_refused(tiny_recording):
    rec = read_recording(tiny_recording)
    f = _frame(rec, 0)
    im = locate_pupil(f, diameter_guess=rec.diameter_px)
    cut = np.roll(f, -int(round(im.centre[0])), axis=1)      # the image centre onto column 0
    cut[:, -int(rec.diameter_px):] = 0                        # what wrapped round is not on a detector
    with pytest.raises(ValueError, match=r"cut by the detector's edge \(50 x 50 px\)"):
        locate_pupil(cut, name="f", diameter_guess=rec.diameter_px)


def test_the_manifest_diameter_is_checked_with_a_widenable_tolerance(copy_recording):
    path = copy_recording()
    m = yaml.safe_load((path / MANIFEST).read_text())
    m["pupil"]["diameter_px"] = 26                             # the images are ~20 px across
    for s in m["sets"]:
        s.pop("truth", None)                                   # its P x P grid follows diameter_px
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))
    rec = read_recording(path)
    with pytest.raises(ValueError) as exc:
        pupil_images(rec)
    msg = str(exc.value)
    assert msg.startswith("calibration.pupil_frames[0] (+x+y): the located pupil is 19.") and "\n" not in msg
    assert "pupil.diameter_px is 26" in msg and "tolerance 10%" in msg and "study.diameter_tolerance" in msg
    assert len(pupil_images(rec, diameter_tolerance=0.3)) == 4


def test_adjacent_labels_swapped_are_not_a_square_layout(copy_recording, tiny_recording):
    rec = read_recording(tiny_recording)
    centres = [locate_pupil(_frame(rec, k)).centre for k in range(4)]
    check_layout(centres, rec.pupil_quadrants)                                   # as recorded: a square
    check_layout(centres, [rec.pupil_quadrants[i] for i in (2, 3, 0, 1)])        # the other orientation: too
    swapped = [rec.pupil_quadrants[i] for i in (1, 0, 2, 3)]
    with pytest.raises(ValueError, match=r"^calibration.pupil_quadrants: the four pupil images are not a square"):
        check_layout(centres, swapped)
    path = copy_recording()
    m = yaml.safe_load((path / MANIFEST).read_text())
    m["calibration"]["pupil_quadrants"] = swapped
    (path / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(ValueError, match="pupil_quadrants"):
        calibrate(read_recording(path), 80)


def test_a_reference_without_light_is_refused(copy_recording):
    path = copy_recording()
    dark = fits.getdata(path / "dark.fits").astype(np.float64)
    noise = np.random.default_rng(5).normal(0, 2, dark.shape)
    fits.PrimaryHDU((dark + noise).astype(np.float32)).writeto(path / "reference.fits", overwrite=True)
    with pytest.raises(ValueError, match=r"^calibration.reference: no light in the pupil images"):
        calibrate(read_recording(path), 80)


def test_the_same_face_twice_is_refused(copy_recording):
    path = copy_recording()
    rec = read_recording(path)
    cube = rec.pupil_frames.copy()
    cube[1] = cube[0]
    fits.PrimaryHDU(cube.astype(np.float32)).writeto(path / "pupil_calibration.fits", overwrite=True)
    with pytest.raises(ValueError, match=r"^calibration.pupil_frames: two frames show the same pupil image"):
        pupil_images(read_recording(path))
