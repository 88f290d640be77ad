"""Tests for pipeline.reconstruct.solvers.certificate: a right phase is certified, a wrong one flagged.

The statistics are checked where their value is known analytically (Poisson noise, a multiplicative model
error of known size: both give a residual equal to its expectation, a score of 1); the verdicts on frames
of another simulator (HCIpy's pyramid, 4x finer and binned, q = 8), whose floor is measured as a bench's is:
its flat image against the model's.
"""

import numpy as np
import pytest

from pipeline.optics.pupil import circular_pupil, erode
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement, pixel_variance
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.solvers.certificate import certify, frame_certificate, model_floor
from tests.optics.hcipy_reference import HcipyPyramid
from tests.reconstruct.test_solvers import P, hcipy_case  # noqa: F401  (the fixture)


def _smooth_image(n=96, seed=0):
    rng = np.random.default_rng(seed)
    x = np.linspace(-1, 1, n)
    img = np.exp(-(x[:, None] ** 2 + x[None, :] ** 2) / 0.3) * (1 + 0.3 * rng.random((n, n)))
    return img / img.sum() * 1e3


def test_poisson_noise_alone_gives_a_score_of_one_and_the_residual_its_noise():
    """Counts drawn around the model image (k photo-electrons per unit, no model error): the score is 1 and the
    residual the noise's, to the sampling error of 9216 pixels."""
    mu = _smooth_image()
    k = 200.0
    frame = np.random.default_rng(1).poisson(mu * k) / k
    res, noise, score = frame_certificate(mu, frame, pixel_variance(mu, k), floor=0.0)
    assert score == pytest.approx(1.0, abs=0.03)
    assert res == pytest.approx(noise, rel=0.03)


def test_a_model_error_of_the_floors_size_gives_a_score_of_one():
    """A noiseless frame that departs from the model's flat image by the fraction f of each pixel's light: its
    floor (model_floor, as a calibration measures it) certifies that very departure with a score of 1, and
    a departure twice as large scores 2; on another frame of the same model error the score stays ~1."""
    mu = _smooth_image(seed=2)
    rng = np.random.default_rng(3)
    for f in (0.01, 0.03):
        ref = mu * (1 + f * rng.normal(size=mu.shape))
        floor = model_floor(ref, mu)
        assert floor == pytest.approx(f, rel=0.1)
        for scale in (1, 2):
            frame = mu * (1 + scale * f * rng.normal(size=mu.shape))
            _, _, score = frame_certificate(mu, frame, np.zeros_like(mu), floor=floor)
            assert score == pytest.approx(scale, rel=0.1)


@pytest.fixture(scope="module")
def hcipy_floor(hcipy_case):  # noqa: F811
    """The model's floor against HCIpy's simulator: its flat image against our model's."""
    model = hcipy_case[0]
    floor = model_floor(HcipyPyramid(P, 4, 1.2, fine=4, q=8).image(np.zeros((4 * P, 4 * P))),
                        model.image(np.zeros((P, P))))
    assert 0.05 < floor < 0.6
    return floor


def test_another_simulators_truth_is_certified_and_wrong_phases_flagged(hcipy_case, hcipy_floor):  # noqa: F811
    model, basis, images, truths = hcipy_case
    gs = GerchbergSaxton(model, pupil_amplitude=circular_pupil(P, oversample=4))
    meas = Measurement.noiseless(images, floor=hcipy_floor).flat()
    prop, a = Propagation(model, gs.fft), np.asarray(gs.pupil_amplitude)
    right = certify(prop, a, truths[None], meas, gs.energy)
    assert not right.stagnated.any() and np.all(right.score < 1.0)
    for wrong in (0 * truths, 0.5 * truths):
        c = certify(prop, a, wrong[None], meas, gs.energy)
        assert c.stagnated.all() and np.all(c.residual > 2 * right.residual)


def test_a_solvers_verdicts_follow_its_error_on_another_simulators_frames(hcipy_case, hcipy_floor):  # noqa: F811
    """GS after 2 iterations (eps ~0.6) is flagged; RAAR within 200 equivalents (eps ~0.04) is certified."""
    model, basis, images, truths = hcipy_case
    gs = GerchbergSaxton(model, pupil_amplitude=circular_pupil(P, oversample=4))
    interior = erode(model.pupil, 2).astype(float)
    meas = Measurement.noiseless(images, floor=hcipy_floor)
    early = build_solver("gs", gs).solve(meas, 2)
    assert np.all(relative_error(early.phase[0], truths, interior) > 0.4) and early.certificate.stagnated.all()
    late = build_solver("raar", gs).solve(meas, 200)
    assert np.all(relative_error(late.phase[0], truths, interior) < 0.06)
    assert not late.certificate.stagnated.any()


def test_a_converged_solver_on_noisy_frames_is_certified_by_the_noise_alone(hcipy_case):  # noqa: F811
    """Unit test (the model's own images, 1e5 photo-electrons, floor 0): the true phase's residual is the
    noise's (ratio ~1), and ML within 100 equivalents is certified."""
    model, basis, images, truths = hcipy_case
    gs = GerchbergSaxton(model)
    clean = model.image(truths)
    rng = np.random.default_rng(4)
    counts = rng.poisson(clean * (1e5 / clean.sum(axis=(-2, -1), keepdims=True))).astype(float)
    meas = Measurement.counts(counts)
    truth = certify(Propagation(model, gs.fft), np.asarray(gs.pupil_amplitude), truths[None], meas.flat(),
                    gs.energy)
    np.testing.assert_allclose(truth.score, 1.0, atol=0.05)
    sol = build_solver("ml", gs, basis=basis).solve(meas, 100)
    assert not sol.certificate.stagnated.any()
    assert np.all(sol.certificate.score < 1.1)


@pytest.mark.parametrize("kind", ["pyramid", "zernike"])
def test_the_systems_floor_follows_the_phase_and_certifies_the_truth_at_every_amplitude(kind):
    """The simulated system's floor is calibrated on known phases (flat to 3 rad rms): the truth of a frame at
    any of those amplitudes (another screen than the calibration's) scores about 1 (0.8-1.3), where the flat
    floor alone would give a right pyramid phase at 2 rad a score near 2 (a frame flagged for the model's
    error, not the solver's)."""
    from omegaconf import OmegaConf

    from pipeline.atmosphere import pupil_rms
    from pipeline.config import SystemConfig
    from pipeline.reconstruct.solvers.certificate import certify_gs
    from pipeline.system import FLOOR_RMS, build_system

    cfg = OmegaConf.structured(SystemConfig)
    cfg.pupil_px, cfg.oversample, cfg.n_modes, cfg.fft_backend = 32, 4, 40, "scipy"
    cfg.mask.kind = kind
    sys = build_system(cfg, with_linear=False)
    curve = sys.floor
    assert [r for r, _ in curve] == list(FLOOR_RMS) and np.all(curve[:, 1] > 0)
    fine, truth = sys.screens(8.0, [np.random.SeedSequence(5)], True)
    for rms in (0.25, 1.0, 2.0):
        k = rms / float(pupil_rms(truth, sys.pupil)[0])
        meas = sys.noiseless(sys.simulator.image(fine[0] * np.float32(k))[None])
        score = float(certify_gs(sys.gs, (truth * k)[None].astype(np.float32), meas).score.ravel()[0])
        assert 0.8 < score < 1.3, (rms, score)
        if kind == "pyramid" and rms == 2.0:
            flat = Measurement.noiseless(meas.frames, floor=float(curve[0, 1]))
            assert float(certify_gs(sys.gs, (truth * k)[None].astype(np.float32), flat).score.ravel()[0]) > 1.5
