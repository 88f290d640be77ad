"""What a detector frame is, for a reconstructor: its unit, its flux, where it is measured, and its noise.

Every solver takes a :class:`Measurement`, and the flux rules live here
alone. A frame is on the model's detector grid (N, N) in one of three units:

- ``"photoelectrons"``: counts. Without a detector support the frame's sum is
  its flux by default (all the light the model's detector plane holds fell on
  the detector); with a support ``photons`` must be given (the counts on part
  of the plane do not say how much fell outside it).
- ``"model"``: the model's intensity scale (a flat wavefront gives
  ``model.image(0)``; a calibrated bench frame, :meth:`~pipeline.bench.replay.
  BenchModel.on_grid`). ``photons`` is required.
- ``"relative"``: any linear unit (a simulator's image, a normalised frame),
  scaled to the model's pupil energy frame by frame. ``photons`` is required;
  no detector support (the scale would be unknown there).

``photons`` is the photo-electrons the model's whole detector plane holds per
frame (the pupil's flux times the throughput): the one number that ties the
model's intensity to counts, ``gain = photons / energy`` photo-electrons per
model unit. ``numpy.inf`` is a noiseless frame (no sentinel flux): a
likelihood then has no noise scale and a noise band is zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNITS = ("photoelectrons", "model", "relative")


@dataclass(frozen=True)
class Measurement:
    """Detector frames and what a reconstructor needs to know of them.

    Parameters
    ----------
    frames : ndarray, shape (..., N, N)
        Detector frames on the model's grid, in ``unit``.
    unit : {"photoelectrons", "model", "relative"}
        See the module's docstring.
    photons : float or ndarray, shape frames.shape[:-2], optional
        Photo-electrons per frame over the model's whole detector plane; ``numpy.inf``: noiseless. Default
        (``"photoelectrons"`` without a support only) the frames' sums.
    support : ndarray of bool, shape (N, N), optional
        The measured pixels (a camera smaller than the model's grid); elsewhere nothing is measured.
    read_noise : float
        Detector read noise [e- rms per pixel].
    floor : float, or sequence of (rms, floor) pairs
        The model's floor (:func:`~pipeline.reconstruct.solvers.certificate.model_floor`): the image
        difference the reconstruction model leaves on a frame whose phase it has exactly, measured at
        calibration: on the reference frame (a float: the flat wavefront's, at every phase), or on frames
        of known phases of increasing rms [rad] (pairs, rms increasing: a model's error grows with the
        phase; :meth:`floor_at` interpolates, flat beyond the ends). 0: a model without error.
    """

    frames: np.ndarray
    unit: str
    photons: np.ndarray | float | None = None
    support: np.ndarray | None = None
    read_noise: float = 0.0
    floor: float | np.ndarray = 0.0

    def __post_init__(self):
        frames = np.asarray(self.frames)
        if frames.ndim < 2 or frames.shape[-1] != frames.shape[-2]:
            raise ValueError(f"frames: expected (..., N, N) detector frames, got shape {frames.shape}")
        if not np.issubdtype(frames.dtype, np.number) or not np.all(np.isfinite(frames)):
            raise ValueError("frames: must be finite numbers")
        if self.unit not in UNITS:
            raise ValueError(f"unit: unknown frame unit {self.unit!r}; choose from {UNITS}")
        n = frames.shape[-1]
        support = self.support
        if support is not None:
            support = np.asarray(support, bool)
            if support.shape != (n, n):
                raise ValueError(f"support: expected shape ({n}, {n}), got {support.shape}")
            if not support.any():
                raise ValueError("support: measures no pixel")
            if self.unit == "relative":
                raise ValueError("unit: frames on a detector support must be 'model' or 'photoelectrons' "
                                 "(a relative frame's scale is unknown off the support)")
        lead = frames.shape[:-2]
        if self.photons is None:
            if self.unit != "photoelectrons" or support is not None:
                where = "on a detector support" if support is not None else f"in unit {self.unit!r}"
                raise ValueError(f"photons: frames {where} do not give their flux; give photons per frame "
                                 f"(numpy.inf for a noiseless frame)")
            photons = frames.sum(axis=(-2, -1), dtype=np.float64)
        else:
            try:
                photons = np.broadcast_to(np.asarray(self.photons, np.float64), lead)
            except ValueError:
                raise ValueError(f"photons: expected one flux per frame, shape {lead}, "
                                 f"got {np.shape(self.photons)}") from None
        if not np.all(photons > 0) or np.any(np.isnan(photons)):
            raise ValueError("photons: must be > 0 photo-electrons per frame (numpy.inf: noiseless)")
        if not (np.isfinite(self.read_noise) and self.read_noise >= 0):
            raise ValueError(f"read_noise: must be >= 0 e- rms per pixel, got {self.read_noise}")
        floor = np.atleast_2d(np.asarray(self.floor, np.float64))
        if floor.shape == (1, 1):
            floor = np.array([[0.0, floor[0, 0]]])
        if (floor.ndim != 2 or floor.shape[1] != 2 or not np.all(np.isfinite(floor)) or np.any(floor < 0)
                or np.any(np.diff(floor[:, 0]) <= 0)):
            raise ValueError(f"floor: must be >= 0 (a relative image residual), or (rms, floor) pairs of "
                             f"increasing rms, got {self.floor}")
        lit = frames if support is None else frames * support
        if np.any(lit.sum(axis=(-2, -1)) <= 0):
            raise ValueError("frames: a frame has no positive pixel" + (" on the support" if support is not None
                                                                        else ""))
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "support", support)
        object.__setattr__(self, "photons", np.array(photons, np.float64))
        object.__setattr__(self, "read_noise", float(self.read_noise))
        floor.flags.writeable = False
        object.__setattr__(self, "floor", floor if floor.shape[0] > 1 else float(floor[0, 1]))

    # -- constructors -----------------------------------------------------------------------
    @classmethod
    def noiseless(cls, frames, unit: str = "relative", support=None, floor=0.0) -> "Measurement":
        """Frames without noise (``photons = inf``)."""
        return cls(frames, unit, photons=np.inf, support=support, floor=floor)

    @classmethod
    def counts(cls, frames, photons=None, support=None, read_noise: float = 0.0, floor=0.0):
        """Frames in photo-electrons."""
        return cls(frames, "photoelectrons", photons=photons, support=support, read_noise=read_noise, floor=floor)

    def floor_at(self, rms) -> np.ndarray:
        """The model's floor for phases of ``rms`` [rad]: the calibrated curve interpolated (see ``floor``)."""
        if np.ndim(self.floor) == 0:
            return np.full(np.shape(rms), float(self.floor))
        return np.interp(rms, self.floor[:, 0], self.floor[:, 1])

    # -- views ----------------------------------------------------------------------------------
    @property
    def lead(self) -> tuple:
        """The frames' leading shape."""
        return self.frames.shape[:-2]

    @property
    def noiseless_frames(self) -> bool:
        """Whether every frame is noiseless (infinite flux)."""
        return bool(np.all(np.isinf(self.photons)))

    def flat(self) -> "Measurement":
        """The same measurement with its frames as one leading axis (B, N, N)."""
        n = self.frames.shape[-1]
        return Measurement(self.frames.reshape((-1, n, n)), self.unit, self.photons.reshape(-1), self.support,
                           self.read_noise, self.floor)

    def frame(self, i) -> "Measurement":
        """Frame ``i`` (a flat measurement's) as a measurement of one frame."""
        return Measurement(self.frames[i], self.unit, self.photons[i], self.support, self.read_noise, self.floor)

    def gain(self, energy: float) -> np.ndarray:
        """Photo-electrons per model intensity unit, per frame (``inf`` where noiseless)."""
        return self.photons / float(energy)

    def on_model(self, energy: float) -> np.ndarray:
        """The frames on the model's intensity scale (float64): what the model's image of the true phase is."""
        f = np.asarray(self.frames, np.float64)
        if self.unit == "model":
            return f
        if self.unit == "relative":
            return f * (float(energy) / f.sum(axis=(-2, -1), keepdims=True))
        k = self.gain(energy)
        noiseless = np.isinf(k)
        if np.any(noiseless):
            # A noiseless count has no scale of its own: the frames' sums stand for the plane's flux.
            k = np.where(noiseless, f.sum(axis=(-2, -1)) / float(energy), k)
        return f / k[..., None, None]

    def for_gs(self, energy: float) -> np.ndarray:
        """GS's input: without a support the frames as they are (GS scales each to the pupil energy itself);
        with one, on the model's scale (GS takes the model's own field off the support)."""
        return self.frames if self.support is None else self.on_model(energy)

    def variance(self, model_intensity: np.ndarray, energy: float, frame: int) -> np.ndarray:
        """The noise variance [model units**2] of each pixel of frame ``frame`` (of a flat measurement) whose
        expected image is ``model_intensity`` (model units)."""
        return pixel_variance(model_intensity, float(self.gain(energy)[frame]), self.read_noise)


def pixel_variance(intensity: np.ndarray, gain: float, read_noise: float = 0.0) -> np.ndarray:
    """Poisson plus read-noise variance [model units**2] of pixels of expected ``intensity`` (model units) at
    ``gain`` photo-electrons per model unit (``inf``: noiseless, 0)."""
    if np.isinf(gain):
        return np.zeros(np.shape(intensity))
    return np.clip(intensity, 0, None) / gain + (read_noise / gain) ** 2


def as_measurement(frames_or_measurement, what: str = "measurement") -> Measurement:
    """A :class:`Measurement` as given; refuse anything else in one line naming ``what``."""
    if isinstance(frames_or_measurement, Measurement):
        return frames_or_measurement
    raise ValueError(f"{what}: expected a pipeline.reconstruct.measurement.Measurement (frames with their unit "
                     f"and flux), got {type(frames_or_measurement).__name__}")


__all__ = ["Measurement", "UNITS", "as_measurement", "pixel_variance"]
