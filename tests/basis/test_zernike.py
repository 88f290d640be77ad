"""Tests for pipeline.basis.zernike: Noll-ordered, Noll-normalised Zernike modes.

The reference is Noll (1976, JOSA 66, 207), written out here independently
of HCIpy: with rho = r / R and theta from +x (columns) towards +y (rows),

    Z2 = 2 rho cos t,  Z3 = 2 rho sin t,  Z4 = sqrt3 (2 rho^2 - 1),
    Z5 = sqrt6 rho^2 sin 2t,  Z6 = sqrt6 rho^2 cos 2t,
    Z7 = sqrt8 (3 rho^3 - 2 rho) sin t,  Z8 = sqrt8 (3 rho^3 - 2 rho) cos t,
    Z9 = sqrt8 rho^3 sin 3t,  Z10 = sqrt8 rho^3 cos 3t,
    Z11 = sqrt5 (6 rho^4 - 6 rho^2 + 1)

(even j: cos, odd j: sin), each of unit rms over the continuous unit disk.
On a pixelated disk the rms and orthogonality hold to the disk's
discretisation error, which grows with the radial order and shrinks with
the pixel count.
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.pupil import pupil_coordinates


def _noll(p):
    x, y = pupil_coordinates(p)
    rho, t = 2 * np.hypot(x, y), np.arctan2(y, x)
    r8 = np.sqrt(8)
    return {
        2: 2 * rho * np.cos(t), 3: 2 * rho * np.sin(t), 4: np.sqrt(3) * (2 * rho**2 - 1),
        5: np.sqrt(6) * rho**2 * np.sin(2 * t), 6: np.sqrt(6) * rho**2 * np.cos(2 * t),
        7: r8 * (3 * rho**3 - 2 * rho) * np.sin(t), 8: r8 * (3 * rho**3 - 2 * rho) * np.cos(t),
        9: r8 * rho**3 * np.sin(3 * t), 10: r8 * rho**3 * np.cos(3 * t),
        11: np.sqrt(5) * (6 * rho**4 - 6 * rho**2 + 1),
    }, rho <= 1


@pytest.fixture(scope="module")
def basis106():
    return ZernikeBasis(100, 106)


def _gram(b):
    m = b.modes.reshape(len(b), -1)
    w = b.weights.ravel()
    return (m * w) @ m.T / w.sum()


def test_first_modes_are_noll(basis106):
    ref, inside = _noll(106)
    assert list(basis106.noll[:10]) == list(range(2, 12))
    for j in range(2, 12):
        np.testing.assert_allclose(basis106.modes[j - 2], ref[j] * inside, atol=1e-10, err_msg=f"Z{j}")


def test_piston_is_optional():
    b = ZernikeBasis(3, 32, first_noll=1)
    ref, inside = _noll(32)
    np.testing.assert_allclose(b.modes[0], inside.astype(float))
    np.testing.assert_allclose(b.modes[1], ref[2] * inside, atol=1e-10)
    assert list(b.noll) == [1, 2, 3]


def test_modes_vanish_outside_the_disk(basis106):
    _, inside = _noll(106)
    assert np.all(basis106.modes[:, ~inside] == 0)


def test_noll_normalisation(basis106):
    """rms over the 106-px disk: within 3% of 1 for the first 100 modes (the
    pixelated boundary misses the steep outer rim; measured max 2.2%)."""
    rms = np.sqrt(np.diag(_gram(basis106)))
    np.testing.assert_allclose(rms, 1, atol=0.03)
    # low orders are much better
    np.testing.assert_allclose(rms[:10], 1, atol=0.01)


def test_orthogonality_at_106_px(basis106):
    """Gram matrix over the pixelated disk: |G - I| < 0.05 elementwise for
    Noll 2-101 at 106 px (measured 0.030). The error is discretisation: it
    falls at 212 px."""
    err106 = np.abs(_gram(basis106) - np.eye(100)).max()
    assert err106 < 0.05
    err212 = np.abs(_gram(ZernikeBasis(40, 212)) - np.eye(40)).max()
    assert err212 < np.abs(_gram(basis106)[:40, :40] - np.eye(40)).max()


def test_project_inverts_synthesize(basis106):
    c = np.random.default_rng(0).normal(size=(3, 100))
    np.testing.assert_allclose(basis106.project(basis106.synthesize(c)), c, atol=1e-10)


def test_project_with_grey_weights_is_weighted_least_squares():
    """With weights W, project = argmin ||W^(1/2) (M^T c - phi)||: the residual
    is W-orthogonal to every mode."""
    p = 32
    w = np.random.default_rng(1).uniform(0.2, 1.0, size=(p, p))
    b = ZernikeBasis(15, p, pupil=w)
    phase = np.random.default_rng(2).normal(size=(p, p))
    c = b.project(phase)
    _, inside = _noll(p)
    res = np.where(inside, phase - b.synthesize(c), 0)
    np.testing.assert_allclose((b.modes.reshape(15, -1) * w.ravel()) @ res.ravel(), 0, atol=1e-9)


def test_shapes_and_broadcasting():
    b = ZernikeBasis(5, 16)
    assert len(b) == 5 and b.modes.shape == (5, 16, 16)
    assert b.synthesize(np.zeros((2, 3, 5))).shape == (2, 3, 16, 16)
    assert b.project(np.zeros((4, 16, 16))).shape == (4, 5)
    assert ZernikeBasis(5, 16, dtype=np.float32).modes.dtype == np.float32


def test_seal_basis_builds():
    """The SEAL basis, Noll 2-501 on 106 px, builds with finite modes of ~unit rms."""
    b = ZernikeBasis(500, 106)
    assert b.modes.shape == (500, 106, 106)
    assert b.noll[0] == 2 and b.noll[-1] == 501
    assert np.all(np.isfinite(b.modes))
    rms = np.sqrt(np.sum(b.modes**2 * b.weights, axis=(1, 2)) / b.weights.sum())
    np.testing.assert_allclose(rms, 1, atol=0.12)


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_modes=0, n_px=16), "n_modes"), (dict(n_modes=-2, n_px=16), "n_modes"),
    (dict(n_modes=2.5, n_px=16), "n_modes"), (dict(n_modes=5, n_px=0), "n_px"),
    (dict(n_modes=5, n_px=1), "n_px"), (dict(n_modes=5, n_px=16, first_noll=0), "first_noll"),
    (dict(n_modes=5, n_px=16, pupil=np.ones((8, 8))), "pupil"),
])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        ZernikeBasis(**kwargs)


def test_bad_shapes():
    b = ZernikeBasis(5, 16)
    with pytest.raises(ValueError, match=r"^coefficients\b"):
        b.synthesize(np.zeros(4))
    with pytest.raises(ValueError, match=r"^phase\b"):
        b.project(np.zeros((15, 15)))


def test_projection_on_an_annulus_recovers_the_coefficients():
    """30 modes stay independent on a 35 % obstructed pupil: the ordinary least squares, exact."""
    n = 48
    c = np.arange(n) - (n - 1) / 2
    r = np.hypot(*np.meshgrid(c, c)) / n
    b = ZernikeBasis(30, n, pupil=((r <= 0.5) & (r >= 0.175)).astype(float))
    assert b.n_supported == 30
    coeffs = np.random.default_rng(2).normal(0, 1, (3, 30))
    np.testing.assert_allclose(b.project(b.synthesize(coeffs)), coeffs, atol=1e-8)


@pytest.mark.parametrize("support", ["half_disk", "forty_pixels"])
def test_projection_on_a_support_that_cannot_carry_the_modes_does_not_fail(support):
    """The issue's failure: 500 modes on a support that cannot tell them apart. No LinAlgError;
    the minimum-norm solution still fits the phase on the support as well as the modes can."""
    n = 24
    c = np.arange(n) - (n - 1) / 2
    x, y = np.meshgrid(c, c)
    disk = np.hypot(x, y) <= n / 2
    if support == "half_disk":
        w = (disk & (x > 0)).astype(float)
    else:
        w = np.zeros((n, n))
        idx = np.flatnonzero(disk)[:: max(1, disk.sum() // 40)][:40]
        w.flat[idx] = 1.0
    b = ZernikeBasis(500, n, pupil=w)
    on = w > 0
    # Fewer independent combinations than modes; about as many as pixels (224 px: 218 above the cutoff).
    assert 0.9 * on.sum() <= b.n_supported <= on.sum() < 500
    phase = np.sin(x / 3) + 0.1 * y
    fit = b.synthesize(b.project(phase))
    # The smooth phase is reproduced on the support (what is left sits in the dropped combinations).
    assert np.all(np.isfinite(fit)) and np.abs(fit[on] - phase[on]).max() < 1e-3 * np.abs(phase[on]).max()
