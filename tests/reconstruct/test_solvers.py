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
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil, erode
from pipeline.optics.pwfs import PyramidModel
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.solvers import SOLVERS, build_solver, check_budgets, check_solver
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.base import AmplitudeCost, PoissonCost, PupilPhaseObjective, detector_amplitude
from pipeline.reconstruct.solvers.gs_qn import handoffs
from pipeline.reconstruct.solvers.lbfgs import minimize_within
from pipeline.reconstruct.solvers.ml import _ModalObjective, kolmogorov_variances, radial_order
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
    assert prop.mask_adjoint is not prop.mask_conj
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
    modal = _ModalObjective(obj, basis.modes[:, obj.inside], 1 / kolmogorov_variances(basis.noll, 1.0))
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
    sol = sv.solve(model.image(phase), [400], photons=1e12)
    assert sol.phase.dtype == np.float32 and sol.phase.shape == (1, P, P)
    assert np.all(sol.phase[:, model.pupil == 0] == 0)
    assert 0 < sol.cost[0] <= 400
    assert relative_error(sol.phase[0], phase, model.pupil) <= 1e-3


@pytest.mark.parametrize("name", ["gs_qn", "raar", "ml"])
def test_one_run_gives_every_budget(crime, name):
    """Budgets recorded from one run equal separate runs, frame by frame; costs add up as documented."""
    model, gs, basis, phase = crime
    imgs = model.image(np.stack([phase, 0.6 * phase]))
    sv = build_solver(name, gs, basis=basis)
    both = sv.solve(imgs, [8, 30], photons=1e9)
    assert both.phase.shape == (2, 2, P, P) and both.cost.shape == (2, 2)
    for i, b in enumerate((8, 30)):
        alone = sv.solve(imgs, b, photons=1e9)
        np.testing.assert_array_equal(alone.phase[0], both.phase[i])
        np.testing.assert_array_equal(alone.cost[0], both.cost[i])
    if name == "raar":      # a GS polish of min(5, b // 5) ends each run: cost b
        np.testing.assert_array_equal(both.cost, [[8, 8], [30, 30]])
        bare = build_solver(name, gs, options={"polish": 0}).solve(imgs, [8, 30])
        np.testing.assert_array_equal(bare.cost, [[7.5, 7.5], [29.5, 29.5]])    # b - 1 iterations, a readout
    else:
        assert np.all(both.cost <= [[8], [30]])


def test_gs_solver_is_the_papers_gs_then_unwrapping(crime):
    """``gs`` is GerchbergSaxton's record_at run, unwrapped: bit for bit."""
    model, gs, basis, phase = crime
    img = model.image(3 * phase)
    sol = build_solver("gs", gs).solve(img, [5, 25])
    ref = unwrap_phase(gs.reconstruct(img, record_at=[5, 25]), model.pupil, "wls").astype(np.float32)
    np.testing.assert_array_equal(sol.phase, ref)
    np.testing.assert_array_equal(sol.cost, [5, 25])


def test_handoffs_share_runs():
    assert handoffs([5, 10, 25, 100, 400], 20, 0.8) == {4: [5], 8: [10], 20: [25, 100, 400]}
    assert handoffs([1, 2], 20, 0.8) == {1: [1, 2]}


def test_radial_orders():
    assert radial_order(np.arange(1, 16)).tolist() == [0, 1, 1, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 4]
    v = kolmogorov_variances(np.arange(2, 30), 2.0)
    assert abs(v.sum() - 4.0) < 1e-12 and np.all(np.diff(v) <= 0)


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
        sol = build_solver(name, gs, basis=basis).solve(images, 25, photons=1e10)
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
        build_solver("ml", gs, basis=basis).solve(model.image(phase), 5, photons=0)
    with pytest.raises(ValueError, match=r"^images: "):
        build_solver("raar", gs).solve(np.zeros((model.n_fft,) * 2), 5)
