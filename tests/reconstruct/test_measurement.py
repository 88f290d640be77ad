"""Tests for pipeline.reconstruct.measurement: the flux rules, the refusals, and the solvers' flux through them.

The flux tests are unit tests on the model's own images (an inverse crime, allowed here): with every flux
rule right a noiseless model image is recovered to the model's float precision, whatever its unit and
whether a detector support hides part of the light; a wrong rule shows as a bias.
"""

import numpy as np
import pytest

from pipeline.atmosphere import pupil_rms
from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement, pixel_variance
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.solvers.ml import radial_order

P = 24


@pytest.fixture(scope="module")
def case():
    """A 24-px pyramid, 40 modes, a 0.4 rad rms modal phase, its model image and a detector support that
    leaves out the outer part of the plane (what falls there is not measured)."""
    model = PyramidModel(circular_pupil(P), FocalMask.pyramid(1.2), 4, fft_backend="scipy")
    basis = ZernikeBasis(40, P, pupil=model.pupil)
    rng = np.random.default_rng(11)
    c = rng.normal(size=40) / (radial_order(basis.noll) + 1.0) ** (11 / 6)
    phase = basis.synthesize(c)
    phase *= 0.4 / pupil_rms(phase, model.pupil)
    n = model.n_fft
    x = np.abs(np.arange(n) - n / 2)
    support = (x[:, None] < 0.3 * n) & (x[None, :] < 0.3 * n)
    image = model.image(phase).astype(np.float64)
    assert 0.001 < 1 - image[support].sum() / image.sum()       # some light falls off the support
    return model, GerchbergSaxton(model), basis, phase, image, support


def test_refusals_name_the_key():
    img = np.ones((8, 8))
    cases = [
        (lambda: Measurement(img, "relative"), "photons"),
        (lambda: Measurement(img, "model"), "photons"),
        (lambda: Measurement.counts(img, support=np.ones((8, 8), bool)), "photons"),
        (lambda: Measurement(img, "relative", photons=np.inf, support=np.ones((8, 8), bool)), "unit"),
        (lambda: Measurement(img, "adu", photons=1.0), "unit"),
        (lambda: Measurement(img, "model", photons=0.0), "photons"),
        (lambda: Measurement(img, "model", photons=np.nan), "photons"),
        (lambda: Measurement(np.ones((2, 8, 8)), "model", photons=[1.0, 2.0, 3.0]), "photons"),
        (lambda: Measurement(img, "model", photons=1.0, read_noise=-1), "read_noise"),
        (lambda: Measurement(img, "model", photons=1.0, floor=-0.1), "floor"),
        (lambda: Measurement(img * np.nan, "model", photons=1.0), "frames"),
        (lambda: Measurement(np.ones(8), "model", photons=1.0), "frames"),
        (lambda: Measurement(np.zeros((8, 8)), "model", photons=1.0), "frames"),
        (lambda: Measurement.noiseless(img, "model", support=np.ones((4, 4), bool)), "support"),
        (lambda: Measurement.noiseless(img, "model", support=np.zeros((8, 8), bool)), "support"),
    ]
    for make, key in cases:
        with pytest.raises(ValueError) as e:
            make()
        msg = str(e.value)
        assert msg.startswith(f"{key}: ") and "\n" not in msg, msg


def test_flux_rules():
    rng = np.random.default_rng(0)
    counts = rng.poisson(50.0, size=(3, 8, 8)).astype(float)
    m = Measurement.counts(counts)
    np.testing.assert_array_equal(m.photons, counts.sum(axis=(-2, -1)))      # all the light on the detector
    np.testing.assert_allclose(m.on_model(10.0).sum(axis=(-2, -1)), 10.0)
    np.testing.assert_allclose(m.gain(10.0)[:, None, None] * m.on_model(10.0), counts)
    # photons given: counts per model unit from them, whatever the frames' sums
    m = Measurement.counts(counts, photons=2 * counts.sum(axis=(-2, -1)))
    np.testing.assert_allclose(m.on_model(10.0).sum(axis=(-2, -1)), 5.0)
    # relative frames are scaled to the pupil energy; model frames are left as they are
    np.testing.assert_allclose(Measurement(counts, "relative", photons=1e3).on_model(7.0).sum(axis=(-2, -1)), 7.0)
    np.testing.assert_array_equal(Measurement(counts, "model", photons=1e3).on_model(7.0), counts)
    assert Measurement.noiseless(counts).noiseless_frames and np.all(np.isinf(Measurement.noiseless(counts).gain(1)))


def test_pixel_variance_is_poisson_plus_read_noise_in_model_units():
    """A count n = k I has variance k I + s**2: in model units (I = n / k), I / k + (s / k)**2."""
    rng = np.random.default_rng(1)
    k, s, i = 40.0, 3.0, 2.5
    draws = (rng.poisson(k * i, 200_000) + rng.normal(0, s, 200_000)) / k
    assert pixel_variance(np.array(i), k, s) == pytest.approx(draws.var(), rel=0.02)
    assert np.all(pixel_variance(np.ones(3), np.inf, s) == 0)


@pytest.mark.parametrize("name", ["gs", "gs_qn", "raar", "ml"])
@pytest.mark.parametrize("unit", ["model", "photoelectrons"])
def test_a_supported_noiseless_model_image_is_recovered_in_every_unit(case, name, unit):
    """With a detector support hiding some of the light, every solver recovers the model's own noiseless image
    (eps <= 1e-3 at 200 equivalents) in model units and in counts of a known flux; ml's likelihood then
    has the scale the counts have (its old rule, the support's sum for the plane's flux, left a bias)."""
    model, gs, basis, phase, image, support = case
    if unit == "model":
        meas = Measurement.noiseless(image, "model", support=support)
    else:
        k = 1e9 / gs.energy                     # exact counts (no noise) of 1e9 photo-electrons over the plane
        meas = Measurement.counts(image * k, photons=1e9, support=support)
    sol = build_solver(name, gs, basis=basis).solve(meas, 200)
    assert relative_error(sol.phase[0], phase, model.pupil) <= 1e-3
    assert not sol.certificate.stagnated[0]


def test_ml_refuses_no_frame_whose_flux_is_stated_and_needs_one_that_is(case):
    """A normalised frame carries no flux: it must say photons (numpy.inf for noiseless), not be taken as one
    photon per unit."""
    model, gs, basis, phase, image, support = case
    with pytest.raises(ValueError, match="^photons: "):
        Measurement(image / image.sum(), "relative")
    sol = build_solver("ml", gs, basis=basis).solve(Measurement(image / image.sum(), "relative", photons=np.inf),
                                                    100)
    assert relative_error(sol.phase[0], phase, model.pupil) <= 1e-3


def test_floor_curve_is_interpolated_and_checked():
    img = np.ones((8, 8))
    m = Measurement.noiseless(img, floor=[[0.0, 0.02], [1.0, 0.04], [2.0, 0.05]])
    np.testing.assert_allclose(m.floor_at([0.0, 0.5, 1.5, 9.0]), [0.02, 0.03, 0.045, 0.05])
    assert Measurement.noiseless(img, floor=0.03).floor_at(2.0) == 0.03          # a float: every phase's
    assert np.array_equal(m.flat().floor, m.floor) and np.array_equal(m.flat().frame(0).floor, m.floor)
    for bad in ([[0.0, 0.02], [0.0, 0.03]], [[0.0, -0.1]], [[0.0, 0.1, 3.0]]):
        with pytest.raises(ValueError, match="^floor: "):
            Measurement.noiseless(img, floor=bad)
