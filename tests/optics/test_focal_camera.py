"""Tests for pipeline.optics.focal_camera: the PSF camera and its resampling.

References: Parseval (a camera covering one full period P lambda/D of the
pixelated pupil's spectrum at integer sampling holds all the energy), the
FFT PSF of PyramidModel (an independent code path: FFT of the padded pupil
instead of a matrix Fourier transform), the peak value |sum A|^2 / (P s')^2
and the shift theorem (a tilt 2 pi a x moves the PSF to +a lambda/D).
"""

import numpy as np
import pytest

from pipeline.optics.focal_camera import psf_camera, psf_on_model_grid
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil, pupil_coordinates
from pipeline.optics.pwfs import PyramidModel


def test_full_period_camera_holds_the_energy():
    p = 24
    pupil = circular_pupil(p)
    phase = np.random.default_rng(0).normal(size=(p, p))
    # sampling 2 -> 4 px per lambda/D; 4 P pixels cover P lambda/D
    psf = psf_camera(pupil, phase, sampling=2, n_px=4 * p)
    assert psf.sum() == pytest.approx(np.sum(pupil**2), rel=1e-10)


def test_flat_psf_peak_and_centre():
    p, s, n = 24, 2.3, 64
    pupil = circular_pupil(p)
    psf = psf_camera(pupil, np.zeros((p, p)), sampling=s, n_px=n)
    assert np.unravel_index(np.argmax(psf), psf.shape) == (n // 2, n // 2)
    assert psf.max() == pytest.approx(pupil.sum() ** 2 / (p * 2 * s) ** 2, rel=1e-10)
    np.testing.assert_allclose(psf[1:, 1:], psf[1:, 1:][::-1, ::-1], atol=1e-12)


def test_matches_the_model_fft_psf():
    """At sampling q/2 the camera grid is the model's focal grid: same values."""
    p, q = 16, 4
    pupil = circular_pupil(p)
    phase = np.random.default_rng(1).normal(scale=0.5, size=(2, p, p))
    model = PyramidModel(pupil, FocalMask.pyramid(1.2), q, dtype=np.complex128)
    np.testing.assert_allclose(psf_camera(pupil, phase, sampling=q / 2, n_px=model.n_fft), model.psf(phase),
                               atol=1e-12)


def test_tilt_moves_the_psf_to_plus_a():
    p, s, n, a = 32, 2.0, 96, 5.0
    pupil = circular_pupil(p)
    x, _ = pupil_coordinates(p)
    psf = psf_camera(pupil, 2 * np.pi * a * x, sampling=s, n_px=n)
    iy, ix = np.unravel_index(np.argmax(psf), psf.shape)
    assert (iy, ix) == (n // 2, n // 2 + int(a * 2 * s))


def test_resampling_at_the_same_sampling_is_the_identity():
    p, q = 16, 4
    pupil = circular_pupil(p)
    psf = psf_camera(pupil, np.random.default_rng(2).normal(size=(p, p)), sampling=q / 2, n_px=40)
    out, support = psf_on_model_grid(psf, q / 2, 64, q)
    assert out.shape == (64, 64) and support.shape == (64, 64)
    # camera pixel j sits at model pixel j - 20 + 32
    np.testing.assert_allclose(out[12:52, 12:52], psf, atol=1e-12)
    assert support[12:52, 12:52].all() and support.sum() == 40 * 40
    assert np.all(out[~support] == 0)


def test_resampling_a_finer_camera_samples_the_intensity():
    """Resampling interpolates intensity values (no per-pixel-area rescaling;
    f-GS rescales to the pupil energy). A 2.3x-Nyquist camera (4.6 px per
    lambda/D) resampled to q = 4 covers (4/4.6)^2 as many pixels per area, so
    the sum becomes sum(psf) (4/4.6)^2 up to the error of sampling a
    piecewise-linear interpolant on an incommensurate grid (measured +2.6%;
    tolerance 5%), and the peak stays on the optical axis."""
    p = 32
    pupil = circular_pupil(p)
    psf = psf_camera(pupil, np.zeros((p, p)), sampling=2.3, n_px=128)
    out, support = psf_on_model_grid(psf, 2.3, 256, 4.0)
    assert out.sum() == pytest.approx(psf.sum() * (4 / 4.6) ** 2, rel=0.05)
    assert np.unravel_index(np.argmax(out), out.shape) == (128, 128)
    assert out.max() == pytest.approx(psf.max(), rel=1e-12)
    assert np.all(out[~support] == 0) and support.sum() < 256**2


def test_bad_arguments():
    pupil = circular_pupil(8)
    with pytest.raises(ValueError, match=r"^phase\b"):
        psf_camera(pupil, np.zeros((9, 9)))
    with pytest.raises(ValueError, match=r"^sampling\b"):
        psf_camera(pupil, np.zeros((8, 8)), sampling=0)
    with pytest.raises(ValueError, match=r"^n_px\b"):
        psf_camera(pupil, np.zeros((8, 8)), n_px=0)


def test_rectangular_camera_frames_resample_like_square_ones():
    """A camera cropped to fewer rows (axis kept on pixel (h // 2, w // 2)) gives the same values where it sees."""
    a = np.random.default_rng(0).random((2, 41, 41))
    square, s_square = psf_on_model_grid(a, 2.3, 64, 4.0)
    rect, s_rect = psf_on_model_grid(a[:, 5:36, :], 2.3, 64, 4.0)
    assert s_rect.sum() < s_square.sum() and np.all(s_square[s_rect])
    np.testing.assert_allclose(rect[:, s_rect], square[:, s_rect])
