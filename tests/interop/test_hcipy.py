"""HCIpy's pyramid through pipeline.interop: its own frames (never ours: no inverse crime) reconstructed by our
solvers, the geometry read from its object, the orientation and the field stop that matter, refusals in one
line."""

import numpy as np
import pytest

from pipeline.atmosphere import von_karman_screen
from pipeline.hcipy_import import hcipy as _import_hcipy
from pipeline.interop.hcipy import StoppedMask, from_hcipy
from pipeline.optics.pupil import erode
from pipeline.reconstruct.metrics import relative_error

hcipy = _import_hcipy()
N_IN, K, SEP = 128, 2, 1.2
P = N_IN // K


def _optics(q=None, n_out=160, num_airy=None, n_in=N_IN):
    grid = hcipy.make_pupil_grid(n_in, 1.0)
    out = hcipy.make_pupil_grid(n_out, n_out / P)
    kw = {} if q is None else {"q": q}
    if num_airy is not None:
        kw["num_airy"] = num_airy
    optics = hcipy.PyramidWavefrontSensorOptics(grid, out, separation=SEP, pupil_diameter=1.0, wavelength_0=1.0, **kw)
    return optics, hcipy.evaluate_supersampled(hcipy.make_circular_aperture(1.0), grid, 4)


def _frames(optics, aperture, rms=0.5, n=4):
    amp = np.asarray(aperture).reshape(N_IN, N_IN)
    frames, screens = [], []
    for s in range(n):
        ph = von_karman_screen(N_IN, 8.0, 3.0, np.random.SeedSequence([7, s]), pupil=amp > 0)
        ph *= rms / np.std(ph[amp > 0])
        wf = hcipy.Wavefront(hcipy.Field((amp * np.exp(1j * ph)).ravel(), optics.input_grid), 1.0)
        frames.append(np.asarray(optics.forward(wf).power))            # HCIpy's own frame, flattened
        screens.append(ph)
    return np.array(frames), np.array(screens), amp


@pytest.fixture(scope="module")
def fine_hcipy():
    """HCIpy at q = 8 with its default circular stop, a 128-px input pupil and a 160-px detector 2x coarser."""
    optics, aperture = _optics(q=8)
    return optics, aperture, from_hcipy(optics, aperture, n_modes=60)


def test_the_geometry_is_read_from_the_object(fine_hcipy):
    optics, aperture, b = fine_hcipy
    assert b.model.n_pupil == P and b.k == K and b.frame_shape == (160, 160)
    assert b.model.q == pytest.approx(8.0) and isinstance(b.model.mask, StoppedMask)
    assert b.support.sum() == 160 * 160
    # the model's pupil is the aperture area-averaged on HCIpy's output pixels: the same light
    assert b.model.pupil.sum() * K**2 == pytest.approx(np.asarray(aperture).sum(), rel=1e-9)


def test_hcipys_own_frames_reconstruct_with_every_solver_we_try(fine_hcipy):
    """0.5 rad rms screens: interior eps (3-px erosion) measured 0.023-0.029 for GS and RAAR at 200
    iteration-equivalents, certificates 0.98-1.03 (nothing flagged); the model's floor on HCIpy's flat frame
    0.097 (the 128-px input's diffraction a 64-px model cannot hold)."""
    optics, aperture, b = fine_hcipy
    frames, screens, amp = _frames(optics, aperture)
    truth = b.to_model_grid(screens, amp)
    interior = erode(b.model.pupil, 3).astype(float)
    assert 0.05 < b.floor < 0.15
    for name in ("gs", "raar"):
        sol = b.solve(frames, name, 200)
        eps = relative_error(sol.phase[0], truth, interior)
        assert np.all(eps < 0.05), (name, eps)
        assert not np.any(sol.certificate.stagnated[0]) and np.all(sol.certificate.score[0] < 1.5)


def test_without_the_rotation_nothing_is_found(fine_hcipy):
    """The orientation is read right: without the 180-degree rotation GS does not find the screens (eps > 0.5)."""
    optics, aperture, b = fine_hcipy
    frames, screens, amp = _frames(optics, aperture, n=2)
    truth = b.to_model_grid(screens, amp)
    interior = erode(b.model.pupil, 3).astype(float)
    b._rotate = False
    try:
        eps = relative_error(b.solve(frames, "gs", 100).phase[0], truth, interior)
    finally:
        b._rotate = True
    assert np.all(eps > 0.5), eps


def test_hcipys_default_sampling_is_reconstructed_at_the_models_own(tmp_path):
    """HCIpy's default focal sampling (q = 3): the model at q = 8 (MIN_Q) reaches eps 0.06-0.07 where one at
    HCIpy's q = 3 left 0.18-0.21."""
    optics, aperture = _optics()
    b = from_hcipy(optics, aperture, n_modes=60)
    assert b.model.q == pytest.approx(8.0)
    frames, screens, amp = _frames(optics, aperture, n=2)
    eps = relative_error(b.solve(frames, "gs", 200).phase[0], b.to_model_grid(screens, amp),
                         erode(b.model.pupil, 3).astype(float))
    assert np.all(eps < 0.1), eps


@pytest.mark.parametrize("make, needle", [
    (lambda: (hcipy.ModulatedPyramidWavefrontSensorOptics(_optics()[0], 3.0), _optics()[1]), "modulated"),
    (lambda: (hcipy.PyramidWavefrontSensorOptics(hcipy.make_pupil_grid(128, 1.0),
                                                 hcipy.make_pupil_grid(100, 100 / 42.0), separation=SEP),
              _optics()[1]), "whole number"),
    (lambda: (object(), None), "cannot map a object"),
])
def test_what_cannot_be_mapped_is_refused_in_one_line(make, needle):
    optics, aperture = make()
    with pytest.raises(ValueError, match=needle) as exc:
        from_hcipy(optics, aperture)
    assert "\n" not in str(exc.value) and str(exc.value).startswith("interop.from_hcipy: ")


def test_frames_of_another_shape_are_refused(fine_hcipy):
    with pytest.raises(ValueError, match="frames: expected frames of 160 x 160 px"):
        fine_hcipy[2].measurement(np.ones((2, 100, 100)))


def _zwfs(n=64, wavelength=1.0, reference=1.0):
    grid = hcipy.make_pupil_grid(n, 1.0)
    aperture = hcipy.evaluate_supersampled(hcipy.make_circular_aperture(1.0), grid, 4)
    optics = hcipy.ZernikeWavefrontSensorOptics(grid, phase_step=np.pi / 2, phase_dot_diameter=1.06, num_pix=128,
                                                pupil_diameter=1.0, reference_wavelength=reference)
    return optics, aperture


def test_the_zernike_wfs_geometry_is_read_from_the_object():
    optics, aperture = _zwfs(reference=1.0)
    b = from_hcipy(optics, aperture, n_modes=30, wavelength=1.25)
    assert b.model.mask.theta == pytest.approx(np.pi / 2) and b.model.mask.diameter == pytest.approx(1.06 / 1.25)
    assert b.model.n_pupil == 64 and b.frame_shape == (64, 64) and b.model.q == pytest.approx(8.0)


@pytest.mark.parametrize("rms, bound", [(0.05, 0.01), (0.3, 0.005)])
def test_hcipys_zernike_wfs_frames_reconstruct(rms, bound):
    """HCIpy's own ZWFS frames (its dot 128 samples across by MFT): the model at q = 8, its dot by matrix
    Fourier transforms, interior eps measured 0.0028-0.0030 at 0.05 rad rms, 0.0015 at 0.3 rad (GS, 200
    equivalents; the FFT grid's area-sampled dot left 0.014-0.017 and 0.007-0.009), floor 0.0009."""
    optics, aperture = _zwfs()
    b = from_hcipy(optics, aperture, n_modes=30, wavelength=1.0)
    assert b.floor < 0.003
    amp = np.asarray(aperture).reshape(64, 64)
    frames, screens = [], []
    for s in range(2):
        ph = von_karman_screen(64, 8.0, 3.0, np.random.SeedSequence([7, s]), pupil=amp > 0)
        ph *= rms / np.std(ph[amp > 0])
        wf = hcipy.Wavefront(hcipy.Field((amp * np.exp(1j * ph)).ravel(), optics.input_grid), 1.0)
        frames.append(np.asarray(optics.forward(wf).power))
        screens.append(ph)
    sol = b.solve(np.array(frames), "gs", 200)
    eps = relative_error(sol.phase[0], b.to_model_grid(np.array(screens), amp), erode(b.model.pupil, 3).astype(float))
    assert np.all(eps < bound), eps
    assert np.all(sol.certificate.score[0] < 1.5)


def test_a_zernike_wfs_needs_its_wavelength():
    optics, aperture = _zwfs()
    with pytest.raises(ValueError, match="keeps no wavelength: pass wavelength=") as exc:
        from_hcipy(optics, aperture)
    assert "\n" not in str(exc.value)
