"""Tests for pipeline.reconstruct.solvers: the gradients, the solvers, their budgets, refusals.

Gradients are checked against central finite differences in complex128.
Recovery tests on the model's own images are unit tests (an inverse crime,
allowed here only); the physics test takes its measurements from HCIpy's
pyramid (tests/optics/hcipy_reference.py), 4x finer and binned, q = 8: a
sensor other than the reconstruction model.
"""

import numpy as np
import pytest

from pipeline.atmosphere import pupil_rms
from pipeline.basis.zernike import ZernikeBasis
from pipeline.fft import FFT2
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil, erode
from pipeline.optics.pwfs import PyramidModel
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers import SOLVERS, build_solver, check_budgets, check_solver
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.costs import AmplitudeCost, PoissonCost, PupilPhaseObjective, detector_amplitude
from pipeline.reconstruct.solvers.handoff import handoffs
from pipeline.reconstruct.solvers.lbfgs import minimize_within
from pipeline.reconstruct.solvers.ml import _ModalObjective, radial_order, turbulence_variances
from pipeline.reconstruct.unwrap import unwrap_phase
from tests.optics.hcipy_reference import HcipyPyramid, matching_mask

P = 24


@pytest.fixture(scope="module")
def f64():
    """A 16-px complex128 pyramid model and a random 0.5 rad phase (gradient checks)."""
    model = PyramidModel(circular_pupil(16), FocalMask.pyramid(1.2), 4, dtype=np.complex128, fft_backend="scipy")
    rng = np.random.default_rng(1)
    return model, GerchbergSaxton(model), rng


def _fd_check(fun, x, rng, h=1e-6):
    """Relative difference between the directional derivative by central differences and by the gradient."""
    f, g = fun(x)
    d = rng.normal(size=x.shape)
    fd = (fun(x + h * d)[0] - fun(x - h * d)[0]) / (2 * h)
    return abs(fd - g @ d) / abs(fd)


@pytest.mark.parametrize("cost", ["amplitude", "poisson", "poisson_read_noise"])
def test_pixel_gradient_matches_finite_differences(f64, cost):
    model, gs, rng = f64
    img = model.image(rng.normal(size=(16, 16)) * 0.5)
    if cost == "amplitude":
        c = AmplitudeCost(detector_amplitude(img, gs.energy, np.float64))
    else:
        counts = rng.poisson(img * 5000 / img.sum()).astype(float)
        c = PoissonCost(counts, 5000 / gs.energy, 2.0 if cost.endswith("noise") else 0.0)
    obj = PupilPhaseObjective(Propagation(model, gs.fft), np.asarray(gs.pupil_amplitude), c)
    x = rng.normal(size=int(obj.inside.sum())) * 0.3
    assert _fd_check(obj, x, rng) < 1e-4


def test_pixel_gradient_through_a_grey_mask_matches_finite_differences():
    """An area-sampled Zernike dot is not unitary: GS goes back through its inverse, a gradient through its
    adjoint (the same array for a phase mask)."""
    from pipeline.optics.mask import ZernikeDot

    model = FourierFilterModel(circular_pupil(16), ZernikeDot(np.pi / 2, 1.06, "area"), 4, dtype=np.complex128,
                               fft_backend="scipy")
    gs = GerchbergSaxton(model)
    rng = np.random.default_rng(2)
    img = model.image(rng.normal(size=(16, 16)) * 0.3)
    prop = Propagation(model, gs.fft)
    assert prop.mask_adjoint is not prop.mask_inverse
    obj = PupilPhaseObjective(prop, np.asarray(gs.pupil_amplitude), AmplitudeCost(detector_amplitude(img, gs.energy,
                                                                                                      np.float64)))
    x = rng.normal(size=int(obj.inside.sum())) * 0.3
    assert _fd_check(obj, x, rng) < 1e-4


def test_modal_gradient_with_prior_matches_finite_differences(f64):
    model, gs, rng = f64
    basis = ZernikeBasis(20, 16, pupil=model.pupil)
    img = model.image(basis.synthesize(rng.normal(size=20) * 0.2))
    obj = PupilPhaseObjective(Propagation(model, gs.fft), np.asarray(gs.pupil_amplitude),
                              PoissonCost(img * 1e4 / img.sum(), 1e4 / gs.energy))
    modal = _ModalObjective(obj, basis.modes[:, obj.inside], 1 / turbulence_variances(basis.noll, 1.0))
    assert _fd_check(modal, rng.normal(size=20) * 0.1, rng) < 1e-4


def test_image_vjp_matches_finite_differences_and_the_pruned_objective(f64):
    """The model's vector-Jacobian product against finite differences of sum(w * image), and against the
    solvers' pruned path on the same cost (a Poisson cost's dC/dI as the weights)."""
    model, gs, rng = f64
    phase = rng.normal(size=(16, 16)) * 0.4 * model.pupil
    w = rng.normal(size=(model.n_fft,) * 2)
    g = model.image_vjp(phase, w)
    d = rng.normal(size=phase.shape) * model.pupil
    h = 1e-6
    fd = (np.sum(w * model.image(phase + h * d)) - np.sum(w * model.image(phase - h * d))) / (2 * h)
    assert abs(fd - np.sum(g * d)) < 1e-6 * abs(fd)
    assert np.all(g[model.pupil == 0] == 0)
    counts = rng.poisson(model.image(0.5 * phase) * 3000 / model.pupil_energy).astype(float)
    k = 3000 / model.pupil_energy
    mu = k * model.image(phase)
    obj = PupilPhaseObjective(Propagation(model, gs.fft), model.pupil, PoissonCost(counts, k))
    _, g_pruned = obj(phase[model.pupil > 0])
    g_model = model.image_vjp(phase, k * (1 - counts / mu))[model.pupil > 0]
    np.testing.assert_allclose(g_pruned, g_model, rtol=0, atol=1e-9 * np.abs(g_model).max())


def test_lbfgs_records_what_a_shorter_run_returns():
    """The point recorded at budget k is the one a run stopped after k evaluations returns; a quadratic is
    minimised and the method may stop before the largest budget, saying how much it spent."""
    a = np.diag(np.linspace(1, 50, 12))
    b = np.arange(12.0)

    def f(x):
        return 0.5 * x @ a @ x - b @ x, a @ x - b

    pts, spent = minimize_within(f, np.zeros(12), [3, 7, 400])
    for k, p in zip((3, 7), pts[:2]):
        alone, s = minimize_within(f, np.zeros(12), [k])
        np.testing.assert_array_equal(alone[0], p)
        assert s == [k]
    np.testing.assert_allclose(pts[2], np.linalg.solve(a, b), rtol=1e-6)
    assert spent[:2] == [3, 7] and spent[2] < 400


# -- the solvers ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def crime():
    """A 24-px complex64 pyramid model, a 60-mode basis, a 0.5 rad rms modal phase and its model image."""
    model = PyramidModel(circular_pupil(P), FocalMask.pyramid(1.2), 4)
    basis = ZernikeBasis(60, P, pupil=model.pupil)
    rng = np.random.default_rng(3)
    c = rng.normal(size=60) / (radial_order(basis.noll) + 1.0) ** (11 / 6)
    phase = basis.synthesize(c)
    phase *= 0.5 / pupil_rms(phase, model.pupil)
    return model, GerchbergSaxton(model), basis, phase


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_each_solver_recovers_a_model_image(crime, name):
    """Unit test (the model's own image): every solver reaches eps <= 1e-3 at 0.5 rad rms within 400
    equivalents, spends no more than its budget, and returns float32 phases zero outside the pupil."""
    model, gs, basis, phase = crime
    sv = build_solver(name, gs, basis=basis)
    sol = sv.solve(Measurement.noiseless(model.image(phase)), [400])
    assert sol.phase.dtype == np.float32 and sol.phase.shape == (1, P, P)
    assert np.all(sol.phase[:, model.pupil == 0] == 0)
    assert 0 < sol.cost[0] <= 400
    assert relative_error(sol.phase[0], phase, model.pupil) <= 1e-3


@pytest.mark.parametrize("name", ["gs_qn", "raar", "ml"])
def test_one_run_gives_every_budget(crime, name):
    """Budgets recorded from one run equal separate runs, frame by frame, costs included."""
    model, gs, basis, phase = crime
    meas = Measurement.noiseless(model.image(np.stack([phase, 0.6 * phase])))
    sv = build_solver(name, gs, basis=basis)
    budgets = [1, 2, 3, 8, 30]
    both = sv.solve(meas, budgets)
    assert both.phase.shape == (5, 2, P, P) and both.cost.shape == (5, 2)
    for i, b in enumerate(budgets):
        alone = sv.solve(meas, b)
        np.testing.assert_array_equal(alone.phase[0], both.phase[i])
        np.testing.assert_array_equal(alone.cost[0], both.cost[i])
        np.testing.assert_array_equal(alone.certificate.score[0], both.certificate.score[i])
    assert np.all(both.cost <= np.array(budgets)[:, None])


def test_gs_solver_is_the_papers_gs_then_unwrapping(crime):
    """``gs`` is GerchbergSaxton's record_at run, unwrapped: bit for bit."""
    model, gs, basis, phase = crime
    img = model.image(3 * phase)
    sol = build_solver("gs", gs).solve(Measurement.noiseless(img), [5, 25])
    ref = unwrap_phase(gs.reconstruct(img, record_at=[5, 25]), model.pupil, "wls").astype(np.float32)
    np.testing.assert_array_equal(sol.phase, ref)
    np.testing.assert_array_equal(sol.cost, [5, 25])


# -- exact accounting: the FFTs run, counted by the plan ---------------------------------------------

def _counted(name, weight=1.0):
    def method(self, *a, **k):
        self.count += weight
        return getattr(FFT2, name)(self, *a, **k)
    return method


class CountingFFT2(FFT2):
    """The FFT plan, counting the transforms of the model's length it runs (a pruned one counts as one; a 1-D
    filter along one axis, forward and back, as one: the separable propagation runs two per pair of FFTs it
    stands for)."""

    count = 0
    forward, inverse, forward_padded, inverse_cropped = (_counted(n) for n in (
        "forward", "inverse", "forward_padded", "inverse_cropped"))
    filter_along = _counted("filter_along")


@pytest.fixture(scope="module")
def counted():
    """A 16-px pyramid whose FFT plan counts, a 20-mode basis, and a 0.6 rad rms frame of HCIpy's pyramid."""
    model = FourierFilterModel(circular_pupil(16), matching_mask(1.2), 4, fft_backend="scipy")
    model.fft = CountingFFT2("scipy")
    basis = ZernikeBasis(20, 16, pupil=model.pupil)
    rng = np.random.default_rng(5)
    c = rng.normal(size=20) / (radial_order(basis.noll) + 1.0) ** (11 / 6)
    fine_basis = ZernikeBasis(20, 64, pupil=circular_pupil(64))
    k = 0.6 / float(pupil_rms(basis.synthesize(c), model.pupil))
    image = HcipyPyramid(16, 4, 1.2, fine=4, q=8).image(fine_basis.synthesize(c * k))
    return model, GerchbergSaxton(model), basis, image


@pytest.mark.parametrize("name", sorted(SOLVERS))
@pytest.mark.parametrize("certify", [True, False])
@pytest.mark.parametrize("noisy", [False, True])
def test_fft_count_is_four_times_the_reported_cost(counted, name, certify, noisy):
    """For budgets 1, 5, 25, 100 run alone, the FFTs a solver runs are exactly 4x the cost it reports, never
    above 4x the budget; the certificate's propagation is counted (two FFTs)."""
    model, gs, basis, image = counted
    sv = build_solver(name, gs, basis=basis)
    rng = np.random.default_rng(6)
    meas = (Measurement.counts(rng.poisson(image * 3e4 / image.sum()).astype(float)) if noisy
            else Measurement.noiseless(image))
    for b in (1, 5, 25, 100):
        gs.fft.count = 0
        sol = sv.solve(meas, b, certify=certify)
        assert gs.fft.count == 4 * sol.cost[0], (b, gs.fft.count, sol.cost[0])
        assert gs.fft.count <= 4 * b
        assert (sol.certificate is not None) == certify


def test_raar_and_gs_spend_their_whole_budget(counted):
    """GS and RAAR stop only at their budget: with the certificate, exactly 4 FFTs per equivalent."""
    model, gs, basis, image = counted
    for name in ("gs", "raar"):
        for b in (1, 5, 10, 25):
            gs.fft.count = 0
            sol = build_solver(name, gs).solve(Measurement.noiseless(image), b)
            assert gs.fft.count == 4 * b and sol.cost[0] == b


# -- the line search ------------------------------------------------------------------------------------

def test_quadratic_cut_is_the_minimiser_of_the_interpolating_quadratic():
    """For f(t) = (t - 0.3)**2 + 1 the cut from alpha = 1 lands on 0.3 (within the [0.1, 0.5] alpha clip)."""
    from pipeline.reconstruct.solvers.lbfgs import quadratic_cut

    f = (lambda t: (t - 0.3) ** 2 + 1.0)
    assert quadratic_cut(f(0.0), -0.6, 1.0, f(1.0)) == pytest.approx(0.3, abs=1e-12)
    assert quadratic_cut(f(0.0), -0.6, 2.0, f(2.0)) == pytest.approx(0.3, abs=1e-12)
    assert quadratic_cut(f(0.0), -0.6, 10.0, f(10.0)) == pytest.approx(1.0)          # clipped at 0.1 alpha
    assert quadratic_cut(1.0, -1.0, 1.0, np.inf) == 0.5


def test_lbfgs_on_a_1d_quadratic_counts_its_evaluations():
    """f(x) = 50 (x - 1)**2 from 0: the first step (0.1 / |g| along -g) undershoots, Armijo accepts it; then
    the secant (exact on a quadratic) lands on the minimum: 3 evaluations, the last at x = 1."""
    calls = []

    def f(x):
        calls.append(float(x[0]))
        return 50 * (x[0] - 1) ** 2, np.array([100 * (x[0] - 1)])

    pts, spent = minimize_within(f, np.zeros(1), [50], first_step=0.1)
    assert calls[:3] == pytest.approx([0.0, 0.1, 1.0], abs=1e-12)
    assert pts[0][0] == pytest.approx(1.0, abs=1e-12)
    assert spent[0] <= 5


def test_lbfgs_overshooting_first_step_is_cut_to_the_minimum():
    """f(x) = (x - 0.3)**2 with a first step of 1: the quadratic cut lands on 0.3 at the second evaluation
    (the old cut, alpha / denom, landed at 0.5 alpha and needed more)."""
    calls = []

    def f(x):
        calls.append(float(x[0]))
        return (x[0] - 0.3) ** 2, np.array([2 * (x[0] - 0.3)])

    minimize_within(f, np.zeros(1), [20], first_step=1.0)
    assert calls[1] == pytest.approx(1.0) and calls[2] == pytest.approx(0.3, abs=1e-12)


def test_lbfgs_follows_a_curved_valley():
    """Rosenbrock's valley from (-1.2, 1): the minimum (1, 1) within 200 evaluations, every one counted."""
    n = [0]

    def f(x):
        n[0] += 1
        a, b = x
        return (1 - a) ** 2 + 100 * (b - a * a) ** 2, np.array([-2 * (1 - a) - 400 * a * (b - a * a),
                                                                 200 * (b - a * a)])

    pts, spent = minimize_within(f, np.array([-1.2, 1.0]), [200], memory=5, first_step=0.5)
    np.testing.assert_allclose(pts[0], [1, 1], atol=1e-4)
    assert spent[0] == n[0] <= 200


def test_lbfgs_stops_after_one_failed_steepest_descent_search():
    """A cost that never decreases (its gradient points the wrong way): one steepest-descent search of at most
    MAX_CUTS evaluations after the start's, not the same search again."""
    from pipeline.reconstruct.solvers.lbfgs import MAX_CUTS

    n = [0]

    def f(x):
        n[0] += 1
        return float(x @ x), -2 * x             # descends along +x, the gradient says -x

    pts, spent = minimize_within(f, np.ones(3), [500])
    assert spent[0] == n[0] == 1 + MAX_CUTS
    np.testing.assert_array_equal(pts[0], np.ones(3))


def test_handoffs_share_runs():
    assert handoffs([5, 10, 25, 100, 400], 20, 0.8) == {4: [5], 8: [10], 20: [25, 100, 400]}
    assert handoffs([1, 2], 20, 0.8) == {1: [1, 2]}


def test_radial_orders():
    assert radial_order(np.arange(1, 16)).tolist() == [0, 1, 1, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 4]
    v = turbulence_variances(np.arange(2, 30), 2.0, 25.0)
    assert abs(v.sum() - 4.0) < 1e-12 and np.all(np.diff(v) <= 0)


def test_ml_prior_scale_is_the_frames_or_given(crime):
    """``prior_rms=None``: the prior's total variance is the start's coefficients' energy (at least
    MIN_PRIOR_RMS squared: a flat frame's start holds only noise); a given prior_rms is used as it is."""
    from pipeline.reconstruct.solvers.ml import MIN_PRIOR_RMS, prior_precision

    model, gs, basis, phase = crime
    noll = np.arange(2, 12)
    c = np.zeros(10)
    c[:2] = [0.3, 0.4]
    shape = turbulence_variances(noll, 1.0, 25.0)
    np.testing.assert_allclose(1 / prior_precision(noll, c, 1.0, None, 25.0), 0.25 * shape)
    np.testing.assert_allclose(1 / prior_precision(noll, 0 * c, 2.0, None, 25.0), MIN_PRIOR_RMS**2 * shape / 2)
    np.testing.assert_allclose(1 / prior_precision(noll, c, 1.0, 2.0, 25.0), 4.0 * shape)
    with pytest.raises(ValueError, match=r"^solver\.ml\.l0_over_d: "):
        build_solver("ml", gs, basis=basis, options={"l0_over_d": 0})


@pytest.fixture(scope="module")
def hcipy_case():
    """Two von Karman screens (D/r0 = 8 shape) at 1.5 rad rms on 60 modes, imaged by HCIpy's pyramid
    (4x finer pupil and detector, binned, q = 8), and our 24-px q = 4 model with HCIpy's mask sign."""
    from pipeline.atmosphere import von_karman_screen

    fine_basis = ZernikeBasis(60, 4 * P, pupil=circular_pupil(4 * P))
    model = FourierFilterModel(circular_pupil(P), matching_mask(1.2), 4, fft_backend="scipy")
    basis = ZernikeBasis(60, P, pupil=model.pupil)
    sensor = HcipyPyramid(P, 4, 1.2, fine=4, q=8)
    images, truths = [], []
    for seed in (0, 1):
        c = fine_basis.project(von_karman_screen(4 * P, 8, 3.125, seed, pupil=circular_pupil(4 * P)))
        truth = basis.synthesize(c)
        k = 1.5 / float(pupil_rms(truth, model.pupil))
        images.append(sensor.image(fine_basis.synthesize(c * k)))
        truths.append(truth * k)
    return model, basis, np.stack(images), np.stack(truths)


def test_each_solver_beats_gs_25_at_equal_budget_on_hcipy_images(hcipy_case):
    """On HCIpy's images (another simulator: no inverse crime), at 25 iteration-equivalents every solver
    beyond GS has a lower median interior eps than GS-25."""
    model, basis, images, truths = hcipy_case
    gs = GerchbergSaxton(model, pupil_amplitude=circular_pupil(P, oversample=4))
    interior = erode(model.pupil, 2).astype(float)
    err = {}
    for name in sorted(SOLVERS):
        sol = build_solver(name, gs, basis=basis).solve(Measurement.noiseless(images), 25)
        err[name] = float(np.median(relative_error(sol.phase[0], truths, interior)))
    for name in ("gs_qn", "raar", "ml"):
        assert err[name] < err["gs"], err


# -- refusals ----------------------------------------------------------------------------------------

def test_refusals(crime):
    model, gs, basis, phase = crime
    with pytest.raises(ValueError, match=r"^solver: unknown solver 'hio'"):
        check_solver("hio")
    for bad in (0, -3, 2.5, [5, 0]):
        with pytest.raises(ValueError, match=r"^budget: "):
            check_budgets(bad)
    with pytest.raises(ValueError, match=r"^solver\.ml\.regularisation: "):
        build_solver("ml", gs, basis=basis, options={"regularisation": -1.0})
    with pytest.raises(ValueError, match=r"^solver\.raar\.beta: "):
        build_solver("raar", gs, options={"beta": 1.5})
    with pytest.raises(ValueError, match=r"^solver\.gs_qn\.step: unknown option"):
        build_solver("gs_qn", gs, options={"step": 1})
    with pytest.raises(ValueError, match=r"^solver\.ml: needs the modal basis"):
        build_solver("ml", gs)
    with pytest.raises(ValueError, match=r"^photons: "):
        build_solver("ml", gs, basis=basis).solve(Measurement(model.image(phase), "relative", photons=0), 5)
    with pytest.raises(ValueError, match=r"^frames: "):
        build_solver("raar", gs).solve(Measurement.noiseless(np.zeros((model.n_fft,) * 2)), 5)
    with pytest.raises(ValueError, match=r"^measurement: expected a pipeline.reconstruct.measurement"):
        build_solver("raar", gs).solve(model.image(phase), 5)
    with pytest.raises(ValueError, match=r"^measurement.frames: "):
        build_solver("raar", gs).solve(Measurement.noiseless(np.ones((8, 8))), 5)


# -- RAAR on a mask that is not unitary --------------------------------------------------------------

def _area_dot(theta, diameter=1.06):
    from pipeline.optics.mask import ZernikeDot

    model = FourierFilterModel(circular_pupil(32), ZernikeDot(theta, diameter, "area"), 4, dtype=np.complex128,
                               fft_backend="scipy")
    return model, GerchbergSaxton(model)


def test_raar_support_step_is_a_projection_through_the_area_dot_inverse():
    """The area-sampled pi/2 dot passes |m| in [0.72, 1) on its rim's pixels: ``D P_A D^-1`` is still a
    projection (idempotent: applied twice it moves nothing, to 1e-12 of the field), and its fixed points are the
    fields a pupil of amplitude A makes (the model's own detector field is one)."""
    model, gs = _area_dot(np.pi / 2)
    power = np.abs(model.mask_field) ** 2
    assert power.min() < 0.6 and power.min() > 0.5          # not unitary, above MASK_FLOOR**2
    prop = Propagation(model, gs.fft)
    from pipeline.reconstruct.projectors import AmplitudeConstraint
    from pipeline.kernels import kernels

    pupil_c = AmplitudeConstraint(gs.pupil_amplitude, kernels(), shape=(32, 32))

    def p_s(x):
        return prop.forward(pupil_c.project(prop.backward(x.copy()))).copy()

    rng = np.random.default_rng(4)
    x = rng.normal(size=(model.n_fft,) * 2) + 1j * rng.normal(size=(model.n_fft,) * 2)
    once = p_s(x)
    np.testing.assert_allclose(p_s(once), once, rtol=0, atol=1e-12 * np.abs(once).max())
    e = model.detector_field(ZernikeBasis(10, 32, pupil=model.pupil).synthesize(rng.normal(0, 0.1, 10)))
    np.testing.assert_allclose(p_s(e), e, rtol=0, atol=1e-12 * np.abs(e).max())


def test_raar_recovers_the_area_dot_models_image():
    """0.2 rad rms on the area-sampled dot, the model's own image (the algorithm's fixed point, not physics):
    RAAR reaches eps < 1e-4 within 100 equivalents."""
    model, gs = _area_dot(np.pi / 2)
    basis = ZernikeBasis(30, 32, pupil=model.pupil)
    c = np.random.default_rng(5).normal(size=30) / np.arange(2, 32)
    phase = basis.synthesize(0.2 * c / np.sqrt(np.sum(c**2)))
    sol = build_solver("raar", gs, unwrap="none").solve(Measurement.noiseless(model.image(phase)), [100],
                                                      certify=False)
    assert relative_error(sol.phase[0], phase, model.pupil) < 1e-4


@pytest.mark.parametrize("name", ["raar", "certified"])
def test_raar_is_refused_where_the_mask_inverse_is_floored(name):
    """An area-sampled pi dot of 1.0 lambda/D: a rim pixel about half in the dot passes |1 - 1| / 2 ~ 0.04 of
    the field, below MASK_FLOOR, where ``D^-1`` is no inverse: RAAR (and certified, which runs it) is refused in
    one line."""
    model, gs = _area_dot(np.pi, 1.0)
    assert np.abs(model.mask_field).min() < 0.1
    with pytest.raises(ValueError, match=r"^solver\.raar: the mask passes .* below MASK_FLOOR"):
        build_solver(name, gs, basis=ZernikeBasis(5, 32, pupil=model.pupil))
