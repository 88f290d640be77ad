"""The 3-sided pyramid: pupil images where the geometry puts them, energy conserved, the 4-sided case recovered."""

import numpy as np
import pytest

from pipeline.optics.mask import FacetedPyramid, FocalMask, build_mask
from pipeline.optics.pwfs import ModulatedPyramid
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel

P = 32


@pytest.mark.parametrize("separation", [1.2, 1.5])
def test_pupil_images_lie_on_the_circle_with_a_third_of_the_light_each(separation):
    """With a wide modulation (8 lambda/D) the three images are geometric, uniform pupils: each holds 1/3
    of the light (measured within 0.02 %), its centroid (pixels above half the uniform level) lies at
    radius separation / sqrt 2 and 90 / 210 / 330 degrees (measured within 0.3 px and 0.1 degree) and its
    area is the pupil's (measured within 2.6 %: the disk's pixelation at off-grid centres).
    Tolerances 0.5 %, 0.5 px, 0.5 degree, 4 %."""
    model = FourierFilterModel(circular_pupil(P), FacetedPyramid.three_sided(separation), 4, dtype=np.complex128)
    image = ModulatedPyramid(model, 8.0).image(np.zeros((P, P)))
    n = model.n_fft
    c = (n - P) // 2 + (P - 1) / 2                         # the pupil's centre on the detector, pixels
    yy, xx = np.mgrid[:n, :n]
    dx, dy = (xx - c) / P, (yy - c) / P                    # pupil diameters
    angle = np.degrees(np.arctan2(dy, dx))
    lit = image > 0.5 / 3                                  # half the uniform level of a third of the light
    for a0 in (90.0, 210.0, 330.0):
        sector = np.abs((angle - a0 + 180) % 360 - 180) < 60
        assert image[sector].sum() / image.sum() == pytest.approx(1 / 3, rel=5e-3)
        s = sector & lit
        cx, cy = dx[s].mean(), dy[s].mean()
        assert np.hypot(cx, cy) * P == pytest.approx(separation / np.sqrt(2) * P, abs=0.5)
        assert (np.degrees(np.arctan2(cy, cx)) - a0 + 180) % 360 - 180 == pytest.approx(0, abs=0.5)
        assert s.sum() == pytest.approx(circular_pupil(P).sum(), rel=0.04)


def test_energy_is_conserved_and_the_mask_is_a_phase():
    model = FourierFilterModel(circular_pupil(P), build_mask({"kind": "pyramid3", "separation": 1.2}), 4)
    np.testing.assert_allclose(np.abs(model.mask_field), 1, rtol=1e-6)
    phases = np.random.default_rng(0).normal(size=(3, P, P)) * circular_pupil(P)
    np.testing.assert_allclose(model.image(phases).sum(axis=(-2, -1)), model.pupil_energy, rtol=1e-5)


def test_four_faces_are_the_four_sided_pyramid():
    """FacetedPyramid with the 4-sided pyramid's tilts is that pyramid: the same phase off the ridges and
    images within 1e-3 of the peak (ridge pixels: sub-sampled mean against the exact area split)."""
    four = FocalMask.pyramid(1.2)
    faceted = FacetedPyramid(four.tilts)
    f = np.linspace(-3, 3, 13) + 0.01
    fx, fy = np.meshgrid(f, f)
    np.testing.assert_allclose(faceted.phase(fx, fy), four.phase(fx, fy), atol=1e-12)
    phase = np.random.default_rng(1).normal(size=(P, P)) * 0.3 * circular_pupil(P)
    a = FourierFilterModel(circular_pupil(P), four, 4, dtype=np.complex128).image(phase)
    b = FourierFilterModel(circular_pupil(P), faceted, 4, dtype=np.complex128).image(phase)
    assert np.abs(a - b).max() < 1e-3 * a.max()


def test_the_ridge_pixels_move_continuously_with_the_apex():
    """A sub-pixel apex shift changes the mask by a fraction of a face's step, not by whole pixels."""
    mask = FacetedPyramid.three_sided(1.2)
    m0, m1 = mask.field(64, 4, dtype=np.complex128), mask.field(64, 4, offset=(0.01, 0.0), dtype=np.complex128)
    m2 = mask.field(64, 4, offset=(0.02, 0.0), dtype=np.complex128)
    d1, d2 = np.abs(np.angle(m1 / m0)).max(), np.abs(np.angle(m2 / m0)).max()
    assert 0 < d1 < 0.2 and d2 == pytest.approx(2 * d1, rel=0.2)


def test_bad_pyramid3_parameters_are_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"^system\.mask\.separation: must be > 0"):
        build_mask({"kind": "pyramid3", "separation": 0.0})
