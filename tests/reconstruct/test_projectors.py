"""GS's constraints and propagation: a unitary pair, nearest-point projections, and GS as their alternation."""

import numpy as np
import pytest

from pipeline.fft import available_backends
from pipeline.kernels import NumpyKernels
from pipeline.optics.mask import FacetedPyramid, FocalMask, ZernikeDot, separable_factors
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


def _faces_shifted():
    tilts = np.asarray(FocalMask.pyramid(1.2).tilts, float)
    tilts[0] += (0.03, -0.02)                      # one face off: a bench pyramid's faceted shape
    return FocalMask(tilts)


@pytest.mark.parametrize("mask, offset, separable", [
    (FocalMask.pyramid(1.2), (0.0, 0.0), True),
    (FocalMask.pyramid(1.2), (0.13, -0.31), True),     # an apex offset: still a function of fx plus one of fy
    (_faces_shifted(), (0.0, 0.0), False),
    (FacetedPyramid.three_sided(1.2), (0.0, 0.0), False),
    (ZernikeDot(), (0.0, 0.0), False),
])
def test_the_separable_path_is_taken_exactly_where_the_mask_is_rank_one(mask, offset, separable):
    m = FourierFilterModel(circular_pupil(16), mask, 4, dtype=np.complex128, fft_backend="scipy", apex_offset=offset)
    sv = np.linalg.svd(m.mask_field, compute_uv=False)
    assert (sv[1] / sv[0] < 1e-12) == separable, sv[:2] / sv[0]
    assert (Propagation(m, m.fft).separable is not None) == separable
    assert (separable_factors(m.mask_field) is not None) == separable


@pytest.mark.parametrize("backend", available_backends())
@pytest.mark.parametrize("frames", [None, 3])
def test_the_separable_path_is_the_2d_one(frames, backend):
    """U X = U_y X U_x^T: forward, inverse and adjoint through two 1-D filters (ducc0's one-pass convolution,
    the others' transform, product and inverse) equal the 2-D propagation to 1e-12 of the field's scale
    (complex128), with the box handed in place as GS hands it."""
    m = FourierFilterModel(circular_pupil(16), FocalMask.pyramid(1.2), 4, dtype=np.complex128,
                           fft_backend=backend, apex_offset=(0.2, -0.1))
    sep, flat = Propagation(m, m.fft, frames=frames), Propagation(m, m.fft, frames=frames, separable=False)
    assert sep.separable is not None and flat.separable is None
    rng = np.random.default_rng(5)
    lead = () if frames is None else (frames,)
    box, det = _field(rng, lead + (16, 16)), _field(rng, lead + (m.n_fft, m.n_fft))
    a, b = sep.forward(box.copy()).copy(), flat.forward(box.copy()).copy()
    np.testing.assert_allclose(a, b, atol=1e-12 * np.abs(b).max())
    for adjoint in (False, True):
        a, b = sep.backward(det.copy(), adjoint).copy(), flat.backward(det.copy(), adjoint).copy()
        np.testing.assert_allclose(a, b, atol=1e-12 * np.abs(b).max())
    view = sep.backward(det.copy())                   # a view of the rows buffer: forward takes it in place
    view[...] = box
    np.testing.assert_allclose(sep.forward(view).copy(), flat.forward(box.copy()), atol=1e-12 * np.abs(b).max())
