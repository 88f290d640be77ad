"""GS's constraints and propagation: a unitary pair, nearest-point projections, and GS as their alternation."""

import numpy as np
import pytest

from pipeline.kernels import NumpyKernels
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil, pad
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton, detector_amplitudes
from pipeline.reconstruct.projectors import AmplitudeConstraint, Propagation


def _model(mask=None):
    return FourierFilterModel(circular_pupil(16), mask or FocalMask.pyramid(1.2), 4, dtype=np.complex128,
                              fft_backend="scipy")


def _field(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


@pytest.mark.parametrize("mask", [FocalMask.pyramid(1.2), FocalMask.pyramid(0.8)])
def test_propagation_is_the_model_and_its_adjoint(mask):
    m = _model(mask)
    prop = Propagation(m, m.fft)
    rng = np.random.default_rng(0)
    box, det = _field(rng, (16, 16)), _field(rng, (m.n_fft, m.n_fft))
    forward = prop.forward(box.copy()).copy()
    # D is the model's own propagation of the pupil field (zero-padded) ...
    np.testing.assert_allclose(forward, m.propagate(pad(box, m.n_fft)), atol=1e-12 * np.abs(forward).max())
    # ... and D^H its adjoint on the pupil box: <D x, y> = <x, D^H y>
    back = prop.backward(det.copy()).copy()
    lhs, rhs = np.vdot(forward, det), np.vdot(box, back)
    assert abs(lhs - rhs) < 1e-12 * abs(lhs)
    # a unit-modulus mask: the propagation keeps the field's energy
    assert np.sum(np.abs(forward) ** 2) == pytest.approx(np.sum(np.abs(box) ** 2), rel=1e-12)


def test_amplitude_constraint_is_the_nearest_field_of_that_modulus():
    rng = np.random.default_rng(1)
    x, a = _field(rng, (2, 8, 8)), np.abs(rng.standard_normal((8, 8)))
    support = rng.random((8, 8)) > 0.3
    for sup in (None, support):
        c = AmplitudeConstraint(a, NumpyKernels, support=sup, shape=x.shape)
        y = c.project(x.copy())
        on = np.ones((8, 8), bool) if sup is None else sup
        np.testing.assert_allclose(np.abs(y)[:, on], np.broadcast_to(a, y.shape)[:, on], rtol=1e-12)
        np.testing.assert_array_equal(y[:, ~on], x[:, ~on])                     # untouched off the support
        np.testing.assert_allclose(c.project(y.copy()), y, rtol=1e-12)          # idempotent
        # nearest: no other field of that modulus on the support is closer to x
        z = np.where(on, a * np.exp(2j * np.pi * rng.random(x.shape)), x)
        assert np.linalg.norm(y - x) <= np.linalg.norm(z - x)


def test_gs_is_the_alternation_of_its_projectors():
    """Three GS iterations written by hand with the projectors: the pupil phase GS reports."""
    m = _model()
    gs = GerchbergSaxton(m, kernels="numpy")
    rng = np.random.default_rng(2)
    image = m.image(0.5 * rng.standard_normal((16, 16)) * m.pupil)
    prop = Propagation(m, m.fft)
    amp = detector_amplitudes(image, gs.energy, m.real_dtype)
    pupil_c = AmplitudeConstraint(m.pupil.astype(float), NumpyKernels)
    detector_c = AmplitudeConstraint(amp, NumpyKernels)
    flat = m.propagate(m.pupil_field(np.zeros((16, 16))))
    det = amp * flat / np.abs(flat)
    for _ in range(2):
        det = detector_c.project(prop.forward(pupil_c.project(prop.backward(det.copy()))).copy())
    box = prop.backward(det.copy())
    np.testing.assert_allclose(gs._phase(box), gs.reconstruct(image, n_iter=3), atol=1e-9)
