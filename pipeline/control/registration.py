"""DM-to-sensor registration from reconstructed phases, as on SEAL (the paper's §4.1).

Four frames: the central actuator pushed and pulled, and a waffle pushed and
pulled. Each pair's half difference, reconstructed by GS, is that pattern's
phase per unit command. A Gaussian fitted to the central influence gives the
central actuator's position, the influence width and the gain; the waffle's
spectral peak gives the pitch and rotation; one joint least-squares fit of
both maps by the DM model then refines all six, and the Gaussian is
duplicated at every actuator of the registered grid.

Assumes the grid's rotation is within ±45° of the nominal axes and no mirror
flip between DM and pupil (the waffle cannot tell a 90° turn apart).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from pipeline.optics.dm import DeformableMirror, DMGeometry, waffle
from pipeline.optics.pupil import erode, pupil_coordinates
from pipeline.reconstruct.linear import interaction_chunk
from pipeline.reconstruct.unwrap import unwrap_phase

#: Registered quantities, in the order of :meth:`Registration.vector`.
PARAMETERS = ("pitch", "shift_x", "shift_y", "rotation", "coupling", "gain")


def calibration_commands(geometry: DMGeometry, amplitude: float) -> np.ndarray:
    """The four calibration patterns, shape (4, n_actuators): central actuator +a, -a, waffle +a, -a."""
    if not amplitude > 0:
        raise ValueError(f"amplitude: must be > 0, got {amplitude}")
    central = np.zeros(geometry.n_actuators)
    central[geometry.central_actuator()] = 1.0
    w = waffle(int(geometry.n_across))
    return amplitude * np.stack([central, -central, w, -w])


def push_pull_phase(phase_push: np.ndarray, phase_pull: np.ndarray, amplitude: float) -> np.ndarray:
    """Phase per unit command, ``(phi(+a) - phi(-a)) / (2 a)``: what both frames share cancels."""
    if not amplitude > 0:
        raise ValueError(f"amplitude: must be > 0, got {amplitude}")
    return (np.asarray(phase_push, float) - np.asarray(phase_pull, float)) / (2 * amplitude)


@dataclass(frozen=True)
class Registration:
    """A registered DM.

    Attributes
    ----------
    geometry : DMGeometry
        The registered grid and influence.
    residual : float
        rms of the joint fit's residual over rms of the two maps (dimensionless).
    """

    geometry: DMGeometry
    residual: float

    def vector(self) -> np.ndarray:
        """The :data:`PARAMETERS` of the geometry (pitch and shift in pupil diameters, rotation in degrees)."""
        return geometry_vector(self.geometry)


def geometry_vector(g: DMGeometry) -> np.ndarray:
    """``(pitch, shift_x, shift_y, rotation, coupling, gain)`` of a geometry."""
    return np.array([g.pitch, g.shift[0], g.shift[1], g.rotation, g.coupling, g.gain], float)


def geometry_from_vector(v, n_across: int) -> DMGeometry:
    """The geometry of a :func:`geometry_vector` (its inverse) on an ``n_across`` grid."""
    return DMGeometry(n_across=int(n_across), pitch=float(v[0]), shift=(float(v[1]), float(v[2])),
                      rotation=float(v[3]), coupling=float(v[4]), gain=float(v[5]))


def position_errors(registered: DMGeometry, true: DMGeometry, actuators=None) -> np.ndarray:
    """Distance between registered and true actuator centres, in true pitches, per actuator."""
    sel = slice(None) if actuators is None else np.asarray(actuators)
    d = registered.positions()[sel] - true.positions()[sel]
    return np.hypot(*d.T) / true.pitch


def _central_local(n: int) -> np.ndarray:
    c = (n - 1) / 2
    return np.array([n // 2 - c, n // 2 - c], float)   # (u, v) of the central actuator, in pitches


def _geometry(params, nominal: DMGeometry) -> DMGeometry:
    """Geometry from (x0, y0, pitch, rotation, sigma, gain): x0, y0 = the central actuator's centre."""
    x0, y0, pitch, rot, sigma, gain = params
    u, v = _central_local(int(nominal.n_across)) * pitch
    t = math.radians(rot)
    shift = (x0 - (math.cos(t) * u - math.sin(t) * v), y0 - (math.sin(t) * u + math.cos(t) * v))
    coupling = math.exp(-pitch**2 / (2 * sigma**2))
    return replace(nominal, pitch=float(pitch), shift=shift, rotation=float(rot),
                   coupling=min(max(coupling, 1e-12), 1 - 1e-12), gain=float(gain))


def _fit_gaussian(influence, w, x, y, sigma0):
    """(x0, y0, sigma, amplitude) of the central influence, piston removed as GS leaves it."""
    k = np.argmax(np.where(w > 0, influence, -np.inf))
    p0 = [x.flat[k], y.flat[k], sigma0, influence.flat[k]]
    sw = np.sqrt(w)

    def res(p):
        g = p[3] * np.exp(-((x - p[0]) ** 2 + (y - p[1]) ** 2) / (2 * p[2] ** 2))
        g -= np.sum(g * w) / w.sum()
        return ((g - influence) * sw)[w > 0]

    return least_squares(res, p0, x_scale="jac").x


def _waffle_peak(waffle_map, w, n_pad: int = 8):
    """(pitch, rotation in degrees) from the strongest spatial frequency of a waffle map."""
    p = waffle_map.shape[-1]
    m = n_pad * p
    spec = np.abs(np.fft.fft2(waffle_map * w, s=(m, m))) ** 2
    f = np.fft.fftfreq(m, d=1 / p)                # cycles per pupil diameter
    fx, fy = np.meshgrid(f, f)
    spec[np.hypot(fx, fy) < 2] = 0                # the piston/edge lobe is not the waffle
    k = np.argmax(spec)
    kx, ky = fx.flat[k], fy.flat[k]
    pitch = 1 / (math.sqrt(2) * math.hypot(kx, ky))
    rot = (math.degrees(math.atan2(ky, kx)) - 45) % 90
    return pitch, rot - 90 if rot > 45 else rot


def register(influence: np.ndarray, waffle_map: np.ndarray, weights: np.ndarray, nominal: DMGeometry) -> Registration:
    """Register a DM from its measured central influence and waffle (phases per unit command).

    Parameters
    ----------
    influence, waffle_map : ndarray, shape (P, P)
        Half push-pull differences (:func:`push_pull_phase`) of the central
        actuator and of the waffle :func:`pipeline.optics.dm.waffle`, radians
        per unit command, piston-free, on a P-px pupil grid.
    weights : ndarray, shape (P, P)
        Where (and how much) the maps are trusted: e.g. the pupil eroded by a
        few pixels, away from the reconstruction's edge errors.
    nominal : DMGeometry
        The grid's size (``n_across``) and the starting point of the fit.

    Returns
    -------
    Registration
    """
    influence, waffle_map = np.asarray(influence, float), np.asarray(waffle_map, float)
    w = np.asarray(weights, float)
    if influence.shape != w.shape or waffle_map.shape != w.shape or w.ndim != 2:
        raise ValueError(f"influence, waffle_map, weights: expected the same (P, P) shape, got "
                         f"{influence.shape}, {waffle_map.shape}, {w.shape}")
    if not (np.all(np.isfinite(influence)) and np.all(np.isfinite(waffle_map))) or not w.max() > 0:
        raise ValueError("influence, waffle_map: need finite maps and some positive weight")
    p = w.shape[0]
    x, y = pupil_coordinates(p)
    x0, y0, sigma, amp = _fit_gaussian(influence, w, x, y, nominal.sigma)
    pitch, rot = _waffle_peak(waffle_map, w)
    cmd = waffle(int(nominal.n_across))
    sw, inside = np.sqrt(w), w > 0
    norm = math.sqrt(np.sum(influence**2 * w) + np.sum(waffle_map**2 * w))

    def res(params):
        dm = DeformableMirror(_geometry(params, nominal), p, actuators=None)
        g = dm.geometry
        central = dm.phase(np.eye(1, g.n_actuators, g.central_actuator())[0])
        wf = dm.phase(cmd)
        out = []
        for model, meas in ((central, influence), (wf, waffle_map)):
            model = model - np.sum(model * w) / w.sum()
            out.append(((model - meas) * sw)[inside])
        return np.concatenate(out)

    start = np.array([x0, y0, pitch, rot, abs(sigma), amp])
    sol = least_squares(res, start, x_scale=np.array([pitch / 10, pitch / 10, pitch / 50, 0.2, sigma / 10,
                                                      max(abs(amp), 1e-3) / 10]), diff_step=1e-4)
    return Registration(geometry=_geometry(sol.x, nominal), residual=float(np.linalg.norm(sol.fun) / norm))


def measure_registration(sensor, gs, pupil: np.ndarray, unwrap: str, true: DMGeometry, nominal: DMGeometry,
                         amplitude: float, iterations: int, erosion_px: int) -> dict:
    """The whole procedure: four frames of the true DM on ``sensor``, GS, push-pull maps, :func:`register`.

    Parameters
    ----------
    sensor
        What measures the frames (the binned simulator: never the model GS runs).
    gs : pipeline.reconstruct.gs.GerchbergSaxton
        The reconstruction, on the model's P-px grid; ``pupil`` its pupil, ``unwrap`` its unwrapping method.
    true, nominal : DMGeometry
        The DM as it is (it makes the frames) and as designed (the fit's start).
    amplitude : float
        Push-pull command, radians.
    iterations, erosion_px : int
        GS iterations per frame; pixels the pupil is eroded by for the fit's weights.

    Returns
    -------
    dict
        ``registered`` (the :data:`PARAMETERS` vector), ``residual``, and the measured
        ``influence`` and ``waffle`` maps (radians per unit command, model grid).
    """
    dm = DeformableMirror(true, sensor.n_pupil, dtype=np.float32)
    frames = sensor.image(dm.phase(calibration_commands(true, float(amplitude))))
    ph = unwrap_phase(gs.reconstruct(frames, n_iter=int(iterations)), pupil, unwrap)
    influence = push_pull_phase(ph[0], ph[1], float(amplitude))
    waffle_map = push_pull_phase(ph[2], ph[3], float(amplitude))
    reg = register(influence, waffle_map, erode(pupil, int(erosion_px)).astype(float), nominal)
    return {"registered": reg.vector(), "residual": np.float64(reg.residual), "influence": influence,
            "waffle": waffle_map}


def zonal_matrix_chunk(sensor, dm: DeformableMirror, i: int, n_chunks: int, push_pull: float) -> dict:
    """Chunk ``i`` of ``n_chunks`` of a zonal push-pull interaction matrix: columns of a share of ``dm``'s actuators.

    Chunk 0 also carries the sensor's reference image (a flat wavefront).
    """
    n = dm.n_commands
    return interaction_chunk(sensor, lambda sel: dm.phase(np.eye(n)[sel]), n, i, n_chunks, float(push_pull))


__all__ = ["PARAMETERS", "Registration", "register", "measure_registration", "zonal_matrix_chunk",
           "calibration_commands", "push_pull_phase", "geometry_vector",
           "position_errors"]
