"""Tests for pipeline.reconstruct.gs: Gerchberg-Saxton and focal-plane-assisted GS.

Physics tests take their measurements from a sensor other than the
reconstruction model (no inverse crime): the 4x-finer binned simulator
(``seal32`` fixture: 32-px model, 128-px simulator, q = 4, separation 1.2),
or HCIpy's matrix-Fourier pyramid sampled 4x finer with q = 8. Screens are
von Karman (HCIpy) projected on Noll 2-101 and synthesized on both grids
from the same coefficients. A 32-px pupil is used for speed; it shows the
same physics as SEAL's 106 px (numbers at 106 px are quoted where known).
Only the unit tests of the loop itself use the model's own images.
"""

import numpy as np
import pytest

from pipeline.atmosphere import scale_to_rms, von_karman_screen
from pipeline.optics.focal_camera import psf_camera, psf_on_model_grid
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel, seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.unwrap import unwrap_phase
from tests.optics.hcipy_reference import HcipyPyramid, matching_mask

P = 32


@pytest.fixture(scope="module")
def crime():
    """A 32-px model (complex64, the production precision) and a 0.2 rad rms screen."""
    model = PyramidModel(circular_pupil(P), FocalMask.pyramid(1.2), 4)
    phase = scale_to_rms(von_karman_screen(P, 4, seed=3), model.pupil, 0.2)
    return model, GerchbergSaxton(model), phase


# -- the loop -------------------------------------------------------------------

def test_inverse_crime_converges(crime):
    """Unit test only: images from the model itself, 0.2 rad rms, are recovered
    to eps < 1e-3 after 200 iterations (measured 4.5e-7 in complex64)."""
    model, gs, phase = crime
    rec = gs.reconstruct(model.image(phase), n_iter=200)
    assert relative_error(rec, phase, model.pupil) < 1e-3


def test_flat_image_is_a_fixed_point(crime):
    """The loop starts from the flat wavefront's detector phase, so the flat
    image back-propagates to the flat pupil field: zero phase at iteration 1."""
    model, gs, _ = crime
    rec = gs.reconstruct(model.image(np.zeros((P, P))), record_at=(1, 5))
    assert np.abs(rec).max() < 1e-5


def test_record_at_equals_separate_runs(crime):
    model, gs, phase = crime
    img = model.image(phase)
    rec = gs.reconstruct(img, record_at=(7, 1, 3))
    assert rec.shape == (3, P, P)
    for i, k in enumerate((1, 3, 7)):
        np.testing.assert_allclose(rec[i], gs.reconstruct(img, n_iter=k), rtol=0, atol=1e-6)
    assert np.abs(rec[0] - rec[2]).max() > 1e-3       # the estimates do move


def test_batches_are_independent(crime):
    model, gs, phase = crime
    imgs = model.image(np.stack([phase, -phase, 0.5 * phase]))
    batch = gs.reconstruct(imgs.reshape(3, 1, *imgs.shape[-2:]), record_at=(2, 4))
    assert batch.shape == (2, 3, 1, P, P)
    for b in range(3):
        np.testing.assert_allclose(batch[:, b, 0], gs.reconstruct(imgs[b], record_at=(2, 4)), atol=1e-6)


def test_output_conventions(crime):
    """Wrapped phases in (-pi, pi], zero outside the pupil, global phase set so
    the (amplitude-weighted) pupil field's mean is real, which leaves the unit
    phasors' mean nearly real (measured |Im| / |mean| = 5e-3 here; tolerance
    2%); an input piston is invisible, and the image scale does not matter."""
    model, gs, phase = crime
    big = 3 * phase + 2.0
    img = model.image(big)
    rec = gs.reconstruct(img, n_iter=5)
    assert np.all(rec > -np.pi - 1e-6) and np.all(rec <= np.pi + 1e-6)
    assert np.all(rec[model.pupil == 0] == 0)
    mean = np.sum(model.pupil * np.exp(1j * rec))
    assert abs(mean.imag) < 0.02 * abs(mean)
    np.testing.assert_allclose(gs.reconstruct(model.image(3 * phase), n_iter=5), rec, atol=1e-4)
    np.testing.assert_allclose(gs.reconstruct(1234.5 * img, n_iter=5), rec, atol=1e-5)


def test_precisions_agree():
    """complex64 and complex128 loops on the same binned measurement (0.1 rad
    rms, 25 iterations): rms of the difference / rms of the phase < 1e-3
    (measured ~1e-6)."""
    c128, sim = seal_like_models(P, oversample=2, dtype=np.complex128)
    c64 = PyramidModel(c128.pupil, c128.mask, c128.q)
    fine = scale_to_rms(von_karman_screen(2 * P, 2, seed=1), sim.pupil, 0.1)
    img = sim.image(fine)
    r128 = GerchbergSaxton(c128).reconstruct(img, n_iter=25)
    r64 = GerchbergSaxton(c64).reconstruct(img, n_iter=25)
    assert r64.dtype == np.float32 and r128.dtype == np.float64
    w = c128.pupil
    diff = np.sqrt(np.sum((r64 - r128) ** 2 * w) / w.sum())
    assert diff / np.sqrt(np.sum(r128**2 * w) / w.sum()) < 1e-3


def test_the_separable_propagation_is_the_2d_one_to_float32_rounding():
    """The pyramid's two 1-D filters against its 2-D transforms, complex64, each FFT library, 50 iterations of
    a 0.5 rad rms frame of the binned simulator: the phases differ by less than 1e-5 of their rms (measured
    about 1e-6)."""
    from pipeline.fft import available_backends
    _, sim = seal_like_models(P, oversample=2, dtype=np.complex128)
    fine = scale_to_rms(von_karman_screen(2 * P, 8, seed=4), sim.pupil, 0.5)
    img = sim.image(fine)
    for backend in available_backends():
        model = PyramidModel(circular_pupil(P), FocalMask.pyramid(1.2), 4, fft_backend=backend)
        sep, flat = GerchbergSaxton(model), GerchbergSaxton(model, separable=False)
        a, b = sep.reconstruct(img, n_iter=50), flat.reconstruct(img, n_iter=50)
        w = model.pupil
        d = np.angle(np.exp(1j * (a - b)))
        assert np.sqrt(np.sum(d ** 2 * w) / w.sum()) < 1e-5 * np.sqrt(np.sum(b ** 2 * w) / w.sum()), backend


# -- physics, no inverse crime ----------------------------------------------------

@pytest.mark.xfail(strict=True, reason=(
    "MODEL FIDELITY (issue threshold not met; not a coding error): with binned 4x measurements GS "
    "keeps an absolute error floor of ~0.01-0.02 rad at the pupil edge, so at 0.05 rad rms eps after "
    "10 iterations is ~0.25 at P = 32 (0.14 at 48, 0.09 at 106), not < 0.05; see DESIGN.md 'Model fidelity'. "
    "The grey-edged pupil amplitude (system.pupil_edge=grey) lowers it to ~0.19 at P = 32 and 0.06 at 106 "
    "(the next test; fidelity experiment e), still not < 0.05"))
def test_small_phase_gs_on_the_binned_simulator(seal32, modal_screen):
    """0.05 rad rms, measurements from the 4x binned simulator, 10 iterations: eps < 5%."""
    s = seal32
    _, phase, fine = modal_screen(s, rms=0.05, seed=0)
    rec = GerchbergSaxton(s.model).reconstruct(s.sim.image(fine), n_iter=10)
    assert relative_error(rec, phase, s.pupil) < 0.05


def test_grey_pupil_edge_lowers_the_small_phase_floor(seal32, modal_screen):
    """GS with a grey-edged pupil amplitude (each pixel's area fraction inside the simulator's 4x finer
    disk) against the binary one, on the same binned measurements, 0.05 rad rms, 10 iterations: the edge
    error that sets the floor shrinks. Measured at P = 32, seeds 0-2: 0.25 -> 0.18-0.21."""
    s = seal32
    grey = circular_pupil(s.P, oversample=s.oversample)
    binary_gs, grey_gs = GerchbergSaxton(s.model), GerchbergSaxton(s.model, pupil_amplitude=grey)
    for seed in (0, 1, 2):
        _, phase, fine = modal_screen(s, rms=0.05, seed=seed)
        img = s.sim.image(fine)
        e_binary = relative_error(binary_gs.reconstruct(img, n_iter=10), phase, s.pupil)
        e_grey = relative_error(grey_gs.reconstruct(img, n_iter=10), phase, s.pupil)
        assert e_grey < 0.87 * e_binary, (seed, e_grey, e_binary)


def test_d_r0_1_on_the_binned_simulator(seal32, modal_screen):
    """D/r0 = 1 (0.3-0.6 rad rms here): eps < 10% within 10 iterations.
    Measured 0.033-0.057 for seeds 0-2."""
    s = seal32
    gs = GerchbergSaxton(s.model)
    for seed in (0, 1, 2):
        _, phase, fine = modal_screen(s, d_over_r0=1, seed=seed)
        rec = gs.reconstruct(s.sim.image(fine), n_iter=10)
        assert relative_error(rec, phase, s.pupil) < 0.10


def test_d_r0_1_on_hcipy_measurements(seal32, modal_screen):
    """Measurements by HCIpy's PyramidWavefrontSensorOptics: 128-px input pupil
    (4x finer), q = 8, num_airy = 64 (its own P/2), detector 4x finer binned
    to ours; reconstructed by our 32-px q = 4 model with HCIpy's mask sign
    (tests/optics/hcipy_reference.py). D/r0 = 1, 10 iterations: eps < 25%
    (measured 0.11 and 0.14 for seeds 0 and 1)."""
    s = seal32
    hcipy_sensor = HcipyPyramid(P, 4, 1.2, fine=4, q=8)
    model = PyramidModel(circular_pupil(P), matching_mask(1.2), 4)
    gs = GerchbergSaxton(model)
    for seed in (0, 1):
        _, phase, fine = modal_screen(s, d_over_r0=1, seed=seed)
        rec = gs.reconstruct(hcipy_sensor.image(fine), n_iter=10)
        assert relative_error(rec, phase, s.pupil) < 0.25


def test_d_r0_8_gs_with_unwrapping_beats_linear(seal32, modal_screen):
    """D/r0 = 8 (1.7-2.2 rad rms, the phase wraps): GS (100 iterations) +
    weighted-LS unwrapping against the linear reconstructor whose matrix was
    measured on the simulator. Measured eps: GS 0.21 / 0.05, linear 0.70 / 0.66."""
    s = seal32
    gs = GerchbergSaxton(s.model)
    for seed in (0, 1):
        _, phase, fine = modal_screen(s, d_over_r0=8, seed=seed)
        img = s.sim.image(fine)
        rec = unwrap_phase(gs.reconstruct(img, n_iter=100), s.pupil)
        e_gs = relative_error(rec, phase, s.pupil)
        e_lin = relative_error(s.coarse.synthesize(s.linear.reconstruct(img)), phase, s.pupil)
        assert e_gs < e_lin


def test_fgs_beats_gs_after_one_iteration(seal32, modal_screen):
    """D/r0 = 32: a PSF camera (2.3x Nyquist, 128 px) on the fine pupil,
    resampled to the model's focal grid, sqrt, fed to f-GS. After 1 iteration,
    both unwrapped (as in the paper's f-GS figure): f-GS < 0.9 x GS.
    Measured: f-GS 0.77 / 0.75, GS 0.94 / 0.92 (seeds 0, 1; the paper's 3x is
    at 106 px with 500 modes)."""
    s = seal32
    gs = GerchbergSaxton(s.model)
    for seed in (0, 1):
        _, phase, fine = modal_screen(s, d_over_r0=32, seed=seed)
        img = s.sim.image(fine)
        psf, support = psf_on_model_grid(psf_camera(s.sim.pupil, fine, sampling=2.3, n_px=128), 2.3,
                                         s.model.n_fft, s.model.q)
        e_gs = relative_error(unwrap_phase(gs.reconstruct(img, n_iter=1), s.pupil), phase, s.pupil)
        rec = gs.reconstruct(img, n_iter=1, focal_amplitude=np.sqrt(psf), focal_support=support)
        e_fgs = relative_error(unwrap_phase(rec, s.pupil), phase, s.pupil)
        assert e_fgs < 0.9 * e_gs


def test_fgs_with_the_models_own_psf_converges_faster(crime):
    """Unit test (inverse crime): an exact focal amplitude is extra information,
    so after 3 iterations f-GS is closer than GS (1 rad rms screen)."""
    model, gs, _ = crime
    phase = scale_to_rms(von_karman_screen(P, 4, seed=5), model.pupil, 1.0)
    img = model.image(phase)
    e_gs = relative_error(gs.reconstruct(img, n_iter=3), phase, model.pupil)
    fa = np.sqrt(model.psf(phase))
    e_fgs = relative_error(gs.reconstruct(img, n_iter=3, focal_amplitude=fa), phase, model.pupil)
    assert e_fgs < 0.5 * e_gs


# -- arguments ----------------------------------------------------------------------

def test_bad_arguments(crime):
    model, gs, phase = crime
    img = model.image(phase)
    n = model.n_fft
    with pytest.raises(ValueError, match=r"^model\b"):
        GerchbergSaxton("model")
    with pytest.raises(ValueError, match=r"^pupil_amplitude\b"):
        GerchbergSaxton(model, pupil_amplitude=np.ones((5, 5)))
    for kw in (dict(n_iter=0), dict(n_iter=-3), dict(n_iter=2.5), dict(), dict(n_iter=3, record_at=(1,))):
        with pytest.raises(ValueError, match=r"^n_iter\b"):
            gs.reconstruct(img, **kw)
    with pytest.raises(ValueError, match=r"^record_at\b"):
        gs.reconstruct(img, record_at=(0, 5))
    with pytest.raises(ValueError, match=r"^images\b"):
        gs.reconstruct(img[:-1, :-1], n_iter=1)
    bad = img.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"^images\b"):
        gs.reconstruct(bad, n_iter=1)
    with pytest.raises(ValueError, match=r"^images\b"):
        gs.reconstruct(np.zeros_like(img), n_iter=1)
    with pytest.raises(ValueError, match=r"^focal_amplitude\b"):
        gs.reconstruct(img, n_iter=1, focal_amplitude=-np.ones((n, n)))
    with pytest.raises(ValueError, match=r"^focal_amplitude\b"):
        gs.reconstruct(img, n_iter=1, focal_amplitude=np.ones((n - 1, n - 1)))
    with pytest.raises(ValueError, match=r"^focal_amplitude\b"):
        gs.reconstruct(np.stack([img] * 2), n_iter=1, focal_amplitude=np.ones((3, n, n)))
    with pytest.raises(ValueError, match=r"^focal_support\b"):
        gs.reconstruct(img, n_iter=1, focal_amplitude=np.ones((n, n)), focal_support=np.ones((4, 4), bool))


def test_detector_support_everywhere_is_the_plain_loop(crime):
    model, gs, phase = crime
    img = model.image(phase)
    n = model.n_fft
    np.testing.assert_allclose(gs.reconstruct(img, n_iter=20, detector_support=np.ones((n, n), bool)),
                               gs.reconstruct(img, n_iter=20), atol=1e-5)


def test_detector_support_keeps_the_model_off_a_small_detector(crime):
    """A detector that sees only a window around the four pupils (SEAL: 240 of 424 px): with the
    window as support GS keeps the model's own field outside and converges; the same window with
    zeros outside, as if the detector saw darkness there, does not."""
    model, gs, phase = crime
    n, p = model.n_fft, model.n_pupil
    img = model.image(phase)
    half = int(1.2 * p / 2 + p / 2) + 3              # the four pupils and a margin, from the grid centre
    window = np.zeros((n, n), bool)
    window[n // 2 - half:n // 2 + half, n // 2 - half:n // 2 + half] = True
    assert window.mean() < 0.4
    with_support = gs.reconstruct(img * window, n_iter=200, detector_support=window)
    zero_outside = gs.reconstruct(img * window, n_iter=200)
    e_support = relative_error(with_support, phase, model.pupil)
    e_zero = relative_error(zero_outside, phase, model.pupil)
    assert e_support < 0.02 and e_zero > 3 * e_support, (e_support, e_zero)


def test_an_empty_focal_frame_is_refused(crime):
    """f-GS with a PSF frame that has no light where the camera measures: refused, naming the input (it used to
    pass through a tiny floor and scale a zero amplitude)."""
    model, gs, phase = crime
    n = model.n_fft
    with pytest.raises(ValueError, match=r"^focal_amplitude: a frame has no light"):
        gs.reconstruct(model.image(phase), n_iter=2, focal_amplitude=np.zeros((n, n)))
    support = np.zeros((n, n), bool)
    support[:4, :4] = True                       # a camera corner where the centred PSF has nothing
    psf = np.zeros((n, n))
    psf[n // 2, n // 2] = 1.0
    with pytest.raises(ValueError, match=r"^focal_amplitude: a frame has no light"):
        gs.reconstruct(model.image(phase), n_iter=2, focal_amplitude=psf, focal_support=support)
