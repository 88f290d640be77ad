"""DM registration: from analytic maps, and from GS reconstructions of simulated frames (no inverse crime)."""

import numpy as np
import pytest

from pipeline.control.registration import (calibration_commands, geometry_vector, position_errors, push_pull_phase,
                                           register)
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil, erode
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.unwrap import unwrap_phase

NOMINAL = DMGeometry(n_across=32, pitch=1 / 24)


def _maps_of(dm, pupil, amplitude=0.5):
    """Piston-free half push-pull maps of the calibration patterns, drawn straight from the DM."""
    ph = dm.phase(calibration_commands(dm.geometry, amplitude)) * pupil
    ph -= (ph * pupil).sum(axis=(-2, -1), keepdims=True) / pupil.sum()
    return push_pull_phase(ph[0], ph[1], amplitude) * pupil, push_pull_phase(ph[2], ph[3], amplitude) * pupil


@pytest.mark.parametrize("rotation", [1.2, -2.5])
def test_register_recovers_the_geometry_from_exact_maps(rotation):
    true = DMGeometry(n_across=32, pitch=1 / 24 * 0.98, shift=(-0.011, 0.007), rotation=rotation, coupling=0.2,
                      gain=0.9)
    pupil = circular_pupil(106)
    influence, wf = _maps_of(DeformableMirror(true, 106), pupil)
    reg = register(influence, wf, pupil, NOMINAL)
    np.testing.assert_allclose(reg.vector(), geometry_vector(true), rtol=1e-4, atol=1e-5)
    assert reg.residual < 1e-4


def test_register_from_gs_reconstructions_of_simulated_frames():
    """The issue's bar: pitch to 2 %, grid offset to 0.2 actuator, from frames of the 4x finer binned simulator."""
    model, sim = seal_like_models(106, oversample=4)
    true = DMGeometry(n_across=32, pitch=1 / 24 * 1.015, shift=(0.3 / 24, -0.2 / 24), rotation=0.5, coupling=0.15)
    dm = DeformableMirror(true, sim.n_pupil, dtype=np.float32)
    a = 0.5
    frames = sim.image(dm.phase(calibration_commands(true, a)))
    ph = unwrap_phase(GerchbergSaxton(model).reconstruct(frames, n_iter=25), model.pupil)
    reg = register(push_pull_phase(ph[0], ph[1], a), push_pull_phase(ph[2], ph[3], a),
                   erode(model.pupil, 3).astype(float), NOMINAL)
    g = reg.geometry
    assert abs(g.pitch / true.pitch - 1) < 0.02
    assert position_errors(g, true, [true.central_actuator()])[0] < 0.2
    assert position_errors(g, true, actuators_in_pupil(true)).max() < 0.2
    assert abs(g.rotation - true.rotation) < 0.2
    # the nominal grid (what a loop without registration would assume) is off by more than the bar
    assert position_errors(NOMINAL, true, actuators_in_pupil(true)).max() > 0.3


def test_register_refuses_bad_maps():
    p = circular_pupil(32)
    with pytest.raises(ValueError, match="influence"):
        register(np.zeros((32, 32)), np.zeros((30, 30)), p, NOMINAL)
    with pytest.raises(ValueError, match="amplitude"):
        push_pull_phase(p, p, 0.0)
