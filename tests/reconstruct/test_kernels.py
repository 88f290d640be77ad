"""Tests for pipeline.kernels: the GS iteration's elementwise steps, fused (numba) and NumPy.

The NumPy implementation is the reference; each step is also checked against
what it must be (``|x|`` replaced by the amplitude, the phase kept, the field
left alone off the support), and whole GS runs on the two agree to the
rounding of the field's precision.
"""

import numpy as np
import pytest

from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline import kernels as K
from pipeline.reconstruct.gs import GerchbergSaxton

needs_numba = pytest.mark.skipif("numba" not in K.available(), reason="numba not installed")
DTYPES = [(np.complex64, np.float32), (np.complex128, np.float64)]


def _field(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(dtype)


def _eps(dtype):
    return np.finfo(np.empty(0, dtype).real.dtype).eps


@needs_numba
@pytest.mark.parametrize("cd, rd", DTYPES)
def test_fused_steps_equal_numpy_to_rounding(cd, rd):
    """Each step, numba against NumPy: within a few ulps of the array's scale."""
    n = 48
    x = _field((2, n, n), cd, 1)
    a = np.random.default_rng(3).uniform(0, 2, (2, n, n)).astype(rd)
    s = np.random.default_rng(4).random((n, n)) > 0.5
    tol = 4 * _eps(cd)
    for step, args in (("project", (a,)), ("project_on_support", (a, s))):
        got, ref = x.copy(), x.copy()
        getattr(K.NumbaKernels, step)(got, *args, np.empty((2, n, n), rd))
        getattr(K.NumpyKernels, step)(ref, *args, np.empty((2, n, n), rd))
        assert np.abs(got - ref).max() <= tol * np.abs(ref).max(), step
    e = _field((2, n, n), cd, 10)
    for step in ("intensity", "add_intensity"):
        got, ref = np.ones((2, n, n), rd), np.ones((2, n, n), rd)
        getattr(K.NumbaKernels, step)(got, e)
        getattr(K.NumpyKernels, step)(ref, e)
        assert np.abs(got - ref).max() <= tol * np.abs(ref).max(), step
    e0 = _field((n, n), cd, 11)          # one frame serving both frames of e, as a flat field does
    for a in (e0, _field((2, n, n), cd, 12)):
        got, ref = np.ones((2, n, n), rd), np.ones((2, n, n), rd)
        K.NumbaKernels.add_cross(got, a, e)
        K.NumpyKernels.add_cross(ref, a, e)
        assert np.abs(got - ref).max() <= tol * np.abs(ref).max(), "add_cross"


@pytest.mark.parametrize("impl", K.available())
def test_add_cross_is_twice_the_real_part_of_the_product(impl):
    """``out + 2 Re(conj(a) e)``, against NumPy's complex product in float64."""
    n = 24
    a, e = _field((n, n), np.complex128, 20), _field((3, n, n), np.complex128, 21)
    out = np.full((3, n, n), 0.5)
    K.kernels(impl).add_cross(out, a, e)
    np.testing.assert_allclose(out, 0.5 + 2 * (np.conj(a) * e).real, rtol=0, atol=1e-14)


@pytest.mark.parametrize("impl", K.available())
@pytest.mark.parametrize("cd, rd", DTYPES)
def test_projection_replaces_the_modulus_and_keeps_the_phase(impl, cd, rd):
    k = K.kernels(impl)
    n = 32
    x = _field((1, n, n), cd, 5)
    x[0, 3, 4] = 0                                        # a zero stays zero (no NaN)
    x[0, 7, 8] = 3e-25 * (0.6 - 0.8j)                     # |x|² below float32's smallest normal
    a = np.random.default_rng(6).uniform(0.1, 3, (1, n, n)).astype(rd)
    y = x.copy()
    k.project(y, a, np.empty((1, n, n), rd))
    keep = np.abs(x) > 0
    eps = _eps(cd)
    assert np.all(np.abs(np.abs(y[keep]) - a[keep]) <= 4 * eps * a[keep])
    assert np.all(np.abs(np.angle(y[keep] * np.conj(x[keep]))) <= 4 * eps)
    assert y[0, 3, 4] == 0


@pytest.mark.parametrize("impl", K.available())
def test_projection_on_a_support_leaves_the_rest_untouched(impl):
    k = K.kernels(impl)
    n = 32
    x = _field((1, n, n), np.complex64, 7)
    a = np.full((1, n, n), 2.0, np.float32)
    s = np.zeros((n, n), bool)
    s[8:20, 5:30] = True
    y = x.copy()
    k.project_on_support(y, a, s, np.empty((1, n, n), np.float32))
    assert np.array_equal(y[0][~s], x[0][~s])            # bit for bit off the support
    np.testing.assert_allclose(np.abs(y[0][s]), 2.0, rtol=1e-6)


@pytest.mark.parametrize("impl", K.available())
def test_steps_write_through_strided_views(impl):
    """GS projects the pupil's box inside a wider row buffer: the kernels write in place there."""
    k = K.kernels(impl)
    rows = _field((1, 10, 40), np.complex64, 8)
    before = rows.copy()
    box = rows[..., 15:25]
    k.project(box, np.ones((10, 10), np.float32), np.empty((1, 10, 10), np.float32))
    np.testing.assert_allclose(np.abs(rows[..., 15:25]), 1.0, rtol=1e-6)
    assert np.array_equal(rows[..., :15], before[..., :15]) and np.array_equal(rows[..., 25:], before[..., 25:])


@needs_numba
@pytest.mark.parametrize("cd, tol", [(np.complex64, 1e-5), (np.complex128, 1e-12)])
def test_gs_on_fused_kernels_equals_gs_on_numpy(cd, tol):
    """25 iterations, the plain loop, f-GS on a support and a detector support: the same phases to
    rounding (measured: 4e-7 rad in complex64, 1e-15 in complex128, on phases of order 1 rad)."""
    p = 24
    model = PyramidModel(circular_pupil(p), FocalMask.pyramid(1.2), 4, dtype=cd)
    phase = np.random.default_rng(9).normal(size=(2, p, p)) * 0.5 * model.pupil
    images = model.image(phase)
    n = model.n_fft
    support = np.zeros((n, n), bool)
    support[n // 2 - 12:n // 2 + 12, n // 2 - 12:n // 2 + 12] = True
    detector = np.ones((n, n), bool)
    detector[:6] = False
    cases = ({}, {"focal_amplitude": np.sqrt(model.psf(phase)), "focal_support": support},
             {"detector_support": detector, "images": model.image(phase)})
    for kw in cases:
        kw = dict(kw)
        im = kw.pop("images", images)
        a = GerchbergSaxton(model, kernels="numba").reconstruct(im, n_iter=25, **kw)
        b = GerchbergSaxton(model, kernels="numpy").reconstruct(im, n_iter=25, **kw)
        assert np.abs(a - b).max() <= tol * np.pi, sorted(kw)


def test_choice_of_implementation(monkeypatch):
    monkeypatch.delenv(K.KERNELS_ENV, raising=False)
    assert K.kernels().name == K.available()[0]          # numba where installed
    monkeypatch.setenv(K.KERNELS_ENV, "numpy")
    assert K.kernels().name == "numpy"
    model = PyramidModel(circular_pupil(16), FocalMask.pyramid(1.2), 4)
    assert GerchbergSaxton(model).kernels.name == "numpy"
    monkeypatch.setenv(K.KERNELS_ENV, "cuda")
    with pytest.raises(ValueError, match=K.KERNELS_ENV):
        K.kernels()
    with pytest.raises(ValueError, match=r"^kernels: unknown"):
        K.kernels("numexpr")
    if "numba" not in K.available():
        with pytest.raises(ValueError, match="numba"):
            K.kernels("numba")


@needs_numba
@pytest.mark.parametrize("cd, rd", DTYPES)
def test_solver_steps_equal_numpy_to_rounding(cd, rd):
    """The solvers' steps (RAAR's reflection and relaxation, the amplitude and Poisson residuals), numba
    against NumPy: fields within a few ulps of their scale, costs to 1e-6 relative (float64 sums)."""
    n = 40
    rng = np.random.default_rng(5)
    x = _field((n, n), cd, 2)
    a = rng.uniform(0, 2, (n, n)).astype(rd)
    s = rng.random((n, n)) > 0.3
    x[3, 4] = 0                                     # |x| = 0: no direction, 0 out
    tol = 4 * _eps(cd)
    lo, hi = np.maximum(a - 0.3, 0).astype(rd), (a + 0.3).astype(rd)
    hi[~s] = np.inf
    lo[~s] = 0
    out = [[np.empty_like(x), np.empty_like(x)] for _ in range(2)]
    K.NumbaKernels.modulus_reflect(x, lo, hi, *out[0])
    K.NumpyKernels.modulus_reflect(x, lo, hi, *out[1])
    for got, ref in zip(*out):
        assert np.abs(got - ref).max() <= tol * np.abs(ref).max()
    m, on = np.abs(out[1][0]), s & (np.abs(x) > 0)
    assert np.all(m[on] >= lo[on] * (1 - 4 * tol)) and np.all(m[on] <= hi[on] * (1 + 4 * tol))
    assert m[3, 4] == 0
    np.testing.assert_allclose(out[1][1], 2 * out[1][0] - x, atol=tol * 4 * np.abs(x).max())
    p, y = _field((n, n), cd, 3), _field((n, n), cd, 4)
    got, ref = x.copy(), x.copy()
    K.NumbaKernels.relax(got, p, y, 0.9)
    K.NumpyKernels.relax(ref, p, y, 0.9)
    assert np.abs(got - ref).max() <= tol * 4 * np.abs(ref).max()
    for support in (None, s):
        got, ref = x.copy(), x.copy()
        c1 = K.NumbaKernels.amplitude_residual(got, a, support)
        c2 = K.NumpyKernels.amplitude_residual(ref, a, support)
        assert abs(c1 - c2) <= 1e-6 * abs(c2)
        assert np.abs(got - ref).max() <= tol * 4 * np.abs(ref).max()
        counts = rng.poisson(5, (n, n)).astype(float)
        got, ref = x.copy(), x.copy()
        d1 = K.NumbaKernels.poisson_residual(got, counts + 1.0, 3.0, 1.0, support)
        d2 = K.NumpyKernels.poisson_residual(ref, counts + 1.0, 3.0, 1.0, support)
        assert abs(d1 - d2) <= 1e-12 * abs(d2)
        assert np.abs(got - ref).max() <= tol * 4 * np.abs(ref).max()
