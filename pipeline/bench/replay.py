"""Reconstructing recorded frames through a calibrated bench model (pure: arrays in, arrays out).

:class:`BenchReplay` holds what every frame of a recording needs: the fitted
:class:`~pipeline.optics.pwfs.PyramidModel` (on detector pixels), the
detector's place on its grid, the count-to-model gain, GS with the detector
as its support (off the detector the model keeps its own amplitude), the
Zernike modes on the calibrated disk, and the resampling of model-grid
phases onto the recording's ``P x P`` truth grid (``P`` = the manifest's
``diameter_px`` samples across the calibrated pupil diameter, detector
orientation).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from pipeline.basis.zernike import ZernikeBasis
from pipeline.bench.calibration import Calibration
from pipeline.optics.focal_camera import psf_on_model_grid
from pipeline.reconstruct.fill import fill_unlit, footprint
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers.certificate import certify_gs, model_floor
from pipeline.reconstruct.metrics import relative_error, relative_residual
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.reconstruct.zernike_analytic import ZernikeAnalytic
from pipeline.optics.mask import ZernikeDot


def certificate_variables(name: str, cert) -> dict:
    """The stored form of a certificate of ``name``'s frames: ``certificate_<name>`` (its score) and
    ``stagnated_<name>``."""
    return {f"certificate_{name}": cert.score, f"stagnated_{name}": cert.stagnated}


class DetectorSensor:
    """A model seen through the detector window: ``image(phase) -> (..., rows, cols)``.

    This is the sensor a push-pull interaction matrix of the fitted model is built on.
    """

    def __init__(self, calibration: Calibration, model=None):
        self.calibration = calibration
        self.model = calibration.model() if model is None else model

    def image(self, phase):
        return self.calibration.to_detector(self.calibration.model_image(self.model, phase))


class BenchReplay:
    """A recording's fitted model and the transforms between its grids.

    Parameters
    ----------
    calibration : Calibration
        The (fitted) calibration.
    pupil_px : int
        ``P``: pixels across the truth / output grid.
    n_modes : int
        Zernike modes (Noll 2 ...) of the linear reconstructor and of projections.
    unwrap : str
        Unwrapping method (see :func:`pipeline.reconstruct.unwrap.unwrap_phase`).
    """

    def __init__(self, calibration: Calibration, pupil_px: int, n_modes: int, unwrap: str = "wls"):
        self.cal = calibration
        self.model = calibration.model()
        self.gain = calibration.gain(self.model)
        self.support = calibration.support
        self.gs = GerchbergSaxton(self.model)
        self._solvers: dict = {}
        self._analytic = None
        self._floor = None
        self.weights = self.model.pupil                       # grey pupil: unwrapping and projection weights
        self.diameter = calibration.fitted_diameter
        self.pupil_px = int(pupil_px)
        self.unwrap = unwrap
        n = calibration.n_pupil
        ox, oy = (float(v) for v in calibration.pupil_offset)     # the pupil's centre off its array's
        c = np.arange(n) - (n - 1) / 2
        xx, yy = np.meshgrid(c - ox, c - oy)
        self.disk = np.hypot(xx, yy) <= self.diameter / 2
        self.inside = (self.weights > 0) & self.disk
        self.basis = ZernikeBasis(int(n_modes), n, pupil=self.inside.astype(float), diameter_px=self.diameter,
                                  dtype=np.float32, center_px=(ox, oy))
        self.basis_out = ZernikeBasis(int(n_modes), self.pupil_px)
        # Truth-grid pixel centres on the model grid (rows, cols).
        t = (np.arange(self.pupil_px) - (self.pupil_px - 1) / 2) / self.pupil_px * self.diameter + (n - 1) / 2
        self._ty, self._tx = np.meshgrid(t + oy, t + ox, indexing="ij")
        #: What the model adds to its coherent image (a ZWFS's sub-pixel variance), taken off the frames
        #: before a reconstruction takes their square root; None for a pyramid.
        self.incoherent = calibration.incoherent_grid()
        #: The calibrated pupil's footprint (the convex hull of its lit pixels): a zonal phase is filled
        #: harmonically on its unlit pixels (vanes, gaps, missing segments) and extended beyond it.
        self.footprint = footprint(self.inside)
        _, self._nearest = ndimage.distance_transform_edt(~self.footprint, return_indices=True)
        x = (np.arange(self.pupil_px) - (self.pupil_px - 1) / 2) / self.pupil_px
        #: The P x P disk of the truth grid.
        self.truth_disk = (x[None, :] ** 2 + x[:, None] ** 2) <= 0.25
        #: The lit pupil on the truth grid, the 'full pupil' of the errors: the disk less what the
        #: calibrated pupil leaves dark (amplitude < 1/2: vanes, an obstruction, missing segments).
        lit = ndimage.map_coordinates(self.weights, [self._ty, self._tx], order=1, mode="constant") >= 0.5
        self.truth_pupil = self.truth_disk & lit

    @property
    def n_fft(self) -> int:
        return self.model.n_fft

    def on_grid(self, frames: np.ndarray, coherent: bool = True) -> np.ndarray:
        """Raw frames (..., rows, cols) -> dark-subtracted, in model units, on the model grid: with ``coherent``
        the image a reconstruction fits (less the model's incoherent part, if any, floored at 0)."""
        grid = self.cal.to_grid(self.cal.subtract_dark(frames), self.gain)
        if self.incoherent is None or not coherent:
            return grid
        return np.clip(grid - self.incoherent * self.support, 0, None)

    def reconstruct(self, frames: np.ndarray, record_at, focal_frames=None, focal_sampling=None) -> tuple:
        """GS (f-GS with PSF frames) and unwrapping of raw frames.

        Returns
        -------
        wrapped, unwrapped : ndarray, shape (len(record_at), n, P_model, P_model)
            On the model grid, radians.
        """
        kw = {}
        if focal_frames is not None:
            psf = np.clip(np.asarray(focal_frames, float), 0, None)
            amp, support = psf_on_model_grid(psf, focal_sampling, self.n_fft, self.n_fft / self.diameter)
            kw = {"focal_amplitude": np.sqrt(amp), "focal_support": support}
        wrapped = self.gs.reconstruct(self.on_grid(frames), record_at=record_at, detector_support=self.support, **kw)
        return wrapped, fill_unlit(unwrap_phase(wrapped, self.weights, self.unwrap), self.inside)

    def to_truth_grid(self, phase: np.ndarray) -> np.ndarray:
        """Model-grid phases (..., n, n) -> the recording's (..., P, P) grid, zero off the disk."""
        phase = np.asarray(phase, float)
        lead = phase.shape[:-2]
        flat = phase.reshape((-1,) + phase.shape[-2:])
        # Extend each phase beyond the pupil by its nearest inside value, so the edge interpolates cleanly.
        filled = flat[:, self._nearest[0], self._nearest[1]]
        out = np.stack([ndimage.map_coordinates(f, [self._ty, self._tx], order=1, mode="nearest") for f in filled])
        return (out * self.truth_disk).reshape(lead + out.shape[-2:])

    def project(self, phase_model_grid: np.ndarray) -> np.ndarray:
        """Zernike coefficients (rad rms) of model-grid phases, weighted by the pupil (gaps excluded)."""
        return self.basis.project(phase_model_grid)

    def model_frames(self, phase_model_grid: np.ndarray) -> np.ndarray:
        """The fitted model's detector image of model-grid phases, in counts (dark not added)."""
        phase = np.asarray(phase_model_grid, np.float32)
        return self.cal.to_detector(self.cal.model_image(self.model, phase)) / self.gain

    def image_residual(self, phase_model_grid: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Relative L2 over the detector of the model's image of ``phase`` against the measured frames."""
        return relative_residual(self.model_frames(phase_model_grid), self.cal.subtract_dark(frames))

    def solver(self, name: str):
        """The solver ``name`` (:data:`pipeline.reconstruct.solvers.SOLVERS`) over this model's GS, its
        unwrapping and its calibrated modal basis; built once."""
        if name not in self._solvers:
            self._solvers[name] = build_solver(name, self.gs, unwrap=self.unwrap, basis=self.basis)
        return self._solvers[name]

    @property
    def floor(self) -> float:
        """The kept model's floor (:func:`~pipeline.reconstruct.solvers.certificate.model_floor`): its flat image
        against the reference frame, over the detector."""
        if self._floor is None:
            self._floor = model_floor(self.cal.reference, self.model_frames(np.zeros((self.cal.n_pupil,) * 2)))
        return self._floor

    def measurement(self, frames: np.ndarray) -> Measurement:
        """Raw frames (..., rows, cols) as a measurement on the model grid: in model units on the detector's
        support; the counts (photo-electrons) per model unit are the calibration's, ``1 / gain``, so the flux
        over the model's whole plane is ``energy / gain`` (light off the detector included); the model's
        floor is :attr:`floor`. The recording states no read noise: none is assumed."""
        grid = self.on_grid(frames)
        return Measurement(grid, "model", photons=np.full(grid.shape[:-2], self.gs.energy / self.gain),
                           support=self.support, floor=self.floor)

    def certificate(self, phases: np.ndarray, frames: np.ndarray):
        """The certificate (:mod:`pipeline.reconstruct.solvers.certificate`) of model-grid ``phases`` (F, n, n)
        of raw ``frames`` (F, rows, cols)."""
        return certify_gs(self.gs, np.asarray(phases)[None], self.measurement(frames)).take(0)

    def replay_solver(self, name: str, frames: np.ndarray, budgets: list, n_iter: int, truth=None,
                      interior=None) -> dict:
        """A set of screen frames by the solver ``name`` at each budget (iteration-equivalents, ascending;
        ``n_iter`` among them is the reported one): ``phase_<name>``, ``image_residual_<name>``,
        ``cost_<name>``, the certificate at ``n_iter`` (``certificate_<name>``: its score,
        ``stagnated_<name>``: its verdict) and, with ``truth``, ``error_<name>`` (full, interior, per budget).
        """
        sol = self.solver(name).solve(self.measurement(frames), budgets)
        phases = fill_unlit(sol.phase, self.inside)                            # (budget, frame, n, n)
        at = list(budgets).index(int(n_iter))
        phase_it = np.moveaxis(self.to_truth_grid(phases), 0, 1)             # (frame, budget, P, P)
        out = {f"phase_{name}": phase_it[:, at], f"image_residual_{name}": self.image_residual(phases[at], frames),
               f"cost_{name}": sol.cost.T, **certificate_variables(name, sol.certificate.take(at))}
        if truth is not None:
            disk = self.truth_pupil
            out.update({f"error_{name}": relative_error(phase_it[:, at], truth, disk),
                        f"error_{name}_interior": relative_error(phase_it[:, at], truth, interior),
                        f"error_{name}_iter": relative_error(phase_it, truth[:, None], disk),
                        f"error_{name}_iter_interior": relative_error(phase_it, truth[:, None], interior)})
        return out

    def sensor(self) -> DetectorSensor:
        return DetectorSensor(self.cal, self.model)

    @property
    def is_zernike(self) -> bool:
        return isinstance(self.model.mask, ZernikeDot)

    def analytic(self, frames: np.ndarray) -> tuple:
        """N'Diaye et al.'s formula on the calibrated ZWFS model: (phases on the model grid [rad], clipped pixels
        per frame). The pupil is the calibration's mean amplitude, its variance added to the intensity the
        formula predicts; the frames go in in model units, as measured (the formula models the whole intensity)."""
        if self._analytic is None:
            self._analytic = ZernikeAnalytic(self.model, variance=self.cal.variance)
        phase, clipped = self._analytic.reconstruct(self.on_grid(frames, coherent=False), normalise=False,
                                                    return_clipped=True)
        return phase * self.inside, clipped

    # -- one measurement set ---------------------------------------------------------------
    def replay_zernike(self, frames: np.ndarray, noll: int, n_iter: int, linear) -> dict:
        """A Zernike-ramp set: the mode's coefficient measured by GS (unwrapped, wrapped) and by ``linear``.

        ``frames`` (amplitude, rows, cols) in counts; ``linear`` a
        :class:`~pipeline.reconstruct.linear.LinearReconstructor` on the detector.
        Coefficients in rad rms; ``image_residual`` as :meth:`image_residual`.
        """
        k = int(noll) - 2
        wrapped, unwrapped = self.reconstruct(frames, record_at=[int(n_iter)])
        out = {"measured_gs": self.project(unwrapped[0])[:, k], "measured_gs_wrapped": self.project(wrapped[0])[:, k],
               "measured_linear": linear.reconstruct(self.cal.subtract_dark(frames))[:, k],
               "image_residual": self.image_residual(unwrapped[0], frames)}
        if self.is_zernike:
            phase, clipped = self.analytic(frames)
            out.update(measured_analytic=self.project(phase)[:, k], clipped_analytic=clipped.astype(np.int32))
        return out

    def replay_screens(self, frames: np.ndarray, iterations: list, n_iter: int, linear, truth=None,
                       interior=None, focal_frames=None, focal_sampling=None) -> dict:
        """A set of screen frames: GS (and f-GS when focal frames are given) and ``linear`` phases, with errors.

        Parameters
        ----------
        frames : ndarray, shape (F, rows, cols)
            Detector frames, counts.
        iterations : list of int
            GS iterations recorded (ascending); ``n_iter`` among them is the reported one.
        linear : LinearReconstructor
        truth : ndarray, shape (F, P, P), optional
            The phases the bench applied [rad] (a synthetic recording's): then the errors ``error_*``
            (relative rms, over the calibrated pupil and over ``interior``).
        focal_frames, focal_sampling : optional
            The focal camera's frames and sampling (pixels per lambda/D) for f-GS.

        Returns
        -------
        dict
            Phases on the truth grid [rad] (``phase_gs``, ``phase_linear``, per iteration ``phase_gs_iter``,
            ...), the model's frames and the residuals, under the names the bench replay study stores.
        """
        at = list(iterations).index(int(n_iter))
        wrapped, unwrapped = self.reconstruct(frames, record_at=iterations)
        phase_it = np.moveaxis(self.to_truth_grid(unwrapped), 0, 1)            # (frame, iteration, P, P)
        phase = phase_it[:, at]
        lin = self.basis_out.synthesize(linear.reconstruct(self.cal.subtract_dark(frames)))
        cert = self.certificate(unwrapped[at], frames)
        out = {"phase_gs": phase, "phase_linear": lin, "image_residual": self.image_residual(unwrapped[at], frames),
               **certificate_variables("gs", cert),
               "phase_gs_iter": phase_it, "phase_gs_wrapped_iter": np.moveaxis(self.to_truth_grid(wrapped), 0, 1),
               "phase_gs_projected": self.basis_out.synthesize(self.project(unwrapped[-1])),
               "frame_measured": self.cal.subtract_dark(frames), "frame_model": self.model_frames(unwrapped[at])}
        disk = self.truth_pupil
        if truth is not None:
            out.update(truth=truth, truth_projected=self.basis_out.synthesize(self.basis_out.project(truth)),
                       error_gs=relative_error(phase, truth, disk), error_linear=relative_error(lin, truth, disk),
                       error_gs_interior=relative_error(phase, truth, interior),
                       error_linear_interior=relative_error(lin, truth, interior),
                       error_gs_iter=relative_error(phase_it, truth[:, None], disk))
        if self.is_zernike:
            ana, clipped = self.analytic(frames)
            ana = self.to_truth_grid(ana)
            out.update(phase_analytic=ana, clipped_analytic=clipped.astype(np.int32))
            if truth is not None:
                out.update(error_analytic=relative_error(ana, truth, disk),
                           error_analytic_interior=relative_error(ana, truth, interior))
        if focal_frames is not None:
            _, fu = self.reconstruct(frames, record_at=iterations, focal_frames=focal_frames,
                                     focal_sampling=focal_sampling)
            f_it = np.moveaxis(self.to_truth_grid(fu), 0, 1)
            out.update(phase_fgs=f_it[:, at], image_residual_fgs=self.image_residual(fu[at], frames))
            if truth is not None:
                out.update(error_fgs=relative_error(f_it[:, at], truth, disk),
                           error_fgs_interior=relative_error(f_it[:, at], truth, interior),
                           error_fgs_iter=relative_error(f_it, truth[:, None], disk))
        return out
