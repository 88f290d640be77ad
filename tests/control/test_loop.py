"""Controllers and the integrator loop: projection, gain, sign, GS warm start, stroke, leak, anti-windup, delay."""

import numpy as np
import pytest

from pipeline.atmosphere import FrozenFlowScreen, von_karman_screen
from pipeline.basis.zernike import ZernikeBasis
from pipeline.control.controllers import LinearController, SolverController
from pipeline.control.loop import Integrator, run_loop
from pipeline.control.projection import CommandProjector
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.metrics import residual_rms
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers import build_solver


def _dm(n_px, n_across=10, pupil_actuators=8):
    g = DMGeometry(n_across=n_across, pitch=1 / pupil_actuators, shift=(0.01, -0.02), rotation=3.0)
    return DeformableMirror(g, n_px, actuators_in_pupil(g))


def test_projector_recovers_commands_of_a_dm_phase():
    pupil = circular_pupil(48)
    dm = _dm(48)
    c = np.random.default_rng(1).normal(size=dm.n_commands)
    proj = CommandProjector(dm, pupil, rcond=1e-6)
    fitted = proj(dm.phase(c) + 3.0)          # a piston is invisible to the projection
    np.testing.assert_allclose(dm.phase(fitted) * pupil, dm.phase(c) * pupil, atol=1e-6)


class _Oracle:
    """Measures the residual exactly (a perfect sensor in the DM's space)."""

    def __init__(self, projector):
        self.projector = projector

    def reset(self):
        pass

    def measure(self, phase, focal_amplitude=None):
        return self.projector(phase), 0


class _Identity:
    def image(self, phase):
        return phase


@pytest.mark.parametrize("gain", [0.3, 0.5])
def test_integrator_shrinks_a_correctable_residual_by_one_minus_gain(gain):
    pupil = circular_pupil(48)
    dm = _dm(48)
    disturbance = dm.phase(np.random.default_rng(2).normal(size=dm.n_commands))
    out = run_loop(disturbance, dm, _Identity(), _Oracle(CommandProjector(dm, pupil, rcond=1e-9)), 6, gain,
                   lambda r: {"rms": residual_rms(r, 0, pupil)})
    np.testing.assert_allclose(out["rms"], out["rms"][0] * (1 - gain) ** np.arange(7), rtol=1e-5)
    assert out["commands"].shape == (7, dm.n_commands) and np.all(out["iterations"] == 0)


def test_gs_warm_start_continues_the_same_iterations():
    model, sim = seal_like_models(24, oversample=2)
    gs = GerchbergSaxton(model)
    rng = np.random.default_rng(3)
    img = sim.image(0.4 * rng.standard_normal((48, 48)) * sim.pupil)
    first, start = gs.reconstruct(img, n_iter=7, return_start=True)
    assert start.shape == img.shape
    # 7 iterations, then 5 from where the 7th started: the 7th to the 11th iteration of one run
    cont = gs.reconstruct(img, n_iter=5, start=start)
    np.testing.assert_allclose(cont, gs.reconstruct(img, n_iter=11), atol=2e-5)
    np.testing.assert_allclose(first, gs.reconstruct(img, n_iter=7), atol=0)
    with pytest.raises(ValueError, match="start"):
        gs.reconstruct(img, n_iter=2, start=np.zeros((3, 3)))


def _loop_setup():
    model, sim = seal_like_models(32, oversample=2)
    g = DMGeometry(n_across=10, pitch=1 / 8)
    act = actuators_in_pupil(g)
    return model, sim, DeformableMirror(g, 64, act), DeformableMirror(g, 32, act)


def test_linear_loop_corrects_a_small_dm_made_disturbance():
    model, sim, dm_fine, _ = _loop_setup()
    disturbance = dm_fine.phase(0.1 * np.random.default_rng(4).normal(size=dm_fine.n_commands))
    lin = LinearReconstructor(sim, dm_fine.influence_functions(), amplitude=0.02)
    out = run_loop(disturbance, dm_fine, sim, LinearController(lin), 8, 0.5,
                   lambda r: {"rms": residual_rms(r, 0, sim.pupil)})
    assert out["rms"][-1] < 0.05 * out["rms"][0]


@pytest.mark.parametrize("warm", [False, "predicted", "detector"])
def test_gs_loop_residual_falls_on_a_strong_disturbance(warm):
    model, sim, dm_fine, dm_model = _loop_setup()
    disturbance = dm_fine.phase(1.5 * np.random.default_rng(5).normal(size=dm_fine.n_commands))
    ctrl = SolverController(build_solver("gs", GerchbergSaxton(model)), CommandProjector(dm_model, model.pupil),
                            schedule=(25, 10), warm=warm)
    out = run_loop(disturbance, dm_fine, sim, ctrl, 5, 0.5, lambda r: {"rms": residual_rms(r, 0, sim.pupil)})
    assert out["rms"][0] > 1.0
    assert np.all(np.diff(out["rms"][:4]) < 0)          # falls step after step
    assert out["rms"][-1] < 0.25 * out["rms"][0]
    assert list(out["iterations"]) == [0, 25, 10, 10, 10, 10]


@pytest.mark.parametrize("name", ["gs_qn", "raar", "ml"])
def test_a_solver_closes_the_loop_on_a_strong_disturbance_at_its_budget(name):
    model, sim, dm_fine, dm_model = _loop_setup()
    disturbance = dm_fine.phase(1.5 * np.random.default_rng(5).normal(size=dm_fine.n_commands))
    basis = ZernikeBasis(60, 32, pupil=model.pupil)
    solver = build_solver(name, GerchbergSaxton(model), basis=basis)
    ctrl = SolverController(solver, CommandProjector(dm_model, model.pupil), schedule=(25, 10), warm="predicted")
    out = run_loop(disturbance, dm_fine, sim, ctrl, 5, 0.5, lambda r: {"rms": residual_rms(r, 0, sim.pupil)})
    assert out["rms"][0] > 1.0
    # ml's modes (60 Zernikes) cannot represent the actuators' high orders: it stops at its modal floor
    assert out["rms"][-1] < (0.5 if name == "ml" else 0.25) * out["rms"][0]
    assert list(out["iterations"]) == [0, 25, 10, 10, 10, 10]   # budgets, iteration-equivalents
    # the first measurement is the solver's reconstruction at the first budget, projected
    ctrl.reset()
    img = sim.image(disturbance)
    commands, spent = ctrl.measure(img)
    sol = solver.solve(Measurement.noiseless(img), 25, certify=False)
    np.testing.assert_array_equal(commands, ctrl.projector(sol.phase[0]))
    assert spent == 25


def test_a_solver_controller_refuses_what_it_cannot_do():
    model, _, _, dm_model = _loop_setup()
    gs, proj = GerchbergSaxton(model), CommandProjector(dm_model, model.pupil)
    raar = build_solver("raar", gs)
    with pytest.raises(ValueError, match="warm"):
        SolverController(raar, proj, warm="detector")
    with pytest.raises(ValueError, match="schedule"):
        SolverController(raar, proj, schedule=(5, 0))
    with pytest.raises(ValueError, match="photons"):
        SolverController(raar, proj, photons=0.0)
    with pytest.raises(ValueError, match="^unit: "):
        SolverController(raar, proj, unit="adu")
    with pytest.raises(ValueError, match="solver"):
        SolverController(gs, proj)
    with pytest.raises(ValueError, match="focal_amplitude"):
        SolverController(raar, proj).measure(model.image(np.zeros((32, 32))), np.ones((128, 128)))
    with pytest.raises(ValueError, match="^focal_support: the raar solver"):
        SolverController(raar, proj, focal_support=np.ones((128, 128), bool))
    with pytest.raises(ValueError, match="^warm: a gs controller takes False or 'detector' or 'predicted'"):
        SolverController(build_solver("gs", gs), proj, warm="flat")


# -- the DM's stroke, the leaky integrator, anti-windup, the loop delay --------------------------------

def _dm_space(n=48, seed=6, scale=1.0):
    """A DM, its exact projector (no influence cut), and a disturbance it can make (commands ``d``): an identity
    sensor loop."""
    pupil = circular_pupil(n)
    dm = _dm(n)
    d = scale * np.random.default_rng(seed).normal(size=dm.n_commands)
    return pupil, dm, d, _Oracle(CommandProjector(dm, pupil, rcond=1e-9, cut=0.0))


def _rms_of(pupil):
    return lambda r: {"rms": residual_rms(r, 0, pupil)}


def test_commands_never_exceed_the_stroke_and_a_tiny_stroke_cannot_correct():
    pupil, dm, d, oracle = _dm_space(scale=3.0)
    disturbance = dm.phase(d)
    free = run_loop(disturbance, dm, _Identity(), oracle, 15, 0.5, _rms_of(pupil))
    assert np.abs(free["commands"]).max() > 5.0 and np.all(free["saturated"] == 0)
    for stroke in (0.05, 2.0):
        out = run_loop(disturbance, dm, _Identity(), oracle, 15, Integrator(0.5, stroke=stroke), _rms_of(pupil))
        assert np.abs(out["commands"]).max() <= stroke
        # the actuators the disturbance needs beyond the stroke end at the limit, and are counted
        assert out["saturated"][-1] == np.count_nonzero(np.abs(d) > stroke)
    tiny = run_loop(disturbance, dm, _Identity(), oracle, 15, Integrator(0.5, stroke=0.05), _rms_of(pupil))
    assert tiny["rms"][-1] > 0.9 * tiny["rms"][0]
    assert free["rms"][-1] < 1e-3 * free["rms"][0]


def test_a_huge_stroke_is_an_unlimited_mirror():
    pupil, dm, d, oracle = _dm_space(scale=3.0)
    free = run_loop(dm.phase(d), dm, _Identity(), oracle, 10, 0.5, _rms_of(pupil))
    huge = run_loop(dm.phase(d), dm, _Identity(), oracle, 10, Integrator(0.5, stroke=1e6), _rms_of(pupil))
    np.testing.assert_array_equal(huge["commands"], free["commands"])
    np.testing.assert_array_equal(huge["rms"], free["rms"])
    assert np.all(huge["saturated"] == 0)


@pytest.mark.parametrize("leak", [0.0, 0.05, 0.3])
def test_leaky_integrator_follows_its_recursion_and_leaves_leak_over_gain_plus_leak(leak):
    pupil, dm, d, oracle = _dm_space()
    g, n = 0.4, 80
    out = run_loop(dm.phase(d), dm, _Identity(), oracle, n, Integrator(g, leak=leak), _rms_of(pupil))
    # the recursion, written out: e_k = d + c_k (residual in commands), c_(k+1) = (1 - l) c_k - g e_k
    c, expected = np.zeros_like(d), [np.zeros_like(d)]
    for _ in range(n):
        c = (1 - leak) * c - g * (d + c)
        expected.append(c)
    np.testing.assert_allclose(out["commands"], np.stack(expected), atol=1e-9 * np.abs(d).max())
    # its fixed point: the residual is l / (l + g) of the disturbance
    np.testing.assert_allclose(out["rms"][-1], out["rms"][0] * leak / (leak + g), rtol=1e-6, atol=1e-12)


def test_clamping_the_integrator_stops_windup():
    # an actuator asked for 3x the stroke for 30 frames, then for nothing: the free integrator has wound up
    # far past the stroke and holds the mirror at the limit long after; the clamped one lets go at once
    pupil, dm, d, oracle = _dm_space()
    stroke, big = 1.0, np.zeros_like(d)
    big[dm.n_commands // 2] = 3.0
    phases = [dm.phase(big), dm.phase(np.zeros_like(d))]

    def disturbance(k):
        return phases[0 if k < 30 else 1]

    free = run_loop(disturbance, dm, _Identity(), oracle, 60, Integrator(0.5, stroke=stroke), _rms_of(pupil))
    clamped = run_loop(disturbance, dm, _Identity(), oracle, 60,
                       Integrator(0.5, stroke=stroke, clip_integrator=True), _rms_of(pupil))
    for out in (free, clamped):
        assert np.abs(out["commands"]).max() <= stroke and out["saturated"][29] == 1
    a = dm.n_commands // 2
    def frames_to_let_go(out):
        ok = np.abs(out["commands"][30:, a]) < 0.01 * stroke
        return int(np.argmax(ok)) if ok.any() else len(ok)

    assert frames_to_let_go(clamped) <= 8 < 25 < frames_to_let_go(free)
    st, step = Integrator(0.5, stroke=stroke, clip_integrator=True).update(np.array([0.9]), np.array([-4.0]))
    assert st[0] == stroke and step[0] == pytest.approx(0.1)


class _NullDM:
    """Open loop: the sensor sees the disturbance alone (the mirror after it does nothing to it)."""

    def __init__(self, n_commands, n_px):
        self.n_commands, self.n_px = n_commands, n_px

    def phase(self, commands):
        return np.zeros((self.n_px, self.n_px))


def test_a_delay_of_k_frames_shifts_the_open_loop_response_by_k_steps():
    pupil, dm, d, oracle = _dm_space()
    impulse = [dm.phase(d)] + [np.zeros((48, 48))] * 12
    open_dm = _NullDM(dm.n_commands, 48)
    runs = {k: run_loop(lambda j: impulse[j], open_dm, _Identity(), oracle, 12, 0.5, _rms_of(pupil), delay=k)
            for k in (1, 2, 3)}
    base = runs[1]["commands"]
    assert np.all(base[0] == 0) and np.abs(base[1]).max() > 0
    for k in (2, 3):
        np.testing.assert_array_equal(runs[k]["commands"][k - 1:], base[:len(base) - k + 1])
        assert np.all(runs[k]["commands"][:k] == 0)


@pytest.mark.parametrize("delay", [1, 2])
def test_closed_loop_with_delay_follows_its_recursion(delay):
    pupil, dm, d, oracle = _dm_space()
    g, n = 0.3, 30
    out = run_loop(dm.phase(d), dm, _Identity(), oracle, n, g, _rms_of(pupil), delay=delay)
    # the DM at frame k holds the integrator's state after the measurement of frame k - delay
    state, on_dm = [np.zeros_like(d)], [np.zeros_like(d)] * delay
    for k in range(n):
        state.append(state[-1] - g * (d + on_dm[k]))
        on_dm.append(state[-1])
    np.testing.assert_allclose(out["commands"], np.stack(on_dm[:n + 1]), atol=1e-9 * np.abs(d).max())
    with pytest.raises(ValueError, match="delay"):
        run_loop(dm.phase(d), dm, _Identity(), oracle, 3, g, _rms_of(pupil), delay=0)


def test_warm_gs_on_a_windless_frozen_flow_screen_is_the_static_loop():
    model, sim, dm_fine, dm_model = _loop_setup()
    static = von_karman_screen(64, 8.0, 25 / 8, seed=11, pupil=sim.pupil)
    frozen = FrozenFlowScreen(64, 8.0, 25 / 8, diameter=8.0, wind_speed=0.0, frame_rate=1000.0, seed=11,
                              pupil=sim.pupil)
    np.testing.assert_array_equal(frozen(0), static)

    def loop(disturbance):
        ctrl = SolverController(build_solver("gs", GerchbergSaxton(model)), CommandProjector(dm_model, model.pupil),
                                schedule=(25,), warm="predicted")
        return run_loop(disturbance, dm_fine, sim, ctrl, 4, 0.5, _rms_of(sim.pupil))

    a, b = loop(static), loop(frozen)
    np.testing.assert_array_equal(a["commands"], b["commands"])
    np.testing.assert_array_equal(a["rms"], b["rms"])
    assert a["rms"][-1] < 0.5 * a["rms"][0]
