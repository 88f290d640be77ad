"""Tests for pipeline.atmosphere: von Karman screens (HCIpy), frozen flow, and rms helpers.

The statistical reference is the von Karman phase structure function
D(r) = 2 int (1 - J0(2 pi k r)) Phi(k) 2 pi k dk with Phi(k) = 0.023 r0^(-5/3)
(k^2 + L0^-2)^(-11/6), integrated over the band an FFT screen can hold:
k from 1 / (oversampling D) (the screen's extent) to the pixel Nyquist
frequency. (Kolmogorov's 6.88 (r/r0)^(5/3) is the L0 -> inf, full-band limit;
the band limits alone put HCIpy's screens 20-40% below it at these scales.)
"""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import j0

from pipeline.atmosphere import FrozenFlowScreen, pupil_rms, remove_piston, scale_to_rms, von_karman_screen
from pipeline.optics.pupil import circular_pupil


def _structure_function(ph, inside, r):
    """Mean of (phi(x + r) - phi(x))^2 over pixel pairs inside the pupil, along x and y."""
    mx = inside[:, r:] & inside[:, :-r]
    my = inside[r:, :] & inside[:-r, :]
    return 0.5 * (((ph[:, r:] - ph[:, :-r]) ** 2)[mx].mean() + ((ph[r:, :] - ph[:-r, :]) ** 2)[my].mean())


def _von_karman_d(r, r0, l0, k_min, k_max):
    f = lambda k: 2 * (1 - j0(2 * np.pi * k * r)) * 0.023 * r0 ** (-5 / 3) * (k**2 + l0**-2) ** (-11 / 6) * 2 * np.pi * k
    return quad(f, k_min, k_max, limit=400)[0]


def test_seeded_and_deterministic():
    a = von_karman_screen(32, 4, seed=7)
    np.testing.assert_array_equal(a, von_karman_screen(32, 4, seed=7))
    assert np.abs(a - von_karman_screen(32, 4, seed=8)).max() > 0.1
    np.testing.assert_array_equal(von_karman_screen(32, 4, seed=np.random.SeedSequence(5)),
                                  von_karman_screen(32, 4, seed=np.random.SeedSequence(5)))


def test_zero_mean_and_zero_outside():
    pupil = circular_pupil(32)
    a = von_karman_screen(32, 8, seed=1)
    assert a.shape == (32, 32)
    assert np.all(a[pupil == 0] == 0)
    assert abs(np.sum(a * pupil)) < 1e-9 * np.sum(np.abs(a))


def test_amplitude_scales_as_d_over_r0_to_the_5_6():
    """The same seed draws the same random field; the spectrum scales as
    r0^(-5/3), so the phase scales exactly as (D/r0)^(5/6)."""
    a = von_karman_screen(32, 1, seed=5)
    b = von_karman_screen(32, 8, seed=5)
    np.testing.assert_allclose(b, a * 8 ** (5 / 6), rtol=1e-10, atol=1e-12)


def test_structure_function_matches_von_karman():
    """Ten 64-px screens at D/r0 = 4 (default L0 = 25/8 D, oversampling 4):
    the mean structure function at 2, 4 and 8 px is the band-limited von
    Karman one within 25% (generous: ten screens, and the discrete band edges
    are only approximated by the integral; measured ratios 0.96, 0.92, 0.86). A
    wrong r0 scaling (e.g. (D/r0)^(5/3) in amplitude) would be off by 3x."""
    p, dr0, ov = 64, 4.0, 4
    inside = circular_pupil(p) > 0
    screens = [von_karman_screen(p, dr0, seed=s) for s in range(10)]
    for r in (2, 4, 8):
        measured = np.mean([_structure_function(ph, inside, r) for ph in screens])
        expected = _von_karman_d(r / p, 1 / dr0, 25 / 8, 1 / ov, p / 2)
        assert measured == pytest.approx(expected, rel=0.25), r


def test_structure_function_ratio_between_strengths():
    """Independent seeds at D/r0 = 2 and 8: D(r) ratio (8/2)^(5/3) = 10.1
    within 25% (statistical over eight screens each; measured ratio 1.10 x 10.1)."""
    p = 64
    inside = circular_pupil(p) > 0
    d2 = np.mean([_structure_function(von_karman_screen(p, 2, seed=s), inside, 4) for s in range(8)])
    d8 = np.mean([_structure_function(von_karman_screen(p, 8, seed=100 + s), inside, 4) for s in range(8)])
    assert d8 / d2 == pytest.approx(4 ** (5 / 3), rel=0.25)


def test_scale_to_rms_hits_the_target():
    pupil = circular_pupil(32)
    screens = np.stack([von_karman_screen(32, 4, seed=s) + 1.0 for s in range(3)])
    out = scale_to_rms(screens, pupil, 0.25)
    np.testing.assert_allclose(pupil_rms(out, pupil), 0.25, rtol=1e-12)
    np.testing.assert_allclose(np.sum(out * pupil, axis=(-2, -1)), 0, atol=1e-10)
    # a flat map stays flat (no division by zero)
    assert np.all(scale_to_rms(np.zeros((32, 32)), pupil, 1.0) == 0)


def test_remove_piston_and_rms():
    pupil = circular_pupil(16)
    x = np.arange(16)[None, :] * np.ones((16, 1))
    p = remove_piston(x + 5, pupil)
    assert abs(np.sum(p * pupil)) < 1e-10
    ref = x[pupil > 0]
    assert pupil_rms(x, pupil) == pytest.approx(ref.std(), rel=1e-12)


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_px=32, d_over_r0=0), "d_over_r0"), (dict(n_px=32, d_over_r0=-1), "d_over_r0"),
    (dict(n_px=32, d_over_r0=4, l0_over_d=0), "l0_over_d"), (dict(n_px=1, d_over_r0=4), "n_px"),
    (dict(n_px=0, d_over_r0=4), "n_px"),
])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        von_karman_screen(**kwargs)


def test_hcipy_screens_run_without_fft_warnings():
    """With mkl_fft installed, HCIpy's own FFT would try it first and warn on every call (mkl_fft 2
    rejects its overwrite_x); pipeline.hcipy_import steers it to scipy."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        screen = von_karman_screen(32, 8.0, 3.0, seed=0)
    assert np.all(np.isfinite(screen))


# -- frozen flow ------------------------------------------------------------------------------------

def _moved(a, b, pupil, dx, dy):
    """rms of ``b - a`` moved by (dx, dy) whole pixels, where both pupils overlap, piston removed, over rms(a)."""
    n = a.shape[0]
    ys, xs = slice(max(dy, 0), n + min(dy, 0)), slice(max(dx, 0), n + min(dx, 0))
    ys0, xs0 = slice(max(-dy, 0), n + min(-dy, 0)), slice(max(-dx, 0), n + min(-dx, 0))
    both = (pupil[ys, xs] > 0) & (pupil[ys0, xs0] > 0)
    d = (b[ys, xs] - a[ys0, xs0])[both]
    return float(np.std(d) / np.std(a[pupil > 0]))


@pytest.mark.parametrize("direction, dx, dy", [(0.0, 3, 0), (90.0, 0, 3), (180.0, -3, 0)])
def test_frozen_flow_moves_by_wind_times_time_over_pixel_scale(direction, dx, dy):
    n, diameter, rate = 64, 8.0, 500.0
    wind = 3 * (diameter / n) * rate                 # 3 pixels per frame
    s = FrozenFlowScreen(n, 16.0, 25 / 8, diameter, wind, rate, seed=4, direction=direction)
    np.testing.assert_allclose(s.shift_per_frame, [dx, dy], atol=1e-12)
    f0, f1, f2 = s(0).copy(), s(1).copy(), s(2).copy()
    assert _moved(f0, f1, s.pupil, dx, dy) < 1e-9 and _moved(f0, f2, s.pupil, 2 * dx, 2 * dy) < 1e-9
    # and not the other way round, nor standing still
    assert _moved(f0, f1, s.pupil, -dx, -dy) > 0.1 and _moved(f0, f1, s.pupil, 0, 0) > 0.1


def test_frozen_flow_moves_by_sub_pixel_steps_and_starts_on_the_static_screen():
    n, diameter, rate = 64, 8.0, 1000.0
    s = FrozenFlowScreen(n, 16.0, 25 / 8, diameter, 0.5 * (diameter / n) * rate, rate, seed=9)
    f0 = s(0).copy()
    np.testing.assert_array_equal(f0, von_karman_screen(n, 16.0, 25 / 8, seed=9))
    f1, f2 = s(1).copy(), s(2).copy()
    assert _moved(f0, f2, s.pupil, 1, 0) < 1e-9      # two half-pixel frames: one whole pixel
    assert _moved(f0, f1, s.pupil, 1, 0) > 0.05 and _moved(f0, f1, s.pupil, 0, 0) > 0.05
    # the half-pixel frame is still a von Karman screen of the same strength
    assert abs(pupil_rms(f1, s.pupil) / pupil_rms(f0, s.pupil) - 1) < 0.1


def test_frozen_flow_refuses_frames_past_its_periodic_layer():
    s = FrozenFlowScreen(32, 8.0, 25 / 8, 8.0, 8.0 * 100, 100.0, seed=1)   # one pupil per frame
    s(3)
    with pytest.raises(ValueError, match="pupil diameters"):
        s(4)
    with pytest.raises(ValueError, match="wind_speed"):
        FrozenFlowScreen(32, 8.0, 25 / 8, 8.0, -1.0, 100.0)


def test_zernike_variances_kolmogorov_closed_form_and_noll():
    """Without an outer scale the integral has a closed form (Bessel's ``int x^-l J_v^2``, Gamma functions):
    the quadrature agrees to 1e-5 up to radial order 30, and tilt is Noll's 0.449 (D/r0)^(5/3) (to 1 %)."""
    from scipy.special import gamma

    from pipeline.atmosphere import zernike_variances
    from pipeline.basis.zernike import radial_order

    noll = np.array([2, 4, 7, 11, 16, 56, 500])
    got = zernike_variances(noll, 2.0)
    lam = 14 / 3
    for j, v in zip(noll, got):
        n = int(radial_order(j))
        nu = n + 1
        bessel = gamma(lam) * gamma(nu + (1 - lam) / 2) / (2**lam * gamma((1 + lam) / 2) ** 2
                                                              * gamma(nu + (1 + lam) / 2))
        closed = 2 * np.pi * (n + 1) * 0.023 * np.pi ** (5 / 3) * 4 * bessel * 2.0 ** (5 / 3)
        assert v == pytest.approx(closed, rel=1e-5), j
    assert got[0] / 2.0 ** (5 / 3) == pytest.approx(0.449, rel=0.01)


def test_zernike_variances_match_hcipy_screens():
    """300 HCIpy von Karman screens (D/r0 = 4, L0 = 3.125 D) projected on the modes: each radial order's mean
    coefficient variance is within [0.8, 1.1] of the integral's (0.88-0.98 measured: the finite screen's low
    orders, and 300 draws' spread of 8 % / sqrt(n + 1)); the outer scale lowers tilt most."""
    from pipeline.atmosphere import zernike_variances
    from pipeline.basis.zernike import ZernikeBasis, radial_order
    from pipeline.optics.pupil import circular_pupil

    basis = ZernikeBasis(20, 32, pupil=circular_pupil(32))
    c = np.array([basis.project(von_karman_screen(32, 4.0, 3.125, seed=s)) for s in range(300)])
    theory = zernike_variances(basis.noll, 4.0, 3.125)
    n = radial_order(basis.noll)
    for k in range(1, 6):
        assert 0.8 < c.var(axis=0)[n == k].mean() / theory[n == k].mean() < 1.1, k
    kolmogorov = zernike_variances(basis.noll, 4.0)
    assert np.all(theory < kolmogorov)
    assert theory[0] / kolmogorov[0] < theory[-1] / kolmogorov[-1]


@pytest.mark.parametrize("n, d_over_r0, l0, seed", [(64, 8.0, 25 / 8, 3), (48, 32.0, 3.0, 12345),
                                                    (40, 1.0, 10.0, np.random.SeedSequence([7, 2]))])
def test_screen_is_hcipys_finite_layer_bit_for_bit(n, d_over_r0, l0, seed):
    """The screen is HCIpy's FiniteAtmosphericLayer's at the same seed (its noise factory is built once and
    reused: the reuse moves no number), twice in a row and in any order."""
    from pipeline.hcipy_import import hcipy as import_hcipy
    hcipy = import_hcipy()
    s = int(seed.generate_state(1, dtype=np.uint32)[0]) if isinstance(seed, np.random.SeedSequence) else seed
    cn2 = hcipy.Cn_squared_from_fried_parameter(1.0 / d_over_r0, 500e-9)
    layer = hcipy.FiniteAtmosphericLayer(hcipy.make_pupil_grid(n, 1.0), cn2, L0=l0, oversampling=4, seed=s)
    disk = circular_pupil(n) > 0
    ref = remove_piston(np.asarray(layer.phase_for(500e-9)).reshape(n, n), disk)
    other = von_karman_screen(n, d_over_r0, l0, s + 1, pupil=disk)
    np.testing.assert_array_equal(von_karman_screen(n, d_over_r0, l0, seed, pupil=disk), ref)
    np.testing.assert_array_equal(von_karman_screen(n, d_over_r0, l0, s + 1, pupil=disk), other)
    np.testing.assert_array_equal(von_karman_screen(n, d_over_r0, l0, seed, pupil=disk), ref)
    assert not np.array_equal(other, ref)
