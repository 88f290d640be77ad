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
from pipeline.bench.calibration import Calibration, relative_residual
from pipeline.optics.focal_camera import psf_on_model_grid
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.unwrap import unwrap_phase


class DetectorSensor:
    """A model seen through the detector window: ``image(phase) -> (..., rows, cols)``.

    This is the sensor a push-pull interaction matrix of the fitted model is built on.
    """

    def __init__(self, calibration: Calibration, model=None):
        self.calibration = calibration
        self.model = calibration.model() if model is None else model

    def image(self, phase):
        return self.calibration.to_detector(self.model.image(phase))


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
        self.weights = self.model.pupil                       # grey pupil: unwrapping and projection weights
        self.diameter = calibration.fitted_diameter
        self.pupil_px = int(pupil_px)
        self.unwrap = unwrap
        n = calibration.n_pupil
        c = np.arange(n) - (n - 1) / 2
        xx, yy = np.meshgrid(c, c)
        self.disk = np.hypot(xx, yy) <= self.diameter / 2
        self.inside = (self.weights > 0) & self.disk
        self.basis = ZernikeBasis(int(n_modes), n, pupil=self.inside.astype(float), diameter_px=self.diameter,
                                  dtype=np.float32)
        self.basis_out = ZernikeBasis(int(n_modes), self.pupil_px)
        # Truth-grid pixel centres on the model grid (rows, cols).
        t = (np.arange(self.pupil_px) - (self.pupil_px - 1) / 2) / self.pupil_px * self.diameter + (n - 1) / 2
        self._ty, self._tx = np.meshgrid(t, t, indexing="ij")
        _, self._nearest = ndimage.distance_transform_edt(~self.inside, return_indices=True)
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

    def on_grid(self, frames: np.ndarray) -> np.ndarray:
        """Raw frames (..., rows, cols) -> dark-subtracted, in model units, on the model grid."""
        return self.cal.to_grid(self.cal.subtract_dark(frames), self.gain)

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
        return wrapped, unwrap_phase(wrapped, self.weights, self.unwrap) * self.inside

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
        return self.cal.to_detector(self.model.image(np.asarray(phase_model_grid, np.float32))) / self.gain

    def image_residual(self, phase_model_grid: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Relative L2 over the detector of the model's image of ``phase`` against the measured frames."""
        return relative_residual(self.model_frames(phase_model_grid), self.cal.subtract_dark(frames))

    def sensor(self) -> DetectorSensor:
        return DetectorSensor(self.cal, self.model)
