"""The closed loop's system: the DM where it is and where registration put it, the interaction-matrix sensor, the
integrator from the stroke, the controllers by name, the focal camera that records the loop.

``closed_loop`` (a static screen) and ``closed_loop_dynamic`` (frozen flow) drive the same misplaced DM,
registered as on SEAL, with the same controllers. Their settings (``study.dm``, ``study.registration``,
``study.controller`` and the loop's own keys) are read by attribute, from a config or any object with them;
what is computed once and cached (the registration, the zonal matrix) comes in as arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from pipeline.atmosphere import FrozenFlowScreen, frozen_flow_travel, pupil_rms
from pipeline.control.controllers import LinearController, SolverController
from pipeline.control.loop import Integrator, run_loop
from pipeline.control.observer import LoopObserver
from pipeline.control.projection import CommandProjector, FittingError
from pipeline.control.registration import geometry_from_vector, geometry_vector, position_errors
from pipeline.control.timing import time_frame
from pipeline.noise import NoisySensor
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.focal_camera import psf_camera
from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.system import UNWRAP_METHODS

#: SEAL's BMC Kilo-DM: about 1.5 um of surface stroke, 3 um of wavefront, i.e. +-1.5 um = +-14.8 rad at 635 nm.
SEAL_STROKE = 2 * math.pi * 1.5e-6 / 635e-9

#: Stream of the noisy zonal matrix's photon noise (with the config's seed and the chunk index).
IM_NOISE_STREAM = 0x1A3

#: A controller name's suffix for the warm-started schedule (``gs_warm``, ``raar_warm``).
WARM_SUFFIX = "_warm"


@dataclass
class DMConfig:
    """The true DM, and where it lands relative to its nominal grid (what registration must find)."""

    actuators_across: int = 32        # the grid (BMC Kilo: 32 x 32)
    pupil_actuators: float = 24.0     # nominal actuators across the pupil: pitch = D / pupil_actuators
    coupling: float = 0.15            # influence at the neighbouring actuator
    gain: float = 1.0                 # phase at an actuator per unit command (rad / rad)
    scale: float = 1.015              # true pitch / nominal pitch
    shift: List[float] = field(default_factory=lambda: [0.3, -0.2])   # true grid offset (x, y), pitches
    rotation: float = 0.5             # true grid rotation, degrees
    margin: float = 0.5               # controlled: registered centres within the pupil radius + margin pitches
    stroke: Optional[float] = None    # +- rad of wavefront an actuator reaches (driver clips); None: unlimited


@dataclass
class RegistrationConfig:
    """Registration frames, and an error added to the registered DM on purpose."""

    amplitude: float = 0.5            # push-pull command, rad
    iterations: int = 25              # GS iterations per registration frame
    erosion_px: int = 3               # the fit ignores this many edge pixels of the reconstructions
    # offset added to the registered grid (x, y), pitches
    error_shift: List[float] = field(default_factory=lambda: [0.0, 0.0])
    error_rotation: float = 0.0       # rotation added to the registered grid, degrees
    error_scale: float = 1.0          # registered pitch multiplied by this


@dataclass
class ControllerConfig:
    """The integrator's leak and anti-windup (both off: a pure integrator, as the paper's), and the frame's
    reconstruction: the unwrapping of GS's phases and the linear controller's pixels and precision."""

    leak: float = 0.0                 # c_k = (1 - leak) c_(k-1) - gain m_k
    clip_integrator: bool = False     # clamp the integrator's state to the stroke (anti-windup)
    unwrap: Optional[str] = None      # the loop frames' unwrapping: wls | wls_fast | skimage | none (null: system's)
    # the linear controller reads the pixels holding all but this share of its command matrix's squared norm,
    # in float32; null: every pixel, float64
    linear_energy: Optional[float] = None


@dataclass
class LoopConfig:
    """The loop's clock and the wind (a loop on moving turbulence)."""

    frame_rate: float = 1000.0        # loop frame rate, Hz
    wind_speed: float = 10.0          # the layer's frozen-flow speed, m/s
    wind_direction: float = 0.0       # degrees, from +x towards +y
    delay: int = 1                    # frames from a measurement to its correction on the DM (1 or 2)


@dataclass
class TelescopeConfig:
    """The telescope the turbulence is scaled to."""

    diameter: float = 8.0             # m: with r0 = D / (D/r0) and the wind, sets the temporal error


def travel(study, frames: int) -> float:
    """Pupil diameters the frozen-flow screen moves in ``frames`` (``study.loop``, ``study.telescope``; 0 where
    the clock or the diameter is not positive: refused anyway)."""
    s = study
    if not (s.loop.frame_rate > 0 and s.telescope.diameter > 0):
        return 0.0
    return frozen_flow_travel(s.loop.wind_speed, s.loop.frame_rate, s.telescope.diameter, frames)


def loop_checks(s) -> list:
    """(key, ok, why) of the keys both loop studies share (``s``: the study's settings)."""
    d, r, c = s.dm, s.registration, s.controller
    return [
        ("gain", 0 < s.gain < 2, "must be in (0, 2)"),
        ("push_pull", s.push_pull > 0, "must be > 0"),
        ("linear_im_on", s.linear_im_on in ("simulator", "model"), "must be 'simulator' or 'model'"),
        ("im_photons", s.im_photons is None or s.im_photons > 0, "must be > 0 (or null: a noise-free matrix)"),
        ("im_frames", int(s.im_frames) == s.im_frames and s.im_frames >= 1, "must be an integer >= 1"),
        ("camera_sampling", s.camera_sampling > 0, "must be > 0"),
        ("camera_px", s.camera_px >= 8, "must be >= 8"),
        ("photons", s.photons is None or s.photons > 0, "must be > 0 (or null: noise-free)"),
        ("dm.actuators_across", d.actuators_across >= 2, "must be >= 2"),
        ("dm.pupil_actuators", 1 <= d.pupil_actuators <= d.actuators_across, "must be in [1, actuators_across]"),
        ("dm.coupling", 0 < d.coupling < 1, "must be in (0, 1)"),
        ("dm.gain", d.gain > 0, "must be > 0"),
        ("dm.scale", d.scale > 0, "must be > 0"),
        ("dm.shift", len(d.shift) == 2, "needs (x, y)"),
        ("dm.margin", d.margin >= -0.5, "must be >= -0.5"),
        ("dm.stroke", d.stroke is None or d.stroke > 0, "must be > 0 (or null: unlimited)"),
        ("controller.leak", 0 <= c.leak < 1, "must be in [0, 1)"),
        ("controller.clip_integrator", not c.clip_integrator or d.stroke is not None,
         "needs study.dm.stroke (there is nothing to clamp to)"),
        ("controller.unwrap", c.unwrap is None or c.unwrap in UNWRAP_METHODS,
         f"must be one of {UNWRAP_METHODS} (or null: system.unwrap)"),
        ("controller.linear_energy", c.linear_energy is None or 0 < c.linear_energy < 1,
         "must be in (0, 1) (or null: every pixel, float64)"),
        ("registration.amplitude", r.amplitude > 0, "must be > 0"),
        ("registration.iterations", r.iterations >= 1, "must be >= 1"),
        ("registration.erosion_px", r.erosion_px >= 0, "must be >= 0"),
        ("registration.error_shift", len(r.error_shift) == 2, "needs (x, y)"),
        ("registration.error_scale", r.error_scale > 0, "must be > 0"),
    ]


# -- the DM: nominal, true, registered ------------------------------------------------------

def nominal_geometry(dm) -> DMGeometry:
    """The DM as designed (``dm``: :class:`DMConfig`'s keys)."""
    return DMGeometry(n_across=int(dm.actuators_across), pitch=1 / float(dm.pupil_actuators),
                      coupling=float(dm.coupling))


def true_geometry(dm) -> DMGeometry:
    """Where the DM really is: the nominal grid scaled, shifted (in pitches) and rotated."""
    return nominal_geometry(dm).misregistered(scale=float(dm.scale), shift_pitches=tuple(dm.shift),
                                              rotation=float(dm.rotation), gain=float(dm.gain))


def registered_geometry(vector, dm, registration) -> DMGeometry:
    """The DM the loops use: the registration's :func:`~pipeline.control.registration.geometry_vector` with the
    error ``registration`` (:class:`RegistrationConfig`'s keys) injects on purpose."""
    r = registration
    return geometry_from_vector(vector, dm.actuators_across).rescaled(
        float(r.error_scale), shift_pitches=tuple(r.error_shift), rotation=float(r.error_rotation))


def controlled_actuators(registered: DMGeometry, margin: float) -> np.ndarray:
    """The actuators the loops drive: registered centres inside the pupil (plus ``margin`` pitches)."""
    return actuators_in_pupil(registered, float(margin))


def interaction_sensor(study, seed: int, sys, registered: DMGeometry, act: np.ndarray, chunk: int):
    """(sensor, DM on its grid) a zonal interaction matrix is measured with: the simulator and the true DM (as a
    bench measures it), or the model and the registered DM (``study.linear_im_on``); with ``study.im_photons``,
    each frame of chunk ``chunk`` the mean of ``study.im_frames`` noisy frames."""
    s = study
    if s.linear_im_on == "model":
        sensor, dm = sys.model, DeformableMirror(registered, sys.model.n_pupil, act)
    else:
        sensor, dm = sys.simulator, DeformableMirror(true_geometry(s.dm), sys.simulator.n_pupil, act,
                                                     dtype=np.float32)
    if s.im_photons is not None:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), IM_NOISE_STREAM, int(chunk)]))
        sensor = NoisySensor(sensor, float(s.im_photons), rng, frames=int(s.im_frames))
    return sensor, dm


def integrator(study) -> Integrator:
    """The loop's integrator; the stroke in rad of wavefront becomes the true DM's command limit."""
    s = study
    stroke = None if s.dm.stroke is None else float(s.dm.stroke) / float(s.dm.gain)
    return Integrator(float(s.gain), leak=float(s.controller.leak), stroke=stroke,
                      clip_integrator=bool(s.controller.clip_integrator))


def split_controller(name: str) -> tuple[str, bool]:
    """(base name, warm): ``"raar_warm"`` is ``("raar", True)``, ``"gs"`` is ``("gs", False)``."""
    if name.endswith(WARM_SUFFIX):
        return name[: -len(WARM_SUFFIX)], True
    return name, False


def camera_axis(study) -> np.ndarray:
    """The focal camera's pixel coordinates, lambda/D."""
    n = int(study.camera_px)
    return (np.arange(n) - n // 2) / (2 * float(study.camera_sampling))


class LoopSystem:
    """What one worker's loops share: the system, the registered and true DMs, the projector, the linear
    reconstructor, the focal camera's flat PSF.

    Parameters
    ----------
    sys : pipeline.system.System
    study
        The loop's settings (``dm``, ``registration``, ``controller``, ``photons``, the camera's).
    registration : dict
        The registration's arrays (:func:`~pipeline.control.registration.measure_registration`).
    matrices : dict, optional
        The zonal matrix's ``reference``, ``interaction_matrix`` (and ``command_matrix``): the linear
        controller's.
    """

    def __init__(self, sys, study, registration: dict, matrices: dict | None = None):
        s = self.study = study
        self.sys, self.arrays = sys, registration
        self.registered = registered_geometry(registration["registered"], s.dm, s.registration)
        self.act = controlled_actuators(self.registered, s.dm.margin)
        self.dm_reg = DeformableMirror(self.registered, sys.model.n_pupil, self.act)
        self.dm_true = DeformableMirror(true_geometry(s.dm), sys.simulator.n_pupil, self.act, dtype=np.float32)
        self.projector = CommandProjector(self.dm_reg, sys.pupil)
        self.unwrap = s.controller.unwrap or sys.unwrap
        self.linear, self._fitting = None, None
        if matrices is not None:
            m = matrices
            self.linear = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"],
                                                            m.get("command_matrix"))
            if s.controller.linear_energy is not None:
                self.linear = self.linear.restricted(float(s.controller.linear_energy))
        fine = sys.simulator.pupil
        self.flat_psf = psf_camera(fine, np.zeros(fine.shape), float(s.camera_sampling), int(s.camera_px))
        self.peak = float(self.flat_psf.max())
        self.focal_support = None

    def controller(self, name: str, schedule, warm=False):
        """The controller ``name`` at ``schedule`` (GS iterations, a solver's iteration-equivalents, per frame):
        ``linear``, ``fgs`` (GS with the focal camera: :attr:`focal_support` set), or a solver's name (``gs``,
        ``gs_qn``, ``raar``, ``ml``), unwrapping as ``study.controller.unwrap``; a solver assumes the loop
        frames' flux (``study.photons``, or a noise-free frame's)."""
        if name == "linear":
            return LinearController(self.linear)
        if name == "fgs":
            return SolverController(self.sys.solver("gs", unwrap=self.unwrap), self.projector,
                                    schedule=tuple(schedule), warm=warm, focal_support=self.focal_support)
        if self.study.photons is None:
            unit, photons = "relative", np.inf
        else:
            unit, photons = "photoelectrons", float(self.study.photons)
        return SolverController(self.sys.solver(name, unwrap=self.unwrap), self.projector,
                                schedule=tuple(schedule), warm=warm, unit=unit, photons=photons)

    def frozen_flow(self, d_over_r0: float, seed) -> FrozenFlowScreen:
        """The moving screen (``study.loop``, ``study.telescope``) on the simulator's grid, drawn from ``seed``."""
        s, sys = self.study, self.sys
        return FrozenFlowScreen(sys.simulator.n_pupil, float(d_over_r0), sys.l0_over_d, float(s.telescope.diameter),
                                float(s.loop.wind_speed), float(s.loop.frame_rate), seed,
                                direction=float(s.loop.wind_direction), pupil=sys.simulator.pupil)

    def run(self, disturbance, controller, observe, noise_seed=None, delay: int = 1, focal_amplitude=None,
            floor: list | None = None) -> dict:
        """:func:`~pipeline.control.loop.run_loop` of ``study.n_steps`` on the true DM, measured by the simulator
        (with ``study.photons``' Poisson noise drawn from ``noise_seed``), through the study's integrator;
        ``floor`` (a list, for an evolving disturbance) receives each frame's (DM fitting residual, open-loop
        rms) [rad]."""
        sensor, s = self.sys.simulator, self.study
        if s.photons is not None:
            sensor = NoisySensor(sensor, float(s.photons), np.random.default_rng(noise_seed))
        def recorded(k):
            phase = disturbance(k)
            floor.append((self.fitting_rms(phase), float(pupil_rms(phase, self.sys.simulator.pupil))))
            return phase

        return run_loop(disturbance if floor is None else recorded, self.dm_true, sensor, controller, int(s.n_steps), integrator(s), observe,
                        focal_amplitude=focal_amplitude, delay=int(delay))

    def fitting_rms(self, fine: np.ndarray) -> float:
        """Residual of the true DM's best fit of a screen (fit on the model grid, residual on the fine one)."""
        if self._fitting is None:   # one pseudo-inverse per worker, not per screen
            sys = self.sys
            self._fitting = FittingError(self.dm_true, sys.fine_to_model, sys.pupil, sys.simulator.pupil)
        return self._fitting(fine)

    def frame_seconds(self, controller, disturbance: np.ndarray, commands: np.ndarray, n: int,
                      repeats: int) -> tuple[float, float]:
        """(the whole frame, its reconstruction alone; NaN for the linear controller) seconds of ``controller``'s
        frame of ``disturbance`` (fine grid, rad) corrected by ``commands`` on the true DM, fastest of ``repeats``
        (:func:`pipeline.control.timing.time_frame`)."""
        image = self.sys.simulator.image(disturbance + self.dm_true.phase(commands))
        t = time_frame(controller, image, n, repeats)
        return t["total"], (t["reconstruction"] if controller.kind != "linear" else np.nan)

    def observer(self, settle=None, keep_psf=False) -> LoopObserver:
        """The focal camera's record of a loop's residuals (on the simulator's grid)."""
        s = self.study
        return LoopObserver(self.sys.simulator.pupil, float(s.camera_sampling), int(s.camera_px), self.peak,
                            settle=settle, keep_psf=keep_psf)

    def grid_commands(self, commands: np.ndarray) -> np.ndarray:
        """(..., actuators on the grid) of the driven actuators' commands, NaN elsewhere."""
        out = np.full(commands.shape[:-1] + (int(self.study.dm.actuators_across) ** 2,), np.nan, np.float32)
        out[..., self.act] = commands
        return out

    def registration_values(self) -> dict:
        """The registration's stored values: both geometries, its errors, the measured and registered maps."""
        true, reg, a, pupil = true_geometry(self.study.dm), self.registered, self.arrays, self.sys.pupil
        central = np.eye(1, reg.n_actuators, reg.central_actuator())[0]
        return {"dm_true": geometry_vector(true), "dm_registered": geometry_vector(reg),
                "registration_offset_error": position_errors(reg, true, [true.central_actuator()])[0],
                "registration_max_position_error": position_errors(reg, true, self.act).max(),
                "registration_residual": np.float64(a["residual"]), "n_controlled": np.int32(self.act.size),
                "influence_measured": a["influence"] * pupil, "waffle_measured": a["waffle"] * pupil,
                "influence_registered": DeformableMirror(reg, self.sys.model.n_pupil).phase(central) * pupil}


__all__ = ["SEAL_STROKE", "DMConfig", "RegistrationConfig", "ControllerConfig", "LoopConfig", "TelescopeConfig",
           "LoopSystem", "camera_axis", "travel",
           "controlled_actuators", "integrator", "interaction_sensor", "loop_checks", "nominal_geometry",
           "registered_geometry", "split_controller", "true_geometry"]
