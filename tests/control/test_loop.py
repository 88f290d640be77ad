"""Controllers and the integrator loop: projection, gain, sign, GS warm start."""

import numpy as np
import pytest

from pipeline.control.loop import CommandProjector, GSController, LinearController, run_loop
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.metrics import residual_rms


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
    ctrl = GSController(GerchbergSaxton(model), CommandProjector(dm_model, model.pupil), schedule=(25, 10), warm=warm)
    out = run_loop(disturbance, dm_fine, sim, ctrl, 5, 0.5, lambda r: {"rms": residual_rms(r, 0, sim.pupil)})
    assert out["rms"][0] > 1.0
    assert np.all(np.diff(out["rms"][:4]) < 0)          # falls step after step
    assert out["rms"][-1] < 0.25 * out["rms"][0]
    assert list(out["iterations"]) == [0, 25, 10, 10, 10, 10]
