"""Tests for pipeline.optics.mask: four-faced piecewise-linear focal phase masks.

References: the analytic pyramid phase 2 pi (sep/2)(|fx| + |fy|) (up to the
sign convention), the ridge rule H(0) = 1/2, and the Fourier shift theorem
(a uniform tilt t of the focal phase moves the detector image by t P pupil
pixels, exactly when t P is an integer).
"""

import numpy as np
import pytest

from pipeline.optics.mask import QUADRANTS, FocalMask, focal_coordinates
from pipeline.optics.pupil import circular_pupil, pad
from pipeline.optics.pwfs import PyramidModel


#: Overall sign of Delta = SIGN * 2 pi t_k . f (the tests hold for either convention;
#: see test_uniform_tilt_moves_the_image_in_the_documented_direction for which one is right).
SIGN = float(np.sign(FocalMask([(1.0, 1.0)] * 4).phase(np.array(1.0), np.array(1.0))))


def _off_ridge_points(n=200, seed=0):
    f = np.random.default_rng(seed).uniform(-20, 20, size=(2, n))
    f[np.abs(f) < 1e-3] = 0.5
    return f


def test_pyramid_phase_is_the_analytic_pyramid():
    """Delta = +-2 pi (sep/2)(|fx| + |fy|): one sign over the whole plane."""
    sep = 1.3
    fx, fy = _off_ridge_points()
    d = FocalMask.pyramid(sep).phase(fx, fy)
    np.testing.assert_allclose(d, SIGN * 2 * np.pi * sep / 2 * (np.abs(fx) + np.abs(fy)), rtol=1e-12)


def test_face_tilts_follow_the_quadrant_signs():
    """Face k covers the quadrant named QUADRANTS[k] and carries its own tilt."""
    tilts = np.array([[0.6, 0.7], [-0.5, 0.65], [-0.55, -0.6], [0.62, -0.58]])
    mask = FocalMask(tilts)
    fx, fy = _off_ridge_points()
    d = mask.phase(fx, fy)
    for k, name in enumerate(QUADRANTS):
        sx = 1 if name[0] == "+" else -1
        sy = 1 if name[2] == "+" else -1
        sel = (np.sign(fx) == sx) & (np.sign(fy) == sy)
        assert sel.any()
        np.testing.assert_allclose(d[sel], SIGN * 2 * np.pi * (tilts[k, 0] * fx[sel] + tilts[k, 1] * fy[sel]))


def test_ridge_pixels_take_the_mean_of_their_faces():
    tilts = np.array([[0.6, 0.7], [-0.5, 0.65], [-0.55, -0.6], [0.62, -0.58]])
    mask = FocalMask(tilts)
    t = np.linspace(0.5, 10, 7)
    z = np.zeros_like(t)
    face = lambda k, fx, fy: SIGN * 2 * np.pi * (tilts[k, 0] * fx + tilts[k, 1] * fy)
    # +y ridge (fx = 0, fy > 0) lies between faces +x+y (0) and -x+y (1), etc.
    np.testing.assert_allclose(mask.phase(z, t), (face(0, z, t) + face(1, z, t)) / 2)
    np.testing.assert_allclose(mask.phase(-t, z), (face(1, -t, z) + face(2, -t, z)) / 2)
    np.testing.assert_allclose(mask.phase(z, -t), (face(2, z, -t) + face(3, z, -t)) / 2)
    np.testing.assert_allclose(mask.phase(t, z), (face(3, t, z) + face(0, t, z)) / 2)
    assert mask.phase(np.array(0.0), np.array(0.0)) == 0.0
    # the apex follows the offset
    assert mask.phase(np.array(1.5), np.array(-2.0), offset=(1.5, -2.0)) == 0.0
    np.testing.assert_allclose(mask.phase(t + 1.5, z - 2.0, offset=(1.5, -2.0)), mask.phase(t, z))


def test_double_rooftop_with_equal_separations_is_the_pyramid():
    fx, fy = focal_coordinates(64, 4)
    np.testing.assert_array_equal(FocalMask.double_rooftop(1.2).phase(fx, fy),
                                  FocalMask.pyramid(1.2).phase(fx, fy))
    np.testing.assert_array_equal(FocalMask.double_rooftop(1.2, 1.2).field(64, 4),
                                  FocalMask.pyramid(1.2).field(64, 4))
    # unequal separations: a|fx| + b|fy|
    d = FocalMask.double_rooftop(1.2, 1.6).phase(fx, fy)
    np.testing.assert_allclose(d, SIGN * 2 * np.pi * (0.6 * np.abs(fx) + 0.8 * np.abs(fy)), atol=1e-12)


def test_field_is_in_fft_order_with_the_apex_on_pixel_zero():
    n, q = 48, 4
    m = FocalMask.pyramid(1.2).field(n, q, dtype=np.complex128)
    assert m.shape == (n, n) and m.dtype == np.complex128
    assert m[0, 0] == 1
    np.testing.assert_allclose(np.abs(m), 1, rtol=1e-12)
    fx, fy = focal_coordinates(n, q)
    assert fx[0, 1] == pytest.approx(1 / q) and fy[1, 0] == pytest.approx(1 / q) and fx[0, -1] < 0
    # the pyramid phase is even in f: m(-f) = m(f) on the DFT grid
    np.testing.assert_allclose(m, np.roll(m[::-1, ::-1], 1, axis=(0, 1)), atol=1e-6)


def test_conjugate_mask_images_the_conjugate_phase():
    """For a real pupil and a mask even in f, |IFFT(FFT(A e^{i phi}) m*)|^2 =
    |IFFT(FFT(A e^{-i phi}) m)|^2 exactly: negating every tilt negates the phase."""
    p = 16
    phase = np.random.default_rng(1).normal(size=(p, p))
    pos = PyramidModel(circular_pupil(p), FocalMask.pyramid(1.2), 4, dtype=np.complex128)
    neg = PyramidModel(circular_pupil(p), FocalMask(-np.asarray(FocalMask.pyramid(1.2).tilts)), 4,
                       dtype=np.complex128)
    np.testing.assert_allclose(neg.image(phase), pos.image(-phase), atol=1e-12)
    assert np.abs(pos.image(phase) - pos.image(-phase)).max() > 1e-2


@pytest.mark.parametrize("t", [(0.25, 0.0), (0.0, -0.375), (0.5, 0.125)])
def test_uniform_tilt_moves_the_image_by_t_p_pixels(t):
    """All four faces with the same tilt t make the mask a pure linear phase:
    the detector image is the pupil image shifted by |t| P pixels along t's
    axis, exactly (t P integer), in one of the two directions."""
    p = 16
    m = PyramidModel(circular_pupil(p), FocalMask([t] * 4), 4, dtype=np.complex128)
    im = m.image(np.zeros((p, p)))
    ref = pad(circular_pupil(p) ** 2, m.n_fft)
    sx, sy = int(round(t[0] * p)), int(round(t[1] * p))
    err = [np.abs(im - np.roll(ref, (s * sy, s * sx), axis=(0, 1))).max() for s in (1, -1)]
    assert min(err) < 1e-12
    assert max(err) > 0.5


def test_uniform_tilt_moves_the_image_in_the_documented_direction():
    """The docstring: face k's tilt t_k (pupil diameters) is the displacement of
    its pupil image on the detector, x = columns, y = rows. A uniform +x tilt
    t = 0.25 must move the pupil image by +4 columns on a 16-px pupil."""
    p = 16
    m = PyramidModel(circular_pupil(p), FocalMask([(0.25, 0.0)] * 4), 4, dtype=np.complex128)
    im = m.image(np.zeros((p, p)))
    ref = pad(circular_pupil(p) ** 2, m.n_fft)
    np.testing.assert_allclose(im, np.roll(ref, 4, axis=1), atol=1e-12)


@pytest.mark.parametrize("tilts", [np.zeros((3, 2)), np.zeros((4, 3)), [[np.nan, 0]] * 4])
def test_bad_tilts_are_rejected(tilts):
    with pytest.raises(ValueError, match=r"^tilts\b"):
        FocalMask(tilts)


@pytest.mark.parametrize("sep", [0, -1.0, np.nan])
def test_bad_separations_are_rejected(sep):
    with pytest.raises(ValueError, match=r"^separation\b"):
        FocalMask.pyramid(sep)
    with pytest.raises(ValueError, match=r"^separation"):
        FocalMask.double_rooftop(sep)
