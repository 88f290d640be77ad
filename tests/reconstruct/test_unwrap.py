"""Tests for pipeline.reconstruct.unwrap.

The reference answers are analytic: a smooth phase whose neighbour
differences stay below pi is, up to a constant, the exact minimiser of the
least-squares energy built from its own wrapped version, so a correct
unwrapper must return it to solver precision.
"""

import numpy as np
import pytest
import scipy.fft
import scipy.ndimage

from pipeline.reconstruct.unwrap import unwrap_phase

P = 106


def _coords(n=P):
    """Pixel-centre coordinates in pupil diameters, shape (n, n) each."""
    x = (np.arange(n) - (n - 1) / 2) / n
    return np.meshgrid(x, x)


def _circular_pupil(n=P):
    xx, yy = _coords(n)
    return (xx**2 + yy**2 <= 0.25).astype(np.float64)


def _smooth_phase(seed, pupil, rms=4.0, n_modes=12):
    """Sum of low-frequency random plane waves, `rms` rad rms over the pupil."""
    rng = np.random.default_rng(seed)
    xx, yy = _coords(pupil.shape[0])
    phi = np.zeros_like(xx)
    for _ in range(n_modes):
        kx, ky = rng.normal(scale=2.0, size=2)  # cycles per pupil diameter
        a, b = rng.normal(size=2)
        arg = 2 * np.pi * (kx * xx + ky * yy)
        phi += a * np.cos(arg) + b * np.sin(arg)
    inside = pupil > 0
    phi -= phi[inside].mean()
    phi *= rms / phi[inside].std()
    return phi


def _wrap(x):
    return np.angle(np.exp(1j * x))


def _piston_removed(phi, pupil):
    """Reference piston removal (weighted mean), zero outside the pupil."""
    out = phi - np.sum(phi * pupil) / np.sum(pupil)
    return np.where(pupil > 0, out, 0.0)


def _max_inside_step(phi, pupil):
    """Largest |difference| between neighbours that are both in the pupil."""
    m = pupil > 0
    dx = np.abs(np.diff(phi, axis=1))[m[:, 1:] & m[:, :-1]]
    dy = np.abs(np.diff(phi, axis=0))[m[1:, :] & m[:-1, :]]
    return max(dx.max(), dy.max())


@pytest.fixture(scope="module")
def pupil():
    return _circular_pupil()


@pytest.fixture(scope="module")
def phase(pupil):
    phi = _smooth_phase(0, pupil)
    # Preconditions that make the true phase the exact answer.
    assert _max_inside_step(phi, pupil) < np.pi
    assert np.std(phi[pupil > 0]) == pytest.approx(4.0)
    return phi


@pytest.mark.parametrize("method", ["wls", "wls_fast", "skimage"])
def test_recovers_smooth_phase(pupil, phase, method):
    wrapped = _wrap(phase)
    # The test is only meaningful if the phase really wraps.
    assert np.max(np.abs(wrapped - phase)[pupil > 0]) > 2 * np.pi
    out = unwrap_phase(wrapped, pupil, method)
    assert out.shape == wrapped.shape
    assert out.dtype == np.float64
    ref = _piston_removed(phase, pupil)
    assert np.max(np.abs(out - ref)[pupil > 0]) < 1e-6
    assert np.all(out[pupil == 0] == 0)


@pytest.mark.parametrize("method", ["wls", "wls_fast", "skimage", "none"])
def test_batch_matches_separate_calls(pupil, method):
    stack = np.stack([_wrap(_smooth_phase(s, pupil)) for s in (1, 2, 3)])
    batch = unwrap_phase(stack, pupil, method)
    assert batch.shape == stack.shape
    for k in range(3):
        single = unwrap_phase(stack[k], pupil, method)
        assert np.max(np.abs(batch[k] - single)) < 1e-9


def test_multiple_leading_dims(pupil):
    phis = np.stack([_smooth_phase(s, pupil) for s in range(4)]).reshape(2, 2, P, P)
    out = unwrap_phase(_wrap(phis), pupil)
    assert out.shape == (2, 2, P, P)
    for i in range(2):
        for j in range(2):
            ref = _piston_removed(phis[i, j], pupil)
            assert np.max(np.abs(out[i, j] - ref)[pupil > 0]) < 1e-6


def test_none_returns_wrapped_minus_piston(pupil, phase):
    wrapped = _wrap(phase)
    out = unwrap_phase(wrapped, pupil, "none")
    ref = _piston_removed(wrapped, pupil)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12)


def test_out_of_range_input_is_rewrapped(pupil, phase):
    wrapped = _wrap(phase)
    k = np.random.default_rng(7).integers(-3, 4, size=phase.shape)
    shifted = wrapped + 2 * np.pi * k
    for method in ("none", "wls"):
        a = unwrap_phase(shifted, pupil, method)
        b = unwrap_phase(wrapped, pupil, method)
        assert np.max(np.abs(a - b)) < 1e-9
    # "none" on an out-of-range input must give values in (-pi, pi] + piston.
    none = unwrap_phase(shifted, pupil, "none")
    np.testing.assert_allclose(none, _piston_removed(wrapped, pupil), rtol=0, atol=1e-9)


def test_obstruction_and_spider_keep_exact_solution(phase):
    xx, yy = _coords()
    rr = np.hypot(xx, yy)
    pupil = ((rr <= 0.5) & (rr >= 0.15)).astype(np.float64)
    # One spider arm, two pixels wide, from the obstruction to the rim along +y:
    # it cuts the links across it but the annulus stays connected the other way.
    spider = (np.abs(xx) < 1.0 / P) & (yy > 0)
    pupil[spider] = 0.0
    _, n_regions = scipy.ndimage.label(pupil > 0)
    assert n_regions == 1
    assert spider.sum() > 0 and pupil[spider].sum() == 0

    # The phase is single valued, so going around the C shape is consistent.
    assert _max_inside_step(phase, pupil) < np.pi
    out = unwrap_phase(_wrap(phase), pupil, "wls")
    ref = _piston_removed(phase, pupil)
    assert np.max(np.abs(out - ref)[pupil > 0]) < 1e-6
    assert np.all(out[pupil == 0] == 0)


def test_disconnected_regions_exact_up_to_own_piston(phase):
    xx, yy = _coords()
    rr = np.hypot(xx, yy)
    pupil = ((rr <= 0.5) & (rr >= 0.15)).astype(np.float64)
    pupil[np.abs(xx) < 1.0 / P] = 0.0  # full-length spider: two halves
    labels, n_regions = scipy.ndimage.label(pupil > 0)
    assert n_regions == 2
    out = unwrap_phase(_wrap(phase), pupil, "wls")
    for lab in (1, 2):
        err = (out - phase)[labels == lab]
        # Each region is exact up to its own (undetermined) constant.
        assert np.ptp(err) < 1e-6


def test_grey_pupil_exact_and_weighted_piston(phase):
    xx, yy = _coords()
    rr2 = xx**2 + yy**2
    pupil = np.where(rr2 <= 0.25, np.exp(-rr2 / 0.1), 0.0)  # apodised amplitude
    out = unwrap_phase(_wrap(phase), pupil, "wls")
    ref = _piston_removed(phase, pupil)
    assert np.max(np.abs(out - ref)[pupil > 0]) < 1e-6
    # Piston is the pupil-weighted mean, not the plain mean.
    assert abs(np.sum(out * pupil)) / np.sum(pupil) < 1e-12
    assert abs(np.mean(out[pupil > 0])) > 1e-3


def _naive_dct_unwrap(wrapped):
    """Unweighted LS over the full square: L u = D^T W(D psi) by DCT (Neumann)."""
    gx, gy = _wrap(np.diff(wrapped, axis=1)), _wrap(np.diff(wrapped, axis=0))
    rho = np.pad(gx, ((0, 0), (1, 0))) - np.pad(gx, ((0, 0), (0, 1)))
    rho += np.pad(gy, ((1, 0), (0, 0))) - np.pad(gy, ((0, 1), (0, 0)))
    ev = [2 - 2 * np.cos(np.pi * np.arange(n) / n) for n in wrapped.shape]
    lam = ev[0][:, None] + ev[1][None, :]
    lam[0, 0] = np.inf  # drop the undetermined constant
    return scipy.fft.idctn(scipy.fft.dctn(rho, norm="ortho") / lam, norm="ortho")


def test_naive_dct_reference_is_exact_on_full_square(phase):
    # The naive solver is right when the phase is known on the whole square,
    # so its failure below is due to the zero region alone.
    full = np.ones((P, P))
    assert _max_inside_step(phase, full) < np.pi
    out = _naive_dct_unwrap(_wrap(phase))
    assert np.max(np.abs(_piston_removed(out, full) - _piston_removed(phase, full))) < 1e-9


def test_weights_remove_bias_of_zero_region(pupil, phase):
    # Typical data: the wrapped phase is only known (here: 0) inside the pupil.
    wrapped = np.where(pupil > 0, _wrap(phase), 0.0)
    ref = _piston_removed(phase, pupil)
    naive = _naive_dct_unwrap(wrapped)
    naive_err = np.max(np.abs(_piston_removed(naive, pupil) - ref)[pupil > 0])
    wls_err = np.max(np.abs(unwrap_phase(wrapped, pupil, "wls") - ref)[pupil > 0])
    assert naive_err > 1e-2
    assert wls_err < 1e-6


def test_wls_exact_on_full_square_pupil():
    full = np.ones((P, P))
    phi = _smooth_phase(5, full, rms=2.0, n_modes=6)
    assert _max_inside_step(phi, full) < np.pi
    out = unwrap_phase(_wrap(phi), full, "wls")
    assert np.max(np.abs(out - _piston_removed(phi, full))) < 1e-6


def test_noise_robustness(pupil, phase):
    rng = np.random.default_rng(3)
    noisy = _wrap(_wrap(phase) + rng.normal(scale=0.1, size=phase.shape))
    out = unwrap_phase(noisy, pupil, "wls")
    err = (out - _piston_removed(phase, pupil))[pupil > 0]
    assert np.sqrt(np.mean(err**2)) < 0.15


def test_max_iter_reached_returns_best_iterate_without_raising(pupil, phase):
    wrapped = _wrap(phase)
    out = unwrap_phase(wrapped, pupil, "wls", max_iter=1)
    ref = _piston_removed(phase, pupil)
    err1 = np.max(np.abs(out - ref)[pupil > 0])
    assert np.all(np.isfinite(out))
    assert np.all(out[pupil == 0] == 0)
    assert err1 > 1e-6  # max_iter is honoured: one step is not converged
    out5 = unwrap_phase(wrapped, pupil, "wls", max_iter=5)
    assert np.max(np.abs(out5 - ref)[pupil > 0]) < err1


def test_the_info_flags_an_unwrapping_that_did_not_converge(pupil, phase):
    wrapped = np.stack([_wrap(phase), _wrap(0.5 * phase)])
    out, info = unwrap_phase(wrapped, pupil, "wls", return_info=True)
    np.testing.assert_array_equal(out, unwrap_phase(wrapped, pupil, "wls"))    # the same phase with or without
    assert info.converged.shape == (2,) and info.converged.all() and np.all(info.residual <= 1e-9)
    short, info1 = unwrap_phase(wrapped, pupil, "wls", max_iter=1, return_info=True)
    assert not info1.converged.any() and np.all(info1.residual > 1e-9)
    # a loose tolerance stops earlier: converged by its own measure, with a larger residual
    _, loose = unwrap_phase(wrapped, pupil, "wls", tol=1e-2, return_info=True)
    assert loose.converged.all() and np.all(loose.residual <= 1e-2) and np.all(loose.residual > info.residual)
    for method in ("skimage", "none"):
        _, other = unwrap_phase(wrapped, pupil, method, return_info=True)
        assert other.converged.all() and np.all(np.isnan(other.residual))


def test_loose_tolerance_is_less_accurate(pupil, phase):
    ref = _piston_removed(phase, pupil)
    loose = unwrap_phase(_wrap(phase), pupil, "wls", tol=1e-2)
    assert np.max(np.abs(loose - ref)[pupil > 0]) > 1e-6


def test_empty_pupil_gives_zeros():
    out = unwrap_phase(np.full((2, 8, 8), 1.0), np.zeros((8, 8)))
    assert out.shape == (2, 8, 8)
    assert np.all(out == 0)


def test_bool_pupil_accepted(pupil, phase):
    out = unwrap_phase(_wrap(phase), pupil > 0)
    ref = _piston_removed(phase, pupil)
    assert np.max(np.abs(out - ref)[pupil > 0]) < 1e-6


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(method="fft"), "method"),
        (dict(method=None), "method"),
        (dict(pupil=np.ones((8, 8, 1))), "pupil"),
        (dict(pupil=np.ones((8, 9))), "pupil"),
        (dict(pupil=-np.ones((8, 8))), "pupil"),
        (dict(wrapped=np.full((8, 8), np.nan)), "wrapped"),
        (dict(wrapped=np.full((8, 8), np.inf)), "wrapped"),
        (dict(wrapped=np.ones(8)), "wrapped"),
        (dict(tol=0.0), "tol"),
        (dict(tol=-1e-3), "tol"),
        (dict(max_iter=0), "max_iter"),
    ],
)
def test_bad_arguments_raise(kwargs, name):
    args = dict(wrapped=np.zeros((2, 8, 8)), pupil=np.ones((8, 8)), method="wls")
    args.update(kwargs)
    wrapped, pupil, method = args.pop("wrapped"), args.pop("pupil"), args.pop("method")
    with pytest.raises(ValueError, match=name):
        unwrap_phase(wrapped, pupil, method, **args)


@pytest.mark.parametrize("method", ["wls", "wls_fast", "skimage"])
def test_a_pupil_cut_by_vanes_keeps_the_pistons_of_its_pieces(method):
    """Two spider vanes (zero weight) cut the pupil in four: the gradients say nothing across them,
    so each piece's piston comes from the wrapped phase and its 2 pi from continuity."""
    n = 64
    c = np.arange(n) - (n - 1) / 2
    x, y = np.meshgrid(c, c)
    pupil = (np.hypot(x, y) <= n / 2).astype(float)
    pupil[np.abs(x - 3) < 1.5] = 0          # a vertical vane, 3 px
    pupil[np.abs(y + 5) < 1.0] = 0          # a horizontal one, 2 px
    truth = 0.25 * x + 0.004 * (x**2 + y**2) - 0.1 * y     # ~ 13 rad PtV: many wraps
    wrapped = np.angle(np.exp(1j * truth))
    inside = pupil > 0
    got = unwrap_phase(wrapped, pupil, method)
    err = (got - truth)[inside]
    assert np.abs(err - err.mean()).max() < 1e-6


# -- wls_fast: the same minimiser, without iterating ------------------------------------------------------


def _seal_pupil(n=P):
    """SEAL's segmented-pupil stand-in: a 15 % obstruction and four 2-px vanes (the pupil in pieces)."""
    xx, yy = _coords(n)
    r = np.hypot(xx, yy)
    pupil = ((r <= 0.5) & (r >= 0.075)).astype(float)
    pupil[(np.abs(xx) < 1.0 / n) | (np.abs(yy) < 1.0 / n)] = 0.0
    return pupil


@pytest.mark.parametrize("make_pupil", [_circular_pupil, _seal_pupil])
def test_wls_fast_is_wls_where_residues_make_the_solve_necessary(make_pupil):
    """Noisy maps have residues (no zero-residual answer): the direct solve must find wls's minimiser, which
    conjugate gradients reach to their tolerance; on maps without residues both are the truth."""
    pupil = make_pupil()
    rng = np.random.default_rng(3)
    for seed, noise in ((4, 0.0), (5, 0.6), (6, 1.2)):
        truth = _smooth_phase(seed, pupil, rms=2.5)
        wrapped = _wrap(truth + noise * rng.normal(size=truth.shape))
        ref = unwrap_phase(wrapped, pupil, "wls", tol=1e-12, max_iter=2000)
        got, info = unwrap_phase(wrapped, pupil, "wls_fast", return_info=True)
        scale = np.abs(ref).max()
        assert np.abs(got - ref).max() < 1e-8 * scale and info.residual < 1e-10
        if noise == 0:
            assert np.abs(got - _piston_removed(truth, pupil))[pupil > 0].max() < 1e-9 * scale


def test_wls_fast_skips_the_solve_without_a_wrap_and_is_exact():
    """A closed-loop residual (a von Karman screen of 0.4 rad rms, HCIpy's) never wraps around its own
    mean: the answer is the map itself, piston removed, to rounding; with an offset of pi it wraps at
    the pupil's mean phase, and recentring still finds it."""
    from pipeline.atmosphere import scale_to_rms, von_karman_screen

    pupil = _circular_pupil()
    truth = scale_to_rms(von_karman_screen(P, 16.0, seed=2, pupil=pupil), pupil, 0.4)
    for offset in (0.0, np.pi, -2.5):
        wrapped = _wrap(truth + offset) * (pupil > 0)
        got = unwrap_phase(wrapped, pupil, "wls_fast")
        assert np.abs(got - _piston_removed(truth, pupil)).max() < 1e-12
        np.testing.assert_allclose(got, unwrap_phase(wrapped, pupil, "wls"), atol=1e-8)


def test_wls_fast_on_a_grey_pupil_is_wls():
    """A grey amplitude (apodised edge) weighs the links: the factorization must weigh them as wls does."""
    xx, yy = _coords()
    r = np.hypot(xx, yy)
    pupil = np.clip((0.5 - r) / 0.08, 0, 1) ** 0.5
    truth = _smooth_phase(7, pupil, rms=3.0)
    wrapped = _wrap(truth + 0.4 * np.random.default_rng(8).normal(size=truth.shape))
    np.testing.assert_allclose(unwrap_phase(wrapped, pupil, "wls_fast"),
                               unwrap_phase(wrapped, pupil, "wls", tol=1e-12, max_iter=3000), atol=1e-7)


def test_wls_fast_keeps_one_factorization_per_pupil():
    """Pupils alternate (a study on several): each keeps its own factorization, none is reused for another."""
    pupils = [_circular_pupil(48), _seal_pupil(48), _circular_pupil(40)]
    truths = [_smooth_phase(9, p, rms=3.0) for p in pupils]
    noise = np.random.default_rng(10).normal(size=(48, 48))   # residues: every call solves
    for _ in range(2):
        for p, t in zip(pupils, truths):
            wrapped = _wrap(t[: p.shape[0], : p.shape[0]] + 0.8 * noise[: p.shape[0], : p.shape[0]])
            np.testing.assert_allclose(unwrap_phase(wrapped, p, "wls_fast"),
                                       unwrap_phase(wrapped, p, "wls", tol=1e-12, max_iter=2000), atol=1e-7)
