"""Tests for pipeline.optics.pwfs: the FFT nPWFS, the modulated PWFS and the binned simulator.

The reference answers are energy conservation (orthonormal FFTs and a
unit-modulus mask), exact discrete identities (a tilt that moves the PSF by
a whole number of focal pixels is a shift of the focal field), the small-
phase linear regime, and HCIpy's independent matrix-Fourier model of the
same sensor (see tests/optics/hcipy_reference.py for the correspondence).
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import FacetedPyramid, FocalMask, ZernikeDot
from pipeline.optics.pupil import bin_image, circular_pupil, pupil_coordinates
from pipeline.optics.pwfs import (BinnedSensor, ModulatedPyramid, PyramidModel, default_modulation_points,
                                  seal_like_models)
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.linear import LinearReconstructor
from tests.optics.hcipy_reference import HcipyPyramid, matching_mask

SEP = 1.2


def _model(p=32, q=4, dtype=np.complex128, mask=None, **kw):
    return PyramidModel(circular_pupil(p), mask or FocalMask.pyramid(SEP), q, dtype=dtype, **kw)


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def _small_phase(p, rms=0.05, n_modes=20, seed=0):
    basis = ZernikeBasis(n_modes, p)
    c = np.random.default_rng(seed).normal(size=n_modes)
    phase = basis.synthesize(c)
    w = circular_pupil(p)
    return phase * rms / np.sqrt(np.sum(phase**2 * w) / w.sum())


# -- energy -----------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_image_holds_pupil_energy(dtype):
    """An orthonormal FFT, a unit-modulus mask and an inverse FFT keep sum(|A|^2).

    complex64 meets 1e-6 relative at this size (measured ~2e-7: float32
    roundoff over 16k pixels); the sums are taken in float64.
    """
    m = _model(dtype=dtype)
    phase = np.random.default_rng(1).normal(scale=2.0, size=(3, 32, 32))
    totals = m.image(phase).sum(axis=(-2, -1), dtype=np.float64)
    np.testing.assert_allclose(totals, m.pupil_energy, rtol=1e-6)
    assert m.pupil_energy == pytest.approx(np.sum(circular_pupil(32) ** 2))


@pytest.mark.parametrize("dtype", [np.complex64, np.complex128])
def test_modulated_and_binned_images_hold_pupil_energy(dtype):
    rng = np.random.default_rng(2)
    mod = ModulatedPyramid(_model(p=16, dtype=dtype), radius=3.0)
    im = mod.image(rng.normal(size=(2, 16, 16)))
    np.testing.assert_allclose(im.sum(axis=(-2, -1), dtype=np.float64), mod.pupil_energy, rtol=1e-6)

    model, sim = seal_like_models(16, oversample=2, dtype=dtype)
    im = sim.image(rng.normal(size=(32, 32)))
    assert im.shape == (model.n_det, model.n_det)
    assert im.sum(dtype=np.float64) == pytest.approx(sim.pupil_energy, rel=1e-6)
    assert sim.pupil_energy == pytest.approx(np.sum(circular_pupil(32) ** 2))


# -- the derivative at a flat wavefront (interaction matrices) ------------------------------

def _sensors_with_a_derivative():
    rng = np.random.default_rng(5)
    z = rng.normal(size=(16, 16)) * circular_pupil(16)
    out = [(name, FourierFilterModel(circular_pupil(16, obstruction=0.2), mask, 4, dtype=np.complex128), z)
           for name, mask in (("pyramid", FocalMask.pyramid(1.2)), ("pyramid3", FacetedPyramid.three_sided(1.2)),
                              ("zernike", ZernikeDot(np.pi / 2, 1.06)))]
    mod = ModulatedPyramid(_model(p=16, dtype=np.complex128), radius=2.0)
    out.append(("modulated", mod, z))
    made = ModulatedPyramid(_model(p=16, dtype=np.complex128), radius=2.0)
    made._masks = None   # masks too large to keep: each point's mask and flat field are made per call
    out.append(("modulated-uncached", made, z))
    _, sim = seal_like_models(8, oversample=2, dtype=np.complex128)
    out.append(("binned", sim, rng.normal(size=(16, 16))))
    return out


@pytest.mark.parametrize("name, sensor, z", _sensors_with_a_derivative(), ids=lambda v: v if isinstance(v, str) else "")
def test_image_derivative_is_the_limit_of_central_differences(name, sensor, z):
    """``image_derivative(Z)`` against ``(I(aZ) - I(-aZ)) / 2a``: the gap falls as a**2, and the
    derivative moves no light (a phase keeps the energy: its sum is 0 to rounding)."""
    d = sensor.image_derivative(z)
    scale = np.abs(d).max()
    gaps = [np.abs((sensor.image(a * z) - sensor.image(-a * z)) / (2 * a) - d).max() / scale for a in (1e-2, 1e-3)]
    assert gaps[0] < 1e-2, name
    assert 50 < gaps[0] / gaps[1] < 200, name
    assert abs(d.sum()) < 1e-12 * np.abs(d).sum(), name


def test_image_derivative_of_frames_and_float32():
    m = _model(dtype=np.complex64)
    z = np.random.default_rng(6).normal(size=(2, 32, 32)).astype(np.float32)
    d = m.image_derivative(z)
    assert d.shape == (2, m.n_det, m.n_det) and d.dtype == np.float32
    ref = _model(dtype=np.complex128).image_derivative(z.astype(float))
    assert np.abs(d - ref).max() <= 1e-5 * np.abs(ref).max()
    np.testing.assert_array_equal(d[1], m.image_derivative(z[1]))
    with pytest.raises(ValueError, match=r"^phase\b"):
        m.image_derivative(np.zeros((31, 31)))


def test_backpropagation_inverts_propagation():
    """conj(m) undoes m: back-propagating a detector field returns the pupil field."""
    m = _model(p=16)
    psi = m.pupil_field(np.random.default_rng(3).normal(size=(16, 16)))
    np.testing.assert_allclose(m.backpropagate(m.propagate(psi)), psi, atol=1e-12)


# -- geometry ---------------------------------------------------------------------

def test_flat_wavefront_gives_four_equal_pupil_images_at_the_separation():
    """Symmetric pyramid, flat wavefront: four images of equal flux, centred
    sep/2 * P pixels from the detector centre along x and y (to within the
    diffraction halo's share)."""
    p, sep = 32, 1.5
    m = _model(p=p, mask=FocalMask.pyramid(sep))
    im = m.image(np.zeros((p, p)))
    n = m.n_det
    c = n // 2
    quads = [im[:c, :c], im[:c, c:], im[c:, :c], im[c:, c:]]
    sums = np.array([q.sum() for q in quads])
    np.testing.assert_allclose(sums, sums.mean(), rtol=1e-10)
    yy, xx = np.indices((c, c))
    centre = (n - 1) / 2
    for q, (sx, sy) in zip(quads, [(0, 0), (1, 0), (0, 1), (1, 1)]):
        cx = (q * (xx + sx * c)).sum() / q.sum() - centre
        cy = (q * (yy + sy * c)).sum() / q.sum() - centre
        assert abs(abs(cx) - sep / 2 * p) < 0.1 * p and abs(abs(cy) - sep / 2 * p) < 0.1 * p


def test_small_phase_response_is_linear():
    """Below 0.1 rad the difference image is linear in the phase: doubling the
    phase doubles it, to second order (relative deviation ~ rms phase)."""
    m = _model()
    phase = _small_phase(32, rms=0.01)
    i0 = m.image(np.zeros((32, 32)))
    d1 = m.image(phase) - i0
    d2 = m.image(2 * phase) - i0
    dm = m.image(-phase) - i0
    assert _rel(d2, 2 * d1) < 0.05
    assert _rel(-dm, d1) < 0.05            # odd part dominates: pull = -push
    assert _rel(-dm, d1) > 1e-6            # but the response is not exactly linear


def test_modulation_radius_zero_is_the_non_modulated_sensor():
    m = _model(p=16)
    mod = ModulatedPyramid(m, radius=0.0)
    assert mod.n_points == 1
    phase = np.random.default_rng(4).normal(size=(16, 16))
    np.testing.assert_allclose(mod.image(phase), m.image(phase), rtol=0, atol=1e-12)


def test_modulation_is_the_mean_over_tilted_psfs():
    """Independent construction: moving the PSF by c lambda/D is adding the tilt
    2 pi c.x to the pupil phase (Psi = A exp(+i phi), forward FFT: the PSF
    moves to +c). One point at angle 0 must put the PSF at +x, four points
    average the four tilted images. With c q an integer both constructions see
    the same focal samples except where the FFT's periodic focal field wraps
    around its edge (+-P/2 lambda/D): the tilt shifts the periodic spectrum,
    the modulated model shifts the (non-periodic) mask. That edge term carries
    the pupil-edge diffraction and shrinks as 1/P: measured relative L2 0.045
    (one point) and 0.032 (four) at P = 32 (0.13, 0.086 at P = 16); tolerance
    0.08. The opposite tilt direction differs by 1.4."""
    q, r, p = 4, 3.0, 32
    m = _model(p=p, q=q)
    x, y = pupil_coordinates(p)
    phase = ZernikeBasis(10, p).synthesize(np.random.default_rng(0).normal(size=10) * 0.3)
    one = ModulatedPyramid(m, r, n_points=1).image(phase)
    assert _rel(one, m.image(phase + 2 * np.pi * r * x)) < 0.08
    assert _rel(one, m.image(phase - 2 * np.pi * r * x)) > 0.5
    four = ModulatedPyramid(m, r, n_points=4).image(phase)
    ref = np.mean([m.image(phase + 2 * np.pi * t) for t in (r * x, r * y, -r * x, -r * y)], axis=0)
    assert _rel(four, ref) < 0.08
    assert _rel(four, m.image(phase)) > 0.3     # modulation does change the image


def _apex_shift_reference(model, phase, radius, n_points, exact_offsets):
    """Modulated image from public pieces: the focal field times the mask with
    its apex moved to minus each (exactly given) PSF position, inverse FFT."""
    focal = model.focal_field(phase)
    out = 0
    for off in exact_offsets:
        e = model.fft.inverse(focal * model.mask.field(model.n_fft, model.q, offset=off, dtype=model.dtype))
        out = out + np.abs(e) ** 2
    return out / n_points


_QUARTER_TURN_OFFSETS = [(-3.0, 0.0), (0.0, -3.0), (3.0, 0.0), (0.0, 3.0)]   # apex at -PSF position


def test_modulation_points_on_the_axes_symmetric_pyramid():
    m = _model(p=16)
    phase = ZernikeBasis(6, 16).synthesize(np.linspace(0.1, 0.4, 6))
    ref = _apex_shift_reference(m, phase, 3.0, 4, _QUARTER_TURN_OFFSETS)
    np.testing.assert_allclose(ModulatedPyramid(m, 3.0, n_points=4).image(phase), ref, atol=1e-12)


def test_modulation_points_on_the_axes_general_mask():
    """Same check with a four-faced mask whose faces differ (as fitted on a
    bench): the ridge pixels under the PSF must take the mean of their faces
    at every modulation point, as they do for the static model."""
    tilts = [[0.6, 0.6], [-0.6, 0.66], [-0.55, -0.6], [0.6, -0.62]]
    m = _model(p=16, mask=FocalMask(tilts))
    phase = ZernikeBasis(6, 16).synthesize(np.linspace(0.1, 0.4, 6))
    ref = _apex_shift_reference(m, phase, 3.0, 4, _QUARTER_TURN_OFFSETS)
    np.testing.assert_allclose(ModulatedPyramid(m, 3.0, n_points=4).image(phase), ref, atol=1e-12)


def _modulated_matrix(model, basis, n_points):
    return LinearReconstructor(ModulatedPyramid(model, 3.0, n_points), basis.modes).interaction_matrix


@pytest.fixture(scope="module")
def modulation_setup():
    return _model(p=16), ZernikeBasis(8, 16)


def test_default_modulation_points_are_converged(modulation_setup):
    """Doubling the default number of modulation points changes the interaction
    matrix by < 1% (relative Frobenius norm): radius 3 lambda/D, 16-px pupil, 8 modes."""
    model, basis = modulation_setup
    n = default_modulation_points(3.0, model.q)
    d1 = _modulated_matrix(model, basis, n)
    d2 = _modulated_matrix(model, basis, 2 * n)
    assert _rel(d1, d2) < 0.01


def test_two_points_per_focal_pixel_are_converged(modulation_setup):
    """The criterion is reachable: 2 points per focal pixel along the circle
    (4 ceil(2 pi r q / 2) = 152) against twice that changes the matrix < 1%."""
    model, basis = modulation_setup
    n = 4 * int(np.ceil(2 * np.pi * 3.0 * model.q / 2))
    assert _rel(_modulated_matrix(model, basis, n), _modulated_matrix(model, basis, 2 * n)) < 0.01


def test_default_modulation_points_shape():
    assert default_modulation_points(0, 4) == 1
    for r, q in [(1, 4), (3, 4), (3, 2.5), (0.1, 4)]:
        n = default_modulation_points(r, q)
        assert n % 4 == 0 and n >= 2 * np.pi * r * q - 4 and n >= 8


# -- binned simulator -------------------------------------------------------------

def test_binned_sensor_bins_the_fine_image():
    fine = _model(p=32, dtype=np.complex128)
    phase = np.random.default_rng(6).normal(size=(32, 32))
    np.testing.assert_allclose(BinnedSensor(fine, 1).image(phase), fine.image(phase))
    b = BinnedSensor(fine, 2)
    assert b.n_det == fine.n_det // 2 and b.n_pupil == 32
    np.testing.assert_allclose(b.image(phase), bin_image(fine.image(phase), 2))


def test_seal_like_models_share_the_detector_grid():
    """The simulator's binned detector is the model's: same size, pupil images
    registered to the pixel. Flat-wavefront images differ by the 16-px model's
    discretisation (measured relative L2 0.18, correlation 0.977); a one-pixel
    misregistration would give 0.44 / 0.72. Tolerances 0.3 and 0.95."""
    model, sim = seal_like_models(16, oversample=4, dtype=np.complex128)
    assert model.n_pupil == 16 and sim.n_pupil == 64 and sim.n_det == model.n_det == 64
    i_m = model.image(np.zeros((16, 16)))
    i_s = sim.image(np.zeros((64, 64)))
    c = model.n_det // 2
    assert _rel(i_s / i_s.sum(), i_m / i_m.sum()) < 0.3
    assert np.corrcoef(i_s.ravel(), i_m.ravel())[0, 1] > 0.95
    np.testing.assert_allclose(i_s[:c, :c].sum(), i_s[c:, c:].sum(), rtol=1e-9)


# -- HCIpy, an independent model ----------------------------------------------------

@pytest.fixture(scope="module")
def difference_images():
    """Flux-normalised difference images I(phi)/sum - I(0)/sum, ours and HCIpy's,
    for a 0.05 rad rms phase (20 Zernike modes) on a 32-px pupil, sep = 1.2."""
    p = 32
    phase = _small_phase(p)
    flat = np.zeros((p, p))

    def diff(sensor):
        i0, i1 = sensor.image(flat), sensor.image(phase)
        return i1 / i1.sum() - i0 / i0.sum(), i0 / i0.sum()

    out = {}
    for q in (8, 16):
        ours = _model(p=p, q=q, mask=matching_mask(SEP))
        out["ours", q] = diff(ours)
        out["stop", q] = diff(HcipyPyramid(p, q, SEP, q=q, num_airy=p / 2))
        out["square", q] = diff(HcipyPyramid(p, q, SEP, q=q, num_airy=p / 2, circular_stop=False))
    h = HcipyPyramid(p, 8, SEP, q=8, num_airy=p / 2, circular_stop=False)
    out["unrotated"] = h.image(phase, rotate=False) / h.image(phase, rotate=False).sum() \
        - h.image(flat, rotate=False) / h.image(flat, rotate=False).sum()
    return out


def test_hcipy_correspondence_orientation_and_sign(difference_images):
    """The stated correspondence is the right one: without the 180-degree
    rotation the difference images do not match at all (relative L2 ~ 1.4)."""
    d = difference_images
    assert _rel(d["ours", 8][0], d["unrotated"]) > 0.8
    assert _rel(d["ours", 8][0], d["square", 8][0]) < 0.06


def test_matches_hcipy_with_the_same_field_of_view(difference_images):
    """With HCIpy's circular stop replaced by its square focal field of side P
    lambda/D (our FFT's field of view), the only remaining difference is where
    the apex falls on the focal grid (ours on a pixel, HCIpy's between pixels),
    a discretisation that vanishes as q grows. Measured relative L2 of the
    difference images: 0.037 at q = 8, 0.009 at q = 16; tolerances 0.06 and
    0.02 (flat images: 0.041 and 0.010)."""
    d = difference_images
    assert _rel(d["ours", 8][0], d["square", 8][0]) < 0.06
    assert _rel(d["ours", 16][0], d["square", 16][0]) < 0.02
    assert _rel(d["ours", 16][1], d["square", 16][1]) < 0.02
    # the two discretisations converge to a common limit
    assert _rel(d["ours", 16][0], d["square", 16][0]) < 0.5 * _rel(d["ours", 8][0], d["square", 8][0])


def test_matches_hcipy_default_model(difference_images):
    """HCIpy as shipped (circular spatial filter of diameter 2 num_airy = P
    lambda/D): the corners of our square focal field, which the circular stop
    removes, carry the pupil edges' diffraction, so the agreement is looser.
    Measured relative L2 of the difference images 0.114 (q = 8) and 0.109
    (q = 16, i.e. not a sampling effect); tolerance 0.2."""
    d = difference_images
    assert _rel(d["ours", 8][0], d["stop", 8][0]) < 0.2
    assert _rel(d["ours", 16][0], d["stop", 16][0]) < 0.2


# -- arguments ----------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, name", [
    (dict(q=1.5), "q"),
    (dict(q=0), "q"),
    (dict(n_fft=40), "n_fft"),
    (dict(n_fft=100.5), "n_fft"),
    (dict(dtype=np.float32), "dtype"),
    (dict(fft_backend="fftw"), "backend"),
    (dict(threads=0), "threads"),
])
def test_pyramid_model_rejects_bad_arguments(kwargs, name):
    args = dict(pupil=circular_pupil(32), mask=FocalMask.pyramid(SEP))
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        PyramidModel(**args)


@pytest.mark.parametrize("pupil", [np.ones((4, 5)), np.ones(8), np.zeros((8, 8)), -np.ones((8, 8)),
                                   np.full((8, 8), np.nan)])
def test_pyramid_model_rejects_bad_pupils(pupil):
    with pytest.raises(ValueError, match=r"^pupil\b"):
        PyramidModel(pupil, FocalMask.pyramid(SEP))


def test_pyramid_model_rejects_bad_mask_and_phases():
    with pytest.raises(ValueError, match=r"^mask\b"):
        PyramidModel(circular_pupil(8), "pyramid")
    m = _model(p=8)
    with pytest.raises(ValueError, match=r"^phase\b"):
        m.image(np.zeros((9, 9)))
    with pytest.raises(ValueError, match=r"^phase\b"):
        m.image(np.full((8, 8), np.nan))


def test_modulated_and_binned_reject_bad_arguments():
    m = _model(p=8)
    with pytest.raises(ValueError, match=r"^radius\b"):
        ModulatedPyramid(m, -1.0)
    with pytest.raises(ValueError, match=r"^n_points\b"):
        ModulatedPyramid(m, 3.0, n_points=0)
    with pytest.raises(ValueError, match=r"^factor\b"):
        BinnedSensor(m, 3)
    with pytest.raises(ValueError, match=r"^factor\b"):
        BinnedSensor(m, 0)
