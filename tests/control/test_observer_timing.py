"""The loop observer (rms, Strehl, long exposure) against the focal camera itself, and the frame's timing by part."""

import math

import numpy as np
import pytest

from pipeline.atmosphere import pupil_rms, scale_to_rms, von_karman_screen
from pipeline.control.controllers import PARTS, LinearController, SolverController
from pipeline.control.observer import LoopObserver
from pipeline.control.projection import CommandProjector
from pipeline.control.timing import time_frame
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.focal_camera import psf_camera
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.unwrap import unwrap_phase


def test_observer_records_rms_strehl_and_the_long_exposure_after_settle():
    pupil = circular_pupil(32)
    peak = float(psf_camera(pupil, np.zeros((32, 32)), 2.0, 48).max())
    screen = scale_to_rms(von_karman_screen(32, 4.0, seed=1, pupil=pupil), pupil, 1.0)
    frames = [0.1 * s * screen for s in range(6)]
    obs = LoopObserver(pupil, 2.0, 48, peak, settle=2, keep_psf=True)
    rec = [obs(f) for f in frames]
    assert rec[0]["strehl"] == pytest.approx(1.0) and rec[0]["rms"] == 0.0
    for f, r in zip(frames, rec):
        assert r["rms"] == pytest.approx(float(pupil_rms(f, pupil)), rel=1e-12)
        np.testing.assert_allclose(r["psf"], psf_camera(pupil, f, 2.0, 48) / peak)
        assert r["strehl"] == pytest.approx(float(r["psf"].max()))
    # frames 3, 4, 5 (index > settle) make the long exposure
    want = np.mean([psf_camera(pupil, f, 2.0, 48) / peak for f in frames[3:]], axis=0)
    np.testing.assert_allclose(obs.long_exposure(), want, rtol=1e-12)
    # the same screen, more of it: a falling Strehl, and Marechal's exp(-sigma^2) at 0.1 rad
    assert [r["strehl"] for r in rec] == sorted([r["strehl"] for r in rec], reverse=True)
    assert rec[1]["strehl"] == pytest.approx(math.exp(-0.01), abs=2e-3)
    with pytest.raises(ValueError, match="^long_exposure:"):
        LoopObserver(pupil, 2.0, 48, peak).long_exposure()      # no settle: no long exposure
    late = LoopObserver(pupil, 2.0, 48, peak, settle=10)
    late(frames[0])
    with pytest.raises(ValueError, match="^long_exposure:"):
        late.long_exposure()                                     # nothing after settle yet


@pytest.fixture(scope="module")
def controllers():
    model, _ = seal_like_models(24, oversample=2)
    g = DMGeometry(n_across=10, pitch=1 / 8)
    dm = DeformableMirror(g, 24, actuators_in_pupil(g))
    proj = CommandProjector(dm, model.pupil)
    lin = LinearReconstructor(model, dm.influence_functions(), amplitude=0.02, batch=8)
    image = model.image(0.2 * dm.influence_functions()[3])
    return (SolverController(build_solver("gs", GerchbergSaxton(model), unwrap="wls_fast"), proj),
            LinearController(lin), image)


def test_a_frame_is_the_measurement_without_state_and_its_clock_has_every_part(controllers):
    gs, lin, image = controllers
    clock = {}
    commands, phase, spent5, end = gs.frame(image, 5, clock=clock)
    gs.reset()
    measured, spent = gs.measure(image)      # schedule (25,): 25 iterations from a flat start
    np.testing.assert_array_equal(gs.frame(image, 25).commands, measured)
    assert spent == 25 and spent5 == 5 and end is None
    assert set(clock) == set(PARTS) and all(t > 0 for t in clock.values())
    assert commands.shape == (gs.projector.n_commands,) and phase.shape == gs.solver.model.pupil.shape
    # the frame is GS's iterations, the unwrapping and the projection, written out independently
    model = gs.solver.model
    wrapped = GerchbergSaxton(model).reconstruct(image, n_iter=5)
    np.testing.assert_array_equal(commands, gs.projector(unwrap_phase(wrapped, model.pupil, "wls_fast")))
    assert lin.frame(image).phase is None and lin.frame(image).spent == 0


def test_time_frame_gives_the_fastest_whole_and_parts(controllers):
    gs, lin, image = controllers
    t = time_frame(gs, image, 3, repeats=3)
    assert set(t) == {"total"} | set(PARTS)
    assert all(0 < t[k] <= t["total"] for k in PARTS)
    t = time_frame(lin, image, 0, repeats=2)
    assert t["reconstruction"] > 0 and math.isnan(t["unwrap"]) and math.isnan(t["projection"])
    with pytest.raises(ValueError, match="^repeats:"):
        time_frame(lin, image, 0, repeats=0)
