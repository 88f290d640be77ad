"""Tests for pipeline.fft: orthonormal 2-D FFTs over the last two axes.

References: numpy's FFT divided by sqrt(N^2) (independent implementation),
Parseval's identity, and the backends against each other. The stacked-batch
case guards against a known library pitfall (normalisation by B N^2 instead
of N^2 on (B, N, N) inputs).
"""

import numpy as np
import pytest

from pipeline.fft import BACKENDS, FFT2, available_backends

BACKENDS_HERE = available_backends()
needs_ducc0 = pytest.mark.skipif("ducc0" not in BACKENDS_HERE, reason="ducc0 not installed")


def _field(shape, dtype, seed=0):
    rng = np.random.default_rng(seed)
    return (rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(dtype)


def _tol(dtype):
    return 1e-5 if np.dtype(dtype) == np.complex64 else 1e-12


@pytest.mark.parametrize("backend", BACKENDS_HERE)
@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_matches_numpy_orthonormal(backend, dtype):
    fft = FFT2(backend)
    x = _field((3, 24, 24), dtype)
    ref = np.fft.fft2(x.astype(np.complex128)) / 24
    np.testing.assert_allclose(fft.forward(x), ref, atol=_tol(dtype) * np.abs(ref).max())
    refi = np.fft.ifft2(x.astype(np.complex128)) * 24
    np.testing.assert_allclose(fft.inverse(x), refi, atol=_tol(dtype) * np.abs(refi).max())


@pytest.mark.parametrize("backend", BACKENDS_HERE)
@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_round_trip_and_parseval(backend, dtype):
    fft = FFT2(backend)
    x = _field((2, 5, 30, 30), dtype, seed=1)
    y = fft.forward(x)
    assert y.dtype == np.dtype(dtype) and y.shape == x.shape
    np.testing.assert_allclose(fft.inverse(y), x, atol=_tol(dtype) * 10)
    e_x = np.sum(np.abs(x.astype(np.complex128)) ** 2, axis=(-2, -1))
    e_y = np.sum(np.abs(y.astype(np.complex128)) ** 2, axis=(-2, -1))
    np.testing.assert_allclose(e_y, e_x, rtol=_tol(dtype) * 10)


@pytest.mark.parametrize("backend", BACKENDS_HERE)
def test_stacked_batch_is_normalised_per_frame(backend):
    fft = FFT2(backend)
    x = _field((7, 16, 16), np.complex128, seed=2)
    batch = fft.inverse(x)
    for b in range(7):
        np.testing.assert_allclose(batch[b], fft.inverse(x[b]), atol=1e-12)


@needs_ducc0
@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_backends_agree(dtype):
    x = _field((2, 40, 40), dtype, seed=3)
    a, b = FFT2("scipy"), FFT2("ducc0")
    np.testing.assert_allclose(a.forward(x), b.forward(x), atol=_tol(dtype) * 10)
    np.testing.assert_allclose(a.inverse(x), b.inverse(x), atol=_tol(dtype) * 10)


@pytest.mark.parametrize("backend", BACKENDS_HERE)
@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_in_place(backend, dtype):
    fft = FFT2(backend)
    x = _field((2, 20, 20), dtype, seed=4)
    ref = fft.forward(x.copy())
    work = x.copy()
    out = fft.forward(work, out=work)
    assert out is work
    np.testing.assert_allclose(work, ref, atol=_tol(dtype) * 10)
    back = fft.inverse(work, out=work)
    assert back is work
    np.testing.assert_allclose(work, x, atol=_tol(dtype) * 10)
    # a separate output buffer leaves the input alone
    buf = np.empty_like(x)
    res = fft.forward(x, out=buf)
    assert res is buf
    np.testing.assert_allclose(buf, ref, atol=_tol(dtype) * 10)
    np.testing.assert_array_equal(x, _field((2, 20, 20), dtype, seed=4))


def test_auto_and_threads():
    import os

    from pipeline.fft import DEFAULT_ENV

    default = "ducc0" if "ducc0" in BACKENDS_HERE else "scipy"
    assert FFT2("auto").backend == (os.environ.get(DEFAULT_ENV) or default)   # a forced run names its library
    assert set(BACKENDS_HERE) <= set(BACKENDS)
    x = _field((16, 16), np.complex128)
    np.testing.assert_allclose(FFT2("scipy", threads=2).forward(x), FFT2("scipy").forward(x), atol=1e-12)


@pytest.mark.parametrize("kwargs, name", [(dict(backend="fftw"), "backend"), (dict(threads=0), "threads")])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        FFT2(**kwargs)


# -- pruned transforms and FFT lengths (skipped where this version lacks them) -------

needs_pruned = pytest.mark.skipif(not hasattr(FFT2, "forward_padded"), reason="no pruned transforms here")


@needs_pruned
@pytest.mark.parametrize("backend", BACKENDS_HERE)
@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_pruned_transforms_equal_the_full_ones(backend, dtype):
    """forward_padded = forward of the zero-padded box; inverse_cropped = the
    centred crop of the full inverse (what GS uses in place of pad/crop)."""
    from pipeline.optics.pupil import crop, pad

    fft = FFT2(backend)
    p, n = 12, 48
    box = _field((2, p, p), dtype, seed=5)
    out = np.empty((2, n, n), dtype)
    rows = np.empty((2, p, n), dtype)
    got = fft.forward_padded(box.copy(), n, out=out, rows=rows)
    ref = np.fft.fft2(pad(box.astype(np.complex128), n)) / n
    np.testing.assert_allclose(got, ref, atol=_tol(dtype) * 10 * np.abs(ref).max())
    x = _field((2, n, n), dtype, seed=6)
    ref = crop(np.fft.ifft2(x.astype(np.complex128)) * n, p)
    got = fft.inverse_cropped(x.copy(), p, out=np.empty((2, p, n), dtype))
    assert got.shape == (2, p, p)
    np.testing.assert_allclose(got, ref, atol=_tol(dtype) * 10 * np.abs(ref).max())


@pytest.mark.skipif(not hasattr(__import__("pipeline.fft", fromlist=["x"]), "fft_length"),
                    reason="no fft_length here")
def test_fft_length_policies():
    from pipeline.fft import fft_length

    assert fft_length(106, 4) == 424
    n = fft_length(106, 4, "fast")
    assert n >= 424 and n == 432
    for p in (32, 53, 106, 127):
        m = fft_length(p, 4, "fast")
        k = m
        for f in (2, 3, 5):
            while k % f == 0:
                k //= f
        assert k == 1 and m >= 4 * p
    with pytest.raises(ValueError, match=r"^fft_size\b"):
        fft_length(106, 4, "fastest")


# -- auto: the fastest backend per length ---------------------------------------------

@pytest.mark.parametrize("backend", BACKENDS_HERE)
def test_stacked_forward_is_normalised_per_frame(backend):
    """(B, N, N) forward == B single-frame forwards: mkl_fft's own norm="ortho" has scaled by sqrt(B N^2)."""
    fft = FFT2(backend)
    x = _field((5, 32, 32), np.complex64, seed=7)
    batch = fft.forward(x.copy())
    for b in range(5):
        np.testing.assert_allclose(batch[b], np.fft.fft2(x[b].astype(np.complex128)) / 32, atol=1e-5 * 32)


def test_resolve_backend_takes_a_plan_per_length():
    from pipeline.fft import resolve_backend

    assert resolve_backend("scipy", 432) == "scipy"
    assert resolve_backend({"432": "mkl_fft", "1728": "scipy"}, 1728) == "scipy"
    assert resolve_backend({432: "mkl_fft"}, 432) == "mkl_fft"
    assert resolve_backend({"432": "mkl_fft"}, 424) == "auto"      # not planned: auto's default


def test_fastest_keeps_the_preferred_backend_within_the_margin():
    from pipeline.fft import fastest

    t = {432: {"scipy": 1.0, "ducc0": 0.8, "mkl_fft": 0.5}, 1728: {"scipy": 40.0, "ducc0": 38.0}}
    assert fastest(t, prefer="scipy") == {"432": "mkl_fft", "1728": "scipy"}    # 5 % faster is noise
    assert fastest(t, prefer="scipy", margin=0.0) == {"432": "mkl_fft", "1728": "ducc0"}
    assert fastest({96: {"scipy": 2.0, "ducc0": 1.0}}, prefer="mkl_fft") == {"96": "ducc0"}   # preferred absent


def test_time_backends_times_every_installed_backend():
    from pipeline.fft import time_backends

    t = time_backends([24, 32], repeats=2, min_seconds=0.001)
    assert sorted(t) == [24, 32]
    for per in t.values():
        assert sorted(per) == sorted(BACKENDS_HERE) and all(0 < ms < 1e3 for ms in per.values())


def test_the_default_library_can_be_forced_for_a_whole_test_run(monkeypatch):
    from pipeline import fft

    for name in fft.available_backends():
        monkeypatch.setenv(fft.DEFAULT_ENV, name)
        assert fft.FFT2("auto").backend == name
    monkeypatch.setenv(fft.DEFAULT_ENV, "fftw")
    with pytest.raises(ValueError, match=fft.DEFAULT_ENV):
        fft.FFT2("auto")


@pytest.mark.parametrize("backend", available_backends())
@pytest.mark.parametrize("axis", [-1, -2])
def test_filter_along_is_the_transform_the_product_and_the_inverse(backend, axis):
    """A 1-D Fourier filter along either axis (ducc0's one-pass convolution, the others' three passes):
    ``ifft(m . fft(x))`` along that axis to 1e-12 of the result's scale, in place or into another array."""
    rng = np.random.default_rng(9)
    x = rng.normal(size=(2, 12, 20)) + 1j * rng.normal(size=(2, 12, 20))
    n = x.shape[axis]
    m = np.exp(2j * np.pi * rng.random(n))
    shaped = m if axis == -1 else m[:, None]
    want = np.fft.ifft(shaped * np.fft.fft(x, axis=axis), axis=axis)
    fft = FFT2(backend)
    out = np.empty_like(x)
    got = fft.filter_along(x.copy(), axis, shaped, np.fft.ifft(m), out=out)
    np.testing.assert_allclose(got, want, atol=1e-12 * np.abs(want).max())
    y = x.copy()
    np.testing.assert_allclose(fft.filter_along(y, axis, shaped, np.fft.ifft(m), out=y), want,
                               atol=1e-12 * np.abs(want).max())
