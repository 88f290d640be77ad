"""The Zernike WFS model against HCIpy's ZernikeWavefrontSensorOptics and against the analytic small-phase response.

HCIpy propagates the pupil to a focal grid of 128 pixels across the dot with a
matrix Fourier transform (N'Diaye et al. 2013; Soummer et al. 2007) and
returns the pupil-plane field ``Psi - (1 - exp(i theta)) L(Psi)``: an
independent, finely sampled dot. Ours multiplies the FFT's focal plane (q
pixels per lambda/D) by a binary dot. Both are phase masks ``exp(+i theta)``
on the same pupil grid, with the same orientation (no rotation: both go back
to the pupil with an inverse transform).
"""

import numpy as np
import pytest
from scipy import integrate, special

from pipeline.basis.zernike import ZernikeBasis
from pipeline.hcipy_import import hcipy as _import_hcipy
from pipeline.optics.mask import ZernikeDot, build_mask
from pipeline.optics.polychromatic import PolychromaticSensor
from pipeline.optics.pupil import circular_pupil, crop
from pipeline.optics.sensor import FourierFilterModel

hcipy = _import_hcipy()
P = 32


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def _phase(p=P, rms=0.05, n_modes=20, seed=0):
    basis = ZernikeBasis(n_modes, p)
    phase = basis.synthesize(np.random.default_rng(seed).normal(size=n_modes))
    w = circular_pupil(p)
    return phase * rms / np.sqrt(np.sum(phase**2 * w) / w.sum())


def _hcipy_images(phases, theta=np.pi / 2, diameter=1.06):
    grid = hcipy.make_pupil_grid(P, 1.0)
    optics = hcipy.ZernikeWavefrontSensorOptics(grid, phase_step=theta, phase_dot_diameter=diameter, num_pix=128,
                                                pupil_diameter=1.0, reference_wavelength=1.0)
    a = circular_pupil(P).ravel()
    out = []
    for ph in phases:
        wf = hcipy.Wavefront(hcipy.Field(a * np.exp(1j * ph.ravel()), grid), 1.0)
        out.append(np.abs(np.asarray(optics.forward(wf).electric_field)).reshape(P, P) ** 2)
    return out


@pytest.fixture(scope="module")
def images():
    """Pupil-image intensities (flat, 0.05 rad rms of 20 modes), ours at q = 4, 8, 16 and HCIpy's."""
    flat, phase = np.zeros((P, P)), _phase()
    out = {"hcipy": _hcipy_images([flat, phase])}
    for q in (4, 8, 16):
        m = FourierFilterModel(circular_pupil(P), ZernikeDot(np.pi / 2, 1.06), q, dtype=np.complex128)
        out[q] = [crop(m.image(x), P) for x in (flat, phase)]
    return out


def test_flat_image_matches_hcipy(images):
    """Measured relative L2 in the pupil: 0.012 (q = 4: the dot is 13 pixels for an area of 14.1),
    0.0008 (q = 8), 0.003 (q = 16); tolerances 0.03, 0.01, 0.01. A mean-phase rim (unit modulus, the
    pyramid's ridge rule) would give 0.22 at q = 4, a dot 10 % too wide 0.05."""
    w = circular_pupil(P)
    h0 = images["hcipy"][0] * w
    for q, tol in ((4, 0.03), (8, 0.01), (16, 0.01)):
        assert _rel(images[q][0] * w, h0) < tol, q


def test_difference_image_matches_hcipy(images):
    """I(phi) - I(0) for 0.05 rad rms: measured 0.064 (q = 4), 0.004 (q = 8), 0.015 (q = 16);
    tolerances 0.1, 0.02, 0.03; the sign of the dot's delay matters (theta -> -theta: ~2)."""
    w = circular_pupil(P)
    dh = (images["hcipy"][1] - images["hcipy"][0]) * w
    for q, tol in ((4, 0.1), (8, 0.02), (16, 0.03)):
        assert _rel((images[q][1] - images[q][0]) * w, dh) < tol, q
    wrong = FourierFilterModel(circular_pupil(P), ZernikeDot(2 * np.pi - np.pi / 2, 1.06), 8, dtype=np.complex128)
    d_wrong = crop(wrong.image(_phase()) - wrong.image(np.zeros((P, P))), P) * w
    assert _rel(d_wrong, dh) > 1.5


def _reference_wave(r, diameter=1.06):
    """b(r) for a unit-diameter clear pupil: pi * int_0^{d/2} J1(pi rho) J0(2 pi r rho) d rho (r in pupil diameters)."""
    return np.pi * integrate.quad(lambda rho: special.j1(np.pi * rho) * special.j0(2 * np.pi * r * rho),
                                  0, diameter / 2)[0]


@pytest.mark.parametrize("q, tol", [(4, 0.1), (8, 0.03)])
@pytest.mark.parametrize("theta", [np.pi / 2, np.pi / 3])
def test_small_phase_response_is_2_b_sin_theta(q, tol, theta):
    """dI = 2 P b sin(theta) phi for a small phase of spatial frequency far outside the dot (8 cycles per
    pupil: the reference wave does not change), b the Hankel transform of the Airy amplitude over the
    dot (computed by quadrature, not by the model). Push-pull removes the second order. Measured
    relative L2 in r < 0.4 D: 0.065 (q = 4), 0.012 (q = 8)."""
    p = 64
    w = circular_pupil(p)
    x = (np.arange(p) - (p - 1) / 2) / p
    xx, yy = np.meshgrid(x, x)
    model = FourierFilterModel(w, ZernikeDot(theta, 1.06), q, dtype=np.complex128)
    phi = 1e-3 * np.cos(2 * np.pi * 8 * xx) * w
    d_i = crop(model.image(phi) - model.image(-phi), p) / 2
    r = np.hypot(xx, yy)
    predicted = 2 * w * np.vectorize(_reference_wave)(r) * np.sin(theta) * phi
    inner = r < 0.4
    assert _rel(d_i[inner], predicted[inner]) < tol


def test_the_dot_is_a_phase_mask_that_conserves_energy():
    m = FourierFilterModel(circular_pupil(P), ZernikeDot(), 4, dtype=np.complex128)
    np.testing.assert_allclose(np.abs(m.mask_field), 1, atol=1e-12)
    phases = np.random.default_rng(1).normal(size=(3, P, P)) * circular_pupil(P)
    np.testing.assert_allclose(m.image(phases).sum(axis=(-2, -1)), m.pupil_energy, rtol=1e-10)



def test_flat_pupil_image_holds_what_ndiaye_formula_gives():
    """Inside the pupil I = 1 + 2 b^2 (1 - cos theta) - 2 b (1 - cos theta) (b by quadrature): about half
    the light for theta = pi/2; the rest is the reference wave's halo outside the pupil, which a ZWFS
    throws there. Measured relative difference of the pupil's light: 0.3 % at q = 8; tolerance 2 %."""
    p = 32
    w = circular_pupil(p)
    x = (np.arange(p) - (p - 1) / 2) / p
    r = np.hypot(*np.meshgrid(x, x))
    b = np.vectorize(_reference_wave)(r)
    predicted = np.sum(w * (1 + 2 * (b**2 - b) * (1 - np.cos(np.pi / 2))))
    m = FourierFilterModel(w, ZernikeDot(), 8, dtype=np.complex128)
    inside = np.sum(crop(m.image(np.zeros((p, p))), p) * w)
    assert inside == pytest.approx(predicted, rel=0.02)
    assert 0.4 < inside / m.pupil_energy < 0.6


def test_dot_at_another_wavelength_has_the_same_physical_size_and_depth():
    dot = ZernikeDot(np.pi / 2, 1.06)
    red = dot.at_wavelength(1.25)
    assert red.theta == pytest.approx(np.pi / 2 / 1.25) and red.diameter == pytest.approx(1.06 / 1.25)
    m = FourierFilterModel(circular_pupil(P), dot, 4, dtype=np.complex128)
    poly = PolychromaticSensor(m, [1.25], wavelength_0=1.0)
    assert poly._models[0].mask == red
    # At 1.25 lambda_0 the same dot is a dot of 0.85 lambda/D and pi/2.5 on a 1.25x finer focal grid.
    phase = _phase()
    n = int(round(m.n_fft * 1.25))
    alone = FourierFilterModel(circular_pupil(P), red, n_fft=n, dtype=np.complex128).image(phase / 1.25)
    o = (m.n_fft - P) // 2 - (n - P) // 2
    np.testing.assert_allclose(poly.image(phase), alone[-o:-o + m.n_fft, -o:-o + m.n_fft], atol=1e-12)


@pytest.mark.parametrize("spec, key", [
    ({"kind": "zernike", "theta": 0.0, "dot_diameter": 1.06}, "theta"),
    ({"kind": "zernike", "theta": 2 * np.pi, "dot_diameter": 1.06}, "theta"),
    ({"kind": "zernike", "theta": -1.0, "dot_diameter": 1.06}, "theta"),
    ({"kind": "zernike", "theta": 1.0, "dot_diameter": 0.0}, "dot_diameter"),
    ({"kind": "zernike", "theta": 1.0, "dot_diameter": -2.0}, "dot_diameter"),
    ({"kind": "zernike", "theta": 1.0}, "dot_diameter"),
])
def test_bad_dot_parameters_are_refused_naming_the_key(spec, key):
    with pytest.raises(ValueError, match=rf"^system\.mask\.{key}: "):
        build_mask(spec)


def test_a_dot_wider_than_the_field_is_refused():
    with pytest.raises(ValueError, match=r"^dot_diameter: .* does not fit"):
        FourierFilterModel(circular_pupil(16), ZernikeDot(1.0, 16.0), 4)
