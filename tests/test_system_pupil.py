"""The simulated system's pupil (``system.pupil``): the plain disk as it always was, structured pupils sampled the
same on every grid, an image from a FITS file, and bad keys refused naming them."""

import numpy as np
import pytest
from astropy.io import fits
from omegaconf import OmegaConf

from pipeline.config import SystemConfig
from pipeline.optics.pupil import PupilSpec, bin_image, circular_pupil, telescope_pupil
from pipeline.system import (PUPIL_SUPERSAMPLE, build_sensors, gs_pupil_amplitude, matrix_payload, pupil_key,
                             system_pupil, validate_system)


def _system(**pupil):
    s = OmegaConf.structured(SystemConfig)
    s.pupil_px, s.oversample, s.n_modes = 32, 4, 20
    for k, v in pupil.items():
        if k == "obstruction":
            s.obstruction = v
        else:
            s.pupil[k] = v
    return s


def test_the_plain_disk_is_the_circular_pupil_on_every_grid_and_keeps_its_cache_keys():
    s = _system(obstruction=0.2)
    assert np.array_equal(system_pupil(s, 32), circular_pupil(32, obstruction=0.2))
    assert np.array_equal(system_pupil(s, 128), circular_pupil(128, obstruction=0.2))
    assert np.array_equal(gs_pupil_amplitude(s), circular_pupil(32, obstruction=0.2, oversample=4))
    assert pupil_key(s) == {} and "pupil" not in matrix_payload(s, "npwfs-zernike")


def test_a_structured_pupil_transmits_its_area_on_the_simulators_grid_whatever_the_sampling():
    """Vanes 0.01 D wide (a third of a model pixel): the simulator's pixels transmit their lit area, so the total
    is the analytic open area on any grid, and the model's binary pupil keeps the pixels at least half lit."""
    s = _system(obstruction=0.25, vanes=4, vane_width=0.01, vane_angle_deg=10.0)
    n_big = 32 * 4 * PUPIL_SUPERSAMPLE * 4
    exact = telescope_pupil(n_big, n_big, (0, 0), PupilSpec(segments_across=0, obstruction=0.25, vanes=4,
                                                              vane_width_px=0.01 * n_big, vane_angle_deg=10.0))
    fine = system_pupil(s, 128)
    assert 0 < fine.min() or fine.min() == 0
    assert fine.sum() / 128**2 == pytest.approx(exact.sum() / n_big**2, rel=3e-3)
    assert np.any((fine > 0) & (fine < 1))                       # the vanes dim their pixels
    model = system_pupil(s, 32)
    lit = bin_image((fine > 0).astype(float), 4) / 16
    assert set(np.unique(model)) <= {0.0, 1.0} and np.array_equal(model > 0, lit >= 0.5)
    assert np.allclose(gs_pupil_amplitude(s), bin_image(fine, 4) / 16)
    sensors = build_sensors(s)
    assert np.array_equal(sensors.model.pupil, model) and np.array_equal(sensors.simulator.pupil, fine)
    with pytest.raises(ValueError, match="does not divide"):
        system_pupil(s, 48)


def test_missing_segments_are_the_same_cells_on_every_grid():
    s = _system(segments_across=5, gap=0.01, missing_segments=2, missing_seed=3)
    full = _system(segments_across=5, gap=0.01)
    hole_fine = system_pupil(full, 128) - system_pupil(s, 128)
    hole_model = system_pupil(full, 32) - system_pupil(s, 32)
    assert hole_fine.sum() > 0
    # every model pixel the missing segments darken lost light on the simulator's grid, and most of the
    # simulator's lost light falls on them (the rest on pixels still at least half lit)
    assert np.all(bin_image(hole_fine, 4)[hole_model > 0] > 0)
    assert bin_image(hole_fine, 4)[hole_model > 0].sum() > 0.8 * hole_fine.sum()
    other = _system(segments_across=5, gap=0.01, missing_segments=2, missing_seed=4)
    assert not np.array_equal(system_pupil(other, 128), system_pupil(s, 128))
    assert pupil_key(s)["pupil"]["missing_seed"] == 3 and matrix_payload(s, "npwfs-zernike")["pupil"]


def test_a_pupil_from_a_fits_file(tmp_path):
    """An image of the pupil (here a 1024-px ELT-like one) resampled to each grid: the same area as the analytic
    pupil, the content (not the path) in the cache keys."""
    spec = PupilSpec(segments_across=0, obstruction=0.28, vanes=6, vane_width_px=0.013 * 1024)
    image = telescope_pupil(1024, 1024, (0, 0), spec)
    path = tmp_path / "elt.fits"
    fits.PrimaryHDU(image.astype(np.float32)).writeto(path)
    s = _system(file=str(path))
    validate_system(s)
    fine = system_pupil(s, 128)
    assert fine.sum() / 128**2 == pytest.approx(image.sum() / 1024**2, rel=5e-3)
    key = pupil_key(s)["pupil"]["file"]
    copy = tmp_path / "copy.fits"
    copy.write_bytes(path.read_bytes())
    assert pupil_key(_system(file=str(copy)))["pupil"]["file"] == key


@pytest.mark.parametrize("pupil, needle", [
    ({"segments_across": -1}, "system.pupil.segments_across: must be >= 0"),
    ({"gap": 0.2}, "system.pupil.gap: must be in [0, 0.1)"),
    ({"missing_segments": 1}, "system.pupil.missing_segments: needs a segmented pupil"),
    ({"segments_across": 3, "missing_segments": 50}, "system.pupil.missing_segments: at most"),
    ({"vanes": 4, "vane_width": 0.5}, "system.pupil.vane_width"),
    ({"gradient": 1.0}, "system.pupil.gradient"),
    ({"file": "/nonexistent/pupil.fits"}, "system.pupil.file: /nonexistent/pupil.fits"),
    ({"file": "IMAGE", "vanes": 3}, "system.pupil.file: an image replaces"),
])
def test_bad_pupil_keys_are_refused_naming_them(tmp_path, pupil, needle):
    if pupil.get("file") == "IMAGE":
        pupil["file"] = str(tmp_path / "p.fits")
        fits.PrimaryHDU(np.ones((16, 16), np.float32)).writeto(pupil["file"])
    with pytest.raises(ValueError, match=needle.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        validate_system(_system(**pupil))


def test_a_file_that_is_no_fits_image_is_refused_naming_it(tmp_path):
    bad = tmp_path / "pupil.fits"
    bad.write_text("not a FITS file")
    with pytest.raises(ValueError, match=f"system.pupil.file: {bad}: not a FITS file"):
        validate_system(_system(file=str(bad)))
    cube = tmp_path / "cube.fits"
    fits.PrimaryHDU(np.ones((2, 8, 8), np.float32)).writeto(cube)
    with pytest.raises(ValueError, match="holds no 2-D image"):
        validate_system(_system(file=str(cube)))
