"""Tests for pipeline.reconstruct.crb: the sensor's Jacobian, the Fisher information and the Cramér–Rao bound.

The bound is checked where the answer is known: the Jacobian against central
finite differences of the simulator's own images; the linear reconstructor
(unbiased at a flat wavefront) against it by Monte Carlo over Poisson frames
that :func:`pipeline.noise.photon_noise` draws (its covariance can only be
above the bound, and is close to it: Gauss–Markov); the Fisher matrix of a
pixel whose mean is known in closed form.
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.noise import photon_noise
from pipeline.optics.mask import FocalMask, build_mask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import BinnedSensor, ModulatedPyramid, PyramidModel
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.crb import cramer_rao, fisher_information, image_jacobian, modal_crb


@pytest.fixture(scope="module")
def fine128():
    """A 16-px model's 2x-finer binned simulator (complex128) and 12 Zernike modes on its grid."""
    fine = PyramidModel(circular_pupil(32), FocalMask.pyramid(1.2), 4, dtype=np.complex128, fft_backend="scipy")
    return BinnedSensor(fine, 2), ZernikeBasis(12, 32, pupil=fine.pupil)


@pytest.mark.parametrize("mask", ["pyramid", "pyramid3", "zernike"])
def test_jacobian_is_the_finite_difference_at_a_large_phase(mask):
    """``image_jvp`` at a 1 rad rms phase = central differences of ``image`` (step 1e-5 rad), to 1e-6 of the
    column's largest entry: the derivative of the very model that makes the frames, for every mask kind."""
    cfg = {"kind": mask, "separation": 1.2, "theta": np.pi / 2, "dot_diameter": 1.06}
    fine = FourierFilterModel(circular_pupil(32), build_mask(cfg), 4, dtype=np.complex128, fft_backend="scipy")
    sim = BinnedSensor(fine, 2)
    basis = ZernikeBasis(8, 32, pupil=fine.pupil)
    phase = basis.synthesize(np.random.default_rng(3).normal(0, 1 / np.sqrt(8), 8))
    jac = image_jacobian(sim, basis.modes, phase, chunk=3)
    h = 1e-5
    for k in (0, 4, 7):
        fd = (sim.image(phase + h * basis.modes[k]) - sim.image(phase - h * basis.modes[k])) / (2 * h)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(jac[k], fd.ravel(), rtol=0, atol=1e-6 * scale)


def test_flat_jacobian_is_the_derivative_columns(fine128):
    sim, basis = fine128
    at_flat = image_jacobian(sim, basis.modes)
    at_zero = image_jacobian(sim, basis.modes, np.zeros((32, 32)))
    np.testing.assert_allclose(at_flat, at_zero, rtol=0, atol=1e-12 * np.abs(at_zero).max())


def test_linear_reconstructor_is_above_the_bound_and_close_to_it(seal32):
    """Flat wavefront, 1e8 photons, 600 Poisson frames through the linear reconstructor (push-pull on the
    simulator): its summed coefficient variance is above the summed CRB (by more than the draws' spread could
    hide) and within 1.6x of it (1.2x measured on the 32-px SEAL-like system).

    The draws' spread: the summed variance over ``n`` draws has a relative standard deviation below
    ``sqrt(2 / n)`` (5.8 % at 600), whatever the modes' correlations."""
    s = seal32
    flat = np.zeros((s.sim.n_pupil,) * 2, np.float32)
    clean = s.sim.image(flat).astype(np.float64)
    photons, n = 1e8, 600
    bound = modal_crb(s.sim, s.fine.modes, photons, image=clean)[0]
    frames = photon_noise(np.broadcast_to(clean, (n,) + clean.shape), photons, np.random.default_rng(7))
    var = s.linear.reconstruct(frames).var(axis=0, ddof=1)
    ratio = var.sum() / bound.sum()
    assert 1 - 3 * np.sqrt(2 / n) < ratio < 1.6, ratio
    # Mode by mode too, within the spread of one mode's variance (sqrt(2/n) each, 4 sigma over 100 modes).
    assert np.all(var / bound > 1 - 4 * np.sqrt(2 / n))


def test_bound_scales_as_the_flux_and_read_noise_raises_it(fine128):
    sim, basis = fine128
    jac = image_jacobian(sim, basis.modes)
    image = sim.image(np.zeros((32, 32)))
    b = cramer_rao(fisher_information(jac, image, [1e3, 1e5]))
    np.testing.assert_allclose(b[0], 100 * b[1], rtol=1e-9)
    noisy = cramer_rao(fisher_information(jac, image, [1e3, 1e5], read_noise=3.0))
    assert np.all(noisy[0] > b[0]) and np.all(noisy[1] > b[1])
    # Read noise matters more at the lower flux: there its share of each pixel's variance is larger.
    assert np.all(noisy[0] / b[0] > noisy[1] / b[1])


def test_fisher_of_a_known_mean():
    """Two pixels of means ``p (1 + c)/2`` and ``p (1 - c)/2`` (a normalised image ``(1 +- c)/2``): the Poisson
    information on ``c`` at ``c0`` is ``p / (1 - c0^2)`` (the binomial's), read noise ``s`` adds to each pixel's
    variance: ``sum (p/2)^2 / (p (1 +- c0)/2 + s^2)``."""
    c0, p, s = 0.3, 1e4, 5.0
    image = np.array([[(1 + c0) / 2, (1 - c0) / 2]])
    jac = np.array([[0.5, -0.5]])          # d image / d c, image's unit
    f = fisher_information(jac, image, p)[0, 0, 0]
    np.testing.assert_allclose(f, p / (1 - c0**2), rtol=1e-12)
    f = fisher_information(jac, image, p, read_noise=s)[0, 0, 0]
    expect = sum((p / 2) ** 2 / (p * m + s**2) for m in image.ravel())
    np.testing.assert_allclose(f, expect, rtol=1e-12)


def test_cramer_rao_inverts_and_says_inf_for_a_blind_mode():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    f = a @ a.T + 5 * np.eye(5)
    np.testing.assert_allclose(cramer_rao(f), np.diag(np.linalg.inv(f)), rtol=1e-10)
    blind = np.zeros((3, 3))
    blind[:2, :2] = [[2.0, 0.5], [0.5, 1.0]]
    b = cramer_rao(blind)
    assert np.isinf(b[2]) and np.all(np.isfinite(b[:2]))
    np.testing.assert_allclose(b[:2], np.diag(np.linalg.inv(blind[:2, :2])), rtol=1e-10)


def test_refusals_name_the_key(fine128):
    sim, basis = fine128
    jac, image = image_jacobian(sim, basis.modes[:2]), sim.image(np.zeros((32, 32)))
    with pytest.raises(ValueError, match="^photons:"):
        fisher_information(jac, image, 0.0)
    with pytest.raises(ValueError, match="^photons:"):
        fisher_information(jac, image, np.inf)
    with pytest.raises(ValueError, match="^read_noise:"):
        fisher_information(jac, image, 1e3, read_noise=-1)
    with pytest.raises(ValueError, match="^image:"):
        fisher_information(jac, np.zeros_like(image), 1e3)
    modulated = ModulatedPyramid(PyramidModel(circular_pupil(16), FocalMask.pyramid(1.2), 4), 3.0)
    with pytest.raises(ValueError, match="^sensor:"):
        image_jacobian(modulated, basis.modes[:1, ::2, ::2])
    with pytest.raises(ValueError, match="^directions:"):
        sim.image_jvp(np.zeros((1, 8, 8)))
