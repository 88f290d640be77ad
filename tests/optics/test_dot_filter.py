"""The Zernike dot by matrix Fourier transforms (pipeline.optics.dot_filter) and the model that propagates by it.

Checked against independent answers: the FFT model with the area rim where both sample the dot on the same
frequencies, the exact inverse and adjoint identities, and the continuous disk of the synthetic bench's
:class:`~pipeline.optics.zernike_mft.ZernikeMFT` (128 samples across the dot, its own code).
"""

import numpy as np
import pytest

from pipeline.atmosphere import scale_to_rms, von_karman_screen
from pipeline.optics.dot_filter import DotLowPass
from pipeline.optics.mask import ZernikeDot
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel
from pipeline.optics.zernike_mft import ZernikeMFT
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.projectors import Propagation

P, N = 24, 96


def _box(seed=1):
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((P, P)) + 1j * rng.standard_normal((P, P))) * circular_pupil(P)


def _apply(f, box):
    return f.forward(None, box, N, np.zeros(box.shape[:-2] + (P, N), box.dtype),
                     np.zeros(box.shape[:-2] + (N, N), box.dtype)).copy()


def _back(f, det):
    return f.backward(None, det.copy(), P, np.zeros(det.shape[:-2] + (P, N), det.dtype)).copy()


def test_on_the_fft_frequencies_it_is_the_fft_model_with_the_area_rim():
    """One sample per focal pixel, the dot centred: the samples are the FFT's frequencies, the shares the
    area rim's, so the low-pass is the FFT model's (periodic) to rounding."""
    fft_model = FourierFilterModel(circular_pupil(P), ZernikeDot(np.pi / 2, 1.06, "area"), n_fft=N,
                                   dtype=np.complex128, structured=False)
    u, _, _ = DotLowPass(N, P, N / P, np.pi / 2, 1.06, (0.0, 0.0), np.complex128, oversampling=1).filters()
    box = _box()
    ref = fft_model.propagate(np.pad(box, (N - P) // 2))
    assert np.abs(_apply(u, box) - ref).max() <= 1e-13 * np.abs(ref).max()


@pytest.mark.parametrize("dtype, tol", [(np.complex128, 1e-12), (np.complex64, 1e-5)])
@pytest.mark.parametrize("oversampling, offset", [(1, (0.13, -0.07)), (4, (0.0, 0.0)), (4, (-0.3, 0.21))])
def test_inverse_and_adjoint_are_exact(dtype, tol, oversampling, offset):
    u, inv, adj = DotLowPass(N, P, N / P, 1.9, 1.3, offset, dtype, oversampling=oversampling).filters()
    box = _box().astype(dtype)
    det = _apply(u, box)
    assert np.abs(_back(inv, det) - box).max() <= tol * np.abs(box).max()
    rng = np.random.default_rng(2)
    y = (rng.standard_normal((N, N)) + 1j * rng.standard_normal((N, N))).astype(dtype)
    lhs, rhs = np.vdot(y, det), np.vdot(_back(adj, y), box)
    assert abs(lhs - rhs) <= tol * np.abs(y).sum() * np.abs(det).max()
    # frames batched as one: the same per frame
    two = np.stack([box, 2 * box])
    np.testing.assert_allclose(_apply(u, two)[1], 2 * det, atol=tol * np.abs(det).max())


def _continuous(phase, pupil, theta=np.pi / 2, diameter=1.06, offset=(0.0, 0.0)):
    """The continuous-disk ZWFS's image on the model's n x n window (ZernikeMFT, 128 samples across)."""
    o = (N - P) // 2
    z = ZernikeMFT(N, P, theta, diameter, dot_offset=offset, n_dot=128, centre=o + (P - 1) / 2)
    pad = np.zeros((N, N), complex)
    pad[o:o + P, o:o + P] = pupil * np.exp(1j * phase)
    return z.image(pad)


def test_the_dot_tends_to_the_continuous_disk_where_the_fft_grid_pixelates_it():
    pupil = circular_pupil(P)
    phase = scale_to_rms(von_karman_screen(P, 8.0, seed=4), pupil, 0.3)
    offset = (0.11, -0.06)
    truth = _continuous(phase, pupil, offset=offset)
    box = pupil * np.exp(1j * phase)
    err = {}
    for ov in (1, 2, 4, 8):
        u, _, _ = DotLowPass(N, P, N / P, np.pi / 2, 1.06, offset, np.complex128, oversampling=ov).filters()
        err[ov] = np.abs(np.abs(_apply(u, box)) ** 2 - truth).max() / truth.max()
    model = FourierFilterModel(pupil, ZernikeDot(np.pi / 2, 1.06, "area"), n_fft=N, dtype=np.complex128,
                               apex_offset=offset)
    np.testing.assert_allclose(model.image(phase), np.abs(_apply(model.dot_filters()[0], box)) ** 2, atol=1e-12)
    fft = FourierFilterModel(pupil, ZernikeDot(np.pi / 2, 1.06, "area"), n_fft=N, dtype=np.complex128,
                             apex_offset=offset, structured=False)
    err["fft"] = np.abs(fft.image(phase) - truth).max() / truth.max()
    # measured: 1.8e-2, 4.3e-3, 1.5e-3, 1.2e-3 (the reference's own 128 samples) against the FFT's 1.1e-2
    assert err[8] < err[4] < err[2] < err[1] and err[4] < 0.003 and err[4] < err["fft"] / 5, err


def test_the_model_takes_its_dot_everywhere_it_propagates():
    """Derivative, Jacobian-vector and vector-Jacobian products through the dot's low-pass: against finite
    differences of the image and each other (complex128)."""
    pupil = circular_pupil(P)
    m = FourierFilterModel(pupil, ZernikeDot(2.0, 1.4, "area"), n_fft=N, dtype=np.complex128,
                           apex_offset=(0.05, 0.1))
    assert m.dot_filters() is not None
    assert FourierFilterModel(pupil, ZernikeDot(2.0, 1.4), n_fft=N).dot_filters() is None          # binary rim
    rng = np.random.default_rng(3)
    d = rng.standard_normal((P, P))
    phase = 0.4 * rng.standard_normal((P, P))
    h = 1e-6
    fd = (m.image(h * d) - m.image(-h * d)) / (2 * h)
    np.testing.assert_allclose(m.image_derivative(d), fd, atol=1e-6 * np.abs(fd).max())
    fd = (m.image(phase + h * d) - m.image(phase - h * d)) / (2 * h)
    jvp = m.image_jvp(d[None], phase)[0]
    np.testing.assert_allclose(jvp, fd, atol=1e-6 * np.abs(fd).max())
    w = rng.standard_normal((N, N))
    vjp = m.image_vjp(phase, w)
    assert abs(np.sum(w * jvp) - np.sum(vjp * d)) <= 1e-9 * np.sum(np.abs(w * jvp))
    # the propagation GS and the solvers run is the model's, whatever separable says
    for sep in (True, False):
        prop = Propagation(m, m.fft, separable=sep)
        box = pupil * np.exp(1j * phase)
        np.testing.assert_allclose(prop.forward(box.copy()), m.detector_field(phase), atol=1e-12)
    # f-GS's focal constraint acts on the pupil field's spectrum before the dot: at the true PSF's amplitude it
    # leaves the true field as it is, both ways
    from pipeline.kernels import kernels
    from pipeline.reconstruct.projectors import AmplitudeConstraint
    focal = AmplitudeConstraint(np.abs(m.focal_field(phase)).astype(np.float64), kernels())
    prop = Propagation(m, m.fft, focal=focal)
    det = m.detector_field(phase)
    np.testing.assert_allclose(prop.forward(box.copy()), det, atol=1e-12)
    np.testing.assert_allclose(prop.backward(det.copy()), box, atol=1e-12)


def test_gs_on_the_continuous_disk_small_phase():
    """0.05 rad rms, measured by the continuous disk: GS through the dot's low-pass reaches a fraction of the
    FFT model's error, which pixelates the dot (float32, 200 iterations)."""
    pupil = circular_pupil(P)
    phase = scale_to_rms(von_karman_screen(P, 8.0, seed=2), pupil, 0.05)
    image = _continuous(phase, pupil, theta=np.pi / 2, diameter=1.06).astype(np.float32)
    eps = {}
    for structured in (True, False):
        m = FourierFilterModel(pupil, ZernikeDot(np.pi / 2, 1.06, "area"), n_fft=N, structured=structured)
        eps[structured] = float(relative_error(GerchbergSaxton(m).reconstruct(image, n_iter=200), phase,
                                               pupil > 0))
    assert eps[True] < 0.03 and eps[True] < eps[False] / 3, eps
