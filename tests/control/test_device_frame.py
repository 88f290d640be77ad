"""The device frame (what benchmarks/gpu_check.py runs on CuPy) on NumPy: the host controllers' commands."""

import numpy as np
import pytest

from pipeline.atmosphere import scale_to_rms, von_karman_screen
from pipeline.control.controllers import LinearController, SolverController
from pipeline.control.device_frame import DeviceGSFrame, DeviceLinearFrame
from pipeline.control.projection import CommandProjector
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.solvers import build_solver


@pytest.fixture(scope="module")
def loop():
    model, _ = seal_like_models(32, oversample=2)
    g = DMGeometry(n_across=12, pitch=1 / 10)
    dm = DeformableMirror(g, 32, actuators_in_pupil(g))
    ctrl = SolverController(build_solver("gs", GerchbergSaxton(model), unwrap="wls_fast"),
                            CommandProjector(dm, model.pupil))
    lin = LinearController(LinearReconstructor(model, dm.influence_functions(), amplitude=0.02, batch=8)
                           .restricted(1e-6))
    return model, ctrl, lin


@pytest.mark.parametrize("rms, on_host", [(0.3, False), (2.5, True)])
def test_the_device_gs_frame_gives_the_controllers_commands(loop, rms, on_host):
    """A small residual never leaves the device; a large one (wrapped links) is unwrapped on the host."""
    model, ctrl, _ = loop
    screen = scale_to_rms(von_karman_screen(32, 8.0, seed=4, pupil=model.pupil), model.pupil, rms)
    image = model.image(screen)
    device = DeviceGSFrame(ctrl)
    for n in (1, 5):
        want = ctrl.frame(image, n).commands
        np.testing.assert_allclose(device.frame(image, n), want, atol=1e-9 * np.abs(want).max())
    assert (device.host_unwraps > 0) == on_host


def test_the_device_linear_frame_gives_the_controllers_commands(loop):
    model, _, lin = loop
    image = model.image(scale_to_rms(von_karman_screen(32, 8.0, seed=5, pupil=model.pupil), model.pupil, 0.2))
    want = lin.frame(image).commands
    np.testing.assert_allclose(DeviceLinearFrame(lin).frame(image), want, atol=1e-5 * np.abs(want).max())


def test_the_device_frame_is_wls_fast_s(loop):
    model, ctrl, _ = loop
    with pytest.raises(ValueError, match="^controller.unwrap:"):
        DeviceGSFrame(SolverController(build_solver("gs", ctrl.solver.gs, unwrap="wls"), ctrl.projector))
    with pytest.raises(ValueError, match="^controller.solver:"):
        DeviceGSFrame(SolverController(build_solver("raar", ctrl.solver.gs, unwrap="wls_fast"), ctrl.projector))
