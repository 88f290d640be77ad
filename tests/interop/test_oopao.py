"""OOPAO's pyramid through pipeline.interop: its own camera frames of its own atmosphere (never ours: no inverse
crime) reconstructed by our solvers, the geometry read from its object (the half-pixel focal sampling of its
default psfCentering, which only the model's matching offset explains), refusals in one line."""

import contextlib
import io

import numpy as np
import pytest

from pipeline.interop.oopao import from_oopao
from pipeline.optics.pupil import erode
from pipeline.reconstruct.metrics import relative_error

pytest.importorskip("OOPAO", reason="OOPAO is the interop extra: pip install -e '.[interop]'")

NSUB, K = 24, 4


def _quiet(fn, *args, **kw):
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kw)


def _oopao(psf_centering=True, sep=4, edge=2, r0=3.0, **pyramid):
    from OOPAO.Atmosphere import Atmosphere
    from OOPAO.Pyramid import Pyramid
    from OOPAO.Source import Source
    from OOPAO.Telescope import Telescope
    tel = _quiet(Telescope, resolution=K * NSUB, diameter=8, samplingTime=1e-3, centralObstruction=0.15)
    ngs = _quiet(Source, optBand="I", magnitude=8)
    _quiet(lambda: ngs * tel)
    kw = dict(modulation=0, lightRatio=0.5, n_pix_separation=sep, n_pix_edge=edge, psfCentering=psf_centering,
              postProcessing="fullFrame")
    kw.update(pyramid)
    wfs = _quiet(Pyramid, nSubap=NSUB, telescope=tel, **kw)
    atm = _quiet(Atmosphere, telescope=tel, r0=r0, L0=25, windSpeed=[10], fractionalR0=[1], windDirection=[0],
                 altitude=[0])
    _quiet(atm.initializeAtmosphere, tel)
    return tel, ngs, wfs, atm


def _frames(tel, ngs, wfs, atm, n=4):
    frames, phases = [], []
    for i in range(n):
        _quiet(atm.generateNewPhaseScreen, seed=10 + i)
        _quiet(lambda: ngs ** atm * tel * wfs)
        frames.append(np.array(wfs.cam.frame, float))
        phases.append(np.array(tel.OPD) * 2 * np.pi / ngs.wavelength)       # what OOPAO propagated, rad
    return np.array(frames), np.array(phases)


@pytest.fixture(scope="module")
def oopao_default():
    """OOPAO's defaults (psfCentering) on a 96-px telescope, 24 subapertures, a 15 % obstruction."""
    sim = _oopao()
    return sim, from_oopao(sim[2], n_modes=60)


def test_the_geometry_is_read_from_the_object(oopao_default):
    (tel, _, wfs, _), b = oopao_default
    assert b.model.n_pupil == NSUB and b.k == K and b.frame_shape == wfs.cam.frame.shape == (56, 56)
    assert b.model.n_fft == 56 and b.model.q == pytest.approx(wfs.zeroPaddingFactor)
    # the model's pupil holds the telescope's light, averaged onto the camera's pixels
    assert b.model.pupil.sum() * K ** 2 == pytest.approx(np.asarray(tel.pupil).sum(), rel=1e-9)
    assert 0 < b.floor < 0.15


def test_oopaos_own_frames_reconstruct_with_every_solver_we_try(oopao_default):
    """0.5-1.0 rad rms screens of OOPAO's atmosphere: interior eps (2-px erosion) measured 0.024-0.050 for GS
    and RAAR at 200 iteration-equivalents, certificates 0.98-1.03."""
    sim, b = oopao_default
    frames, phases = _frames(*sim)
    truth = b.to_model_grid(phases, np.asarray(sim[0].pupil, float))
    interior = erode(b.model.pupil > 0.5, 2).astype(float)
    for name in ("gs", "raar"):
        sol = b.solve(frames, name, 200)
        eps = relative_error(sol.phase[0], truth, interior)
        assert np.all(eps < 0.06), (name, eps)
        assert not np.any(sol.certificate.stagnated[0]) and np.all(sol.certificate.score[0] < 1.5)


@pytest.fixture(scope="module")
def oopao_uncentred():
    """The same geometry with psfCentering=False (the focal samples on the PSF)."""
    sim = _oopao(psf_centering=False)
    return sim, from_oopao(sim[2], n_modes=60)


def test_the_half_pixel_of_psf_centering_is_what_makes_it_work(oopao_default, oopao_uncentred):
    """OOPAO's default frames reconstructed by the model of its psfCentering=False twin (no half-pixel offset)
    are not found: eps 0.20-0.52 (0.03-0.05 with it)."""
    sim, _ = oopao_default
    frames, phases = _frames(*sim, n=2)
    wrong = oopao_uncentred[1]
    truth = wrong.to_model_grid(phases, np.asarray(sim[0].pupil, float))
    eps = relative_error(wrong.solve(frames, "gs", 200).phase[0], truth,
                         erode(wrong.model.pupil > 0.5, 2).astype(float))
    assert np.all(eps > 0.15), eps


def test_psf_centering_off_is_mapped_too(oopao_uncentred):
    sim, b = oopao_uncentred
    assert b.phase_offset is None and b.model.apex_offset == (0.0, 0.0)
    frames, phases = _frames(*sim, n=2)
    truth = b.to_model_grid(phases, np.asarray(sim[0].pupil, float))
    eps = relative_error(b.solve(frames, "gs", 200).phase[0], truth, erode(b.model.pupil > 0.5, 2).astype(float))
    assert np.all(eps < 0.06), eps


def _small(**pyramid):
    from OOPAO.Pyramid import Pyramid
    from OOPAO.Source import Source
    from OOPAO.Telescope import Telescope
    tel = _quiet(Telescope, resolution=32, diameter=8, samplingTime=1e-3)
    ngs = _quiet(Source, optBand="I", magnitude=8)
    _quiet(lambda: ngs * tel)
    kw = dict(modulation=0, lightRatio=0.5, n_pix_separation=4, n_pix_edge=2, postProcessing="fullFrame")
    kw.update(pyramid)
    return _quiet(Pyramid, nSubap=8, telescope=tel, **kw)


def _shifted():
    wfs = _small()
    _quiet(wfs.apply_shift_wfs, sx=[1, 0, 0, 0], sy=[0, 0, 0, 0])
    return wfs


@pytest.mark.parametrize("make, needle", [
    (lambda: _small(modulation=2), "a modulated pyramid"),
    (lambda: _small(rooftop=0.5), "rooftop=0.5"),
    (_shifted, "apply_shift_wfs"),
    (lambda: _small(binning=2), "binning"),
    (lambda: object(), "cannot map a object"),
])
def test_what_cannot_be_mapped_is_refused_in_one_line(make, needle):
    with pytest.raises(ValueError, match=needle) as exc:
        from_oopao(make())
    assert "\n" not in str(exc.value) and str(exc.value).startswith("interop.from_oopao: ")
