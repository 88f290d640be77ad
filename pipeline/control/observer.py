"""What a closed loop records of each residual: its rms, its short-exposure Strehl, the long exposure."""

from __future__ import annotations

import numpy as np

from pipeline.atmosphere import pupil_rms
from pipeline.optics.focal_camera import psf_camera


class LoopObserver:
    """``observe`` for :func:`pipeline.control.loop.run_loop`: the focal camera's view of each residual.

    Each call records the residual's rms (rad, piston removed) and its short-exposure Strehl (the camera
    image's peak over the unaberrated peak); the images after the first ``settle`` frames add up to the long
    exposure.

    Parameters
    ----------
    pupil : ndarray, shape (P, P)
        Pupil amplitude of the residual's grid.
    sampling : float
        The camera's Shannon factor (:func:`pipeline.optics.focal_camera.psf_camera`).
    n_px : int
        The camera's pixels across.
    peak : float
        The unaberrated image's peak (the Strehl's unit).
    settle : int, optional
        Frames left out of the long exposure (those of index <= settle); None: no long exposure.
    keep_psf : bool
        Also return each frame's image (key ``psf``, in units of ``peak``).
    """

    def __init__(self, pupil: np.ndarray, sampling: float, n_px: int, peak: float, settle: int | None = None,
                 keep_psf: bool = False):
        self.pupil, self.sampling, self.n_px, self.peak = pupil, float(sampling), int(n_px), float(peak)
        self.settle, self.keep_psf = settle, bool(keep_psf)
        self._sum, self._frames, self._summed = 0.0, 0, 0

    def __call__(self, residual: np.ndarray) -> dict:
        psf = psf_camera(self.pupil, residual, self.sampling, self.n_px) / self.peak
        if self.settle is not None and self._frames > self.settle:
            self._sum = self._sum + psf
            self._summed += 1
        self._frames += 1
        out = {"rms": float(pupil_rms(residual, self.pupil)), "strehl": float(psf.max())}
        if self.keep_psf:
            out["psf"] = psf
        return out

    def long_exposure(self) -> np.ndarray:
        """The mean image of the frames after ``settle`` (units of ``peak``)."""
        if self.settle is None or self._summed == 0:
            raise ValueError("long_exposure: no frame after settle was observed")
        return self._sum / self._summed


__all__ = ["LoopObserver"]
