"""Tests for pipeline.optics.polychromatic: band-averaged nPWFS images.

Physics: a pyramid's phase is homogeneous of degree one in the focal
coordinate, so in each wavelength's lambda/D units the mask, the PSF of a
flat wavefront and the pupil-image positions (tilt x P pixels) are the same
at every wavelength: only the focal sampling q lambda/lambda0 (and the FFT's
field of view) changes. A flat wavefront's image is therefore wavelength-
independent up to focal-plane discretisation, which vanishes as q grows.
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import FocalMask
from pipeline.optics.polychromatic import PolychromaticSensor, flat_spectrum
from pipeline.optics.pupil import circular_pupil, crop
from pipeline.optics.pwfs import PyramidModel

LAM0 = 675e-9


def _model(p=32, q=4.0, **kw):
    return PyramidModel(circular_pupil(p), FocalMask.pyramid(1.2), q, dtype=np.complex128, **kw)


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_flat_spectrum():
    wl = flat_spectrum(550e-9, 800e-9, 50)
    assert wl.shape == (50,) and wl[0] == 550e-9 and wl[-1] == 800e-9
    np.testing.assert_allclose(np.diff(wl), np.diff(wl)[0])
    assert flat_spectrum(550e-9, 800e-9, 1) == pytest.approx([LAM0])
    with pytest.raises(ValueError, match=r"^n_samples\b"):
        flat_spectrum(550e-9, 800e-9, 0)
    with pytest.raises(ValueError, match=r"^wavelength_min\b"):
        flat_spectrum(800e-9, 550e-9, 5)


def test_one_wavelength_at_lambda0_is_monochromatic():
    m = _model()
    poly = PolychromaticSensor(m, [LAM0], LAM0)
    phase = ZernikeBasis(10, 32).synthesize(np.linspace(-0.3, 0.3, 10))
    np.testing.assert_array_equal(poly.image(phase), m.image(phase))
    assert poly.n_det == m.n_det and poly.pupil_energy == m.pupil_energy


@pytest.mark.parametrize("ratio", [1.25, 0.75])
def test_one_other_wavelength_is_the_monochromatic_model_at_that_wavelength(ratio):
    """At lam = ratio * lam0 the sensor is a monochromatic model with q * ratio
    pixels per lambda/D (zero padding to n_fft * ratio) seeing the phase
    phi / ratio (fixed OPD), its detector recentred on the common frame."""
    p, q = 32, 4.0
    m = _model(p, q)
    phase = ZernikeBasis(10, p).synthesize(np.linspace(-0.3, 0.3, 10))
    poly = PolychromaticSensor(m, [ratio * LAM0], LAM0)
    n_lam = int(round(m.n_fft * ratio))
    mono = PyramidModel(m.pupil, m.mask, n_fft=n_lam, dtype=np.complex128).image(phase / ratio)
    if n_lam >= m.n_fft:
        expected = crop(mono, m.n_fft)
    else:
        expected = np.zeros((m.n_fft, m.n_fft))
        o = (m.n_fft - n_lam) // 2
        expected[o:o + n_lam, o:o + n_lam] = mono
    np.testing.assert_allclose(poly.image(phase), expected, atol=1e-12)


def test_flat_wavefront_is_nearly_achromatic():
    """550-800 nm (11 samples) against 675 nm, flat wavefront. The band-mean
    image differs from the monochromatic one only by focal sampling (q from
    3.3 to 4.7): measured relative L2 1.2% at q = 4 and 0.14% at q = 8.
    Tolerance 3% at q = 4, and the difference must shrink at least 4x from
    q = 4 to q = 8 (a chromatic error, e.g. pupil images that moved with
    wavelength, would not). The flux kept in the common frame is within 1%."""
    wl = flat_spectrum(550e-9, 800e-9, 11)
    flat = np.zeros((32, 32))
    d = {}
    for q in (4.0, 8.0):
        m = _model(32, q)
        poly = PolychromaticSensor(m, wl, LAM0)
        im = poly.image(flat)
        d[q] = _rel(im, m.image(flat))
        assert im.sum() == pytest.approx(m.pupil_energy, rel=0.01)
    assert d[4.0] < 0.03
    assert d[8.0] < d[4.0] / 4


def test_a_phase_makes_the_image_chromatic():
    """Control: at a single wavelength away from lambda0 (800 nm) a fixed OPD is
    a phase scaled by lambda0/lambda = 0.84, so the difference image changes
    with wavelength far more than a flat wavefront's image does (which moves
    only by focal sampling). Over the full band the phase scale averages to
    ~1, and the band-mean difference image stays within 5% of the
    monochromatic one (the paper's 'limited impact'; measured 2.1%)."""
    m = _model()
    phase = ZernikeBasis(20, 32).synthesize(np.random.default_rng(0).normal(size=20) / np.sqrt(20))
    flat = np.zeros((32, 32))
    red = PolychromaticSensor(m, [800e-9], LAM0)
    d_flat = _rel(red.image(flat), m.image(flat))
    d_phase = _rel(red.image(phase) - red.image(flat), m.image(phase) - m.image(flat))
    assert d_phase > 3 * d_flat
    band = PolychromaticSensor(m, flat_spectrum(550e-9, 800e-9, 11), LAM0)
    assert _rel(band.image(phase) - band.image(flat), m.image(phase) - m.image(flat)) < 0.05


def test_bin_factor_bins():
    m = _model(32)
    poly = PolychromaticSensor(m, [600e-9, 700e-9], LAM0, bin_factor=2)
    full = PolychromaticSensor(m, [600e-9, 700e-9], LAM0)
    phase = np.zeros((32, 32))
    im = poly.image(phase)
    assert im.shape == (64, 64) == (poly.n_det,) * 2
    np.testing.assert_allclose(im, full.image(phase).reshape(64, 2, 64, 2).sum(axis=(1, 3)))


def test_bad_arguments():
    m = _model(16)
    with pytest.raises(ValueError, match=r"^wavelengths\b"):
        PolychromaticSensor(m, [-1e-9], LAM0)
    with pytest.raises(ValueError, match=r"^wavelength_0\b"):
        PolychromaticSensor(m, [LAM0], 0.0)
