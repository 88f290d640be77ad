"""Pyramid wavefront sensor models: the FFT nPWFS, its high-resolution binned
simulation, and the modulated PWFS.

The nPWFS propagates the pupil field ``Psi_p = A exp(+i phi)``, zero padded
to ``n_fft = q * n_pupil``, to the detector::

    Psi_d = IFFT(FFT(Psi_p) * m),        m = exp(i Delta)    (focal mask)

and back with ``conj(m)``. The detector is the ``(n_fft, n_fft)`` grid, one
pixel per pupil pixel, so the four pupil images have ``n_pupil`` pixels
across. Every sensor here has ``image(phase) -> (..., n_det, n_det)``.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.fft import FFT2, resolve_backend
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image, circular_pupil, pad


def _check_phase(phase: np.ndarray, n_pupil: int, name: str = "phase") -> np.ndarray:
    phase = np.asarray(phase)
    if phase.ndim < 2 or phase.shape[-2:] != (n_pupil, n_pupil):
        raise ValueError(f"{name}: expected shape (..., {n_pupil}, {n_pupil}), got {phase.shape}")
    if not np.all(np.isfinite(phase)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return phase


def intensity(field: np.ndarray, dtype) -> np.ndarray:
    """``|field|**2`` in ``dtype``, a frame at a time (one frame's arrays stay in cache)."""
    flat = field.reshape((-1,) + field.shape[-2:])
    out = np.empty(flat.shape, dtype)
    for b in range(flat.shape[0]):
        np.multiply(flat[b].real, flat[b].real, out=out[b])
        out[b] += flat[b].imag ** 2
    return out.reshape(field.shape)


class PyramidModel:
    """Non-modulated pyramid WFS, propagated with FFTs.

    Parameters
    ----------
    pupil : ndarray, shape (P, P)
        Pupil amplitude (transmission), ``P`` pixels across.
    mask : FocalMask
        Focal-plane phase mask.
    q : float
        Focal sampling in pixels per lambda/D (q = 4 is Shannon 2); the FFT
        size is ``n_fft = round(q * P)`` unless ``n_fft`` is given.
    n_fft : int, optional
        Explicit FFT size (e.g. a fast length >= q * P); the effective
        sampling is then ``n_fft / P`` (see :attr:`q`).
    dtype : {numpy.complex64, numpy.complex128}
        Precision of fields.
    fft_backend, threads
        See :class:`pipeline.fft.FFT2`; ``fft_backend`` may also be a plan
        ``{n_fft: backend}`` (:func:`pipeline.fft.resolve_backend`).
    apex_offset : (float, float)
        Position (x, y) of the mask's apex relative to the optical axis, in
        lambda/D of this model's grid (``q`` pixels per lambda/D): a PSF that
        lands ``c`` off the apex is an apex at ``-c``. Bench calibration fits it.
    """

    def __init__(self, pupil: np.ndarray, mask: FocalMask, q: float = 4.0, n_fft: int | None = None,
                 dtype=np.complex64, fft_backend="auto", threads: int = 1,
                 apex_offset: tuple[float, float] = (0.0, 0.0)):
        pupil = np.asarray(pupil, dtype=float)
        if pupil.ndim != 2 or pupil.shape[0] != pupil.shape[1] or pupil.shape[0] < 2:
            raise ValueError(f"pupil: expected a square 2-D array, got shape {pupil.shape}")
        if not np.all(np.isfinite(pupil)) or pupil.min() < 0 or pupil.max() <= 0:
            raise ValueError("pupil: amplitudes must be finite, >= 0 and not all zero")
        if not isinstance(mask, FocalMask):
            raise ValueError(f"mask: expected a FocalMask, got {type(mask).__name__}")
        if not q >= 2:
            raise ValueError(f"q: focal sampling must be >= 2 pixels per lambda/D (Nyquist), got {q}")
        if np.dtype(dtype) not in (np.complex64, np.complex128):
            raise ValueError(f"dtype: must be complex64 or complex128, got {dtype}")
        apex_offset = tuple(float(v) for v in apex_offset)
        if len(apex_offset) != 2 or not np.all(np.isfinite(apex_offset)):
            raise ValueError(f"apex_offset: expected a finite (x, y) pair, got {apex_offset}")
        p = pupil.shape[0]
        if n_fft is None:
            n_fft = int(round(q * p))
        if int(n_fft) != n_fft or n_fft < 2 * p:
            raise ValueError(f"n_fft: must be an integer >= 2 * n_pupil = {2 * p}, got {n_fft}")
        self.n_pupil = p
        self.n_fft = int(n_fft)
        self.q = self.n_fft / p
        self.dtype = np.dtype(dtype)
        self.real_dtype = np.float32 if self.dtype == np.complex64 else np.float64
        self.pupil = pupil
        self.mask = mask
        self.offset = (self.n_fft - p) // 2
        self.apex_offset = apex_offset
        self.mask_field = mask.field(self.n_fft, self.q, offset=apex_offset, dtype=self.dtype)
        self.fft = FFT2(resolve_backend(fft_backend, self.n_fft), threads)

    # -- planes ---------------------------------------------------------------
    def pupil_field(self, phase: np.ndarray, amplitude: np.ndarray | None = None) -> np.ndarray:
        """Padded pupil field ``A exp(i phase)``, shape (..., n_fft, n_fft)."""
        phase = _check_phase(phase, self.n_pupil)
        a = self.pupil if amplitude is None else amplitude
        return pad((a * np.exp(1j * phase)).astype(self.dtype), self.n_fft)

    def focal_field(self, phase: np.ndarray) -> np.ndarray:
        """Field at the pyramid apex (FFT order, orthonormal), before the mask."""
        phase = _check_phase(phase, self.n_pupil)
        # A exp(i phase) as cos and sin in the field's precision: 7x faster than a complex128 exp.
        rd = self.real_dtype
        box = np.empty(phase.shape, self.dtype)
        np.cos(phase, out=box.real, dtype=rd)
        np.sin(phase, out=box.imag, dtype=rd)
        box *= self.pupil.astype(rd)
        n, lead = self.n_fft, box.shape[:-2]
        # Only the pupil's rows are non-zero: the pruned transform does (n + p) / 2n of the work.
        return self.fft.forward_padded(box, n, out=np.empty(lead + (n, n), self.dtype),
                                       rows=np.empty(lead + (self.n_pupil, n), self.dtype))

    def propagate(self, pupil_field: np.ndarray) -> np.ndarray:
        """Detector field from a padded pupil field (pupil -> mask -> detector)."""
        f = self.fft.forward(pupil_field)
        f *= self.mask_field
        return self.fft.inverse(f, out=f)

    def backpropagate(self, detector_field: np.ndarray) -> np.ndarray:
        """Padded pupil field from a detector field, through ``conj(m)``."""
        f = self.fft.forward(detector_field)
        f *= np.conj(self.mask_field)
        return self.fft.inverse(f, out=f)

    # -- measurements ---------------------------------------------------------
    def detector_field(self, phase: np.ndarray) -> np.ndarray:
        """Detector field for a pupil phase (radians), shape (..., n_fft, n_fft)."""
        f = self.focal_field(phase)
        f *= self.mask_field
        return self.fft.inverse(f, out=f)

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Detector intensity, shape (..., n_fft, n_fft); sums to ``sum(pupil**2)``."""
        return intensity(self.detector_field(phase), self.real_dtype)

    def psf(self, phase: np.ndarray) -> np.ndarray:
        """PSF at the apex on the model's focal grid, centred (zero frequency at n_fft//2)."""
        f = self.focal_field(phase)
        return np.fft.fftshift((f.real**2 + f.imag**2).astype(self.real_dtype), axes=(-2, -1))

    @property
    def n_det(self) -> int:
        """Detector pixels across."""
        return self.n_fft

    @property
    def pupil_energy(self) -> float:
        """``sum(pupil**2)``: what an orthonormal propagation keeps on the detector."""
        return float(np.sum(self.pupil**2))


class ModulatedPyramid:
    """Pyramid WFS with circular modulation: an incoherent mean over PSF positions.

    Moving the PSF by ``c`` on the pyramid is moving the apex by ``-c``, so each
    modulation point costs one inverse FFT with a shifted mask (the pupil
    field's forward FFT is shared).

    Parameters
    ----------
    model : PyramidModel
        The sensor (its pupil, mask, sampling and precision are used).
    radius : float
        Modulation radius in lambda/D (paper: 3).
    n_points : int, optional
        Points on the circle; default :func:`default_modulation_points`.
    """

    def __init__(self, model: PyramidModel, radius: float, n_points: int | None = None):
        if not radius >= 0:
            raise ValueError(f"radius: must be >= 0, got {radius}")
        if n_points is None:
            n_points = default_modulation_points(radius, model.q)
        if int(n_points) != n_points or n_points < 1:
            raise ValueError(f"n_points: must be an integer >= 1, got {n_points}")
        self.model = model
        self.radius = float(radius)
        self.n_points = int(n_points)
        self.angles = 2 * np.pi * np.arange(self.n_points) / self.n_points
        self.n_pupil = model.n_pupil
        self.pupil = model.pupil
        # Cache the shifted masks only while small (a few hundred MB at most).
        size = self.n_points * model.n_fft**2 * model.dtype.itemsize
        self._masks = [self._mask(a) for a in self.angles] if size <= 4e8 else None

    def _mask(self, angle: float) -> np.ndarray:
        # Rounded so that quarter turns give exact zeros (a ridge then runs through pixel centres).
        off = (round(-self.radius * math.cos(angle), 12), round(-self.radius * math.sin(angle), 12))
        m = self.model
        return m.mask.field(m.n_fft, m.q, offset=(off[0] + m.apex_offset[0], off[1] + m.apex_offset[1]),
                            dtype=m.dtype)

    @property
    def n_det(self) -> int:
        return self.model.n_det

    @property
    def pupil_energy(self) -> float:
        return self.model.pupil_energy

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Modulation-averaged detector intensity, shape (..., n_fft, n_fft)."""
        m = self.model
        focal = m.focal_field(phase)
        n = m.n_fft
        flat = focal.reshape((-1, n, n))
        out = np.zeros(flat.shape, dtype=m.real_dtype)
        buf = np.empty((n, n), dtype=m.dtype)
        sq = np.empty((2, n, n), dtype=m.real_dtype)
        # One frame at a time through all the points: its few MB stay in cache (2.3x faster
        # accumulation at 432^2 than whole batches), and no temporary is allocated per point.
        # Masks too large to keep are made once per point instead, for every frame.
        pairs = ([(b, k) for b in range(flat.shape[0]) for k in range(self.n_points)] if self._masks is not None
                 else [(b, k) for k in range(self.n_points) for b in range(flat.shape[0])])
        mask = None
        for b, k in pairs:
            if self._masks is not None:
                mask = self._masks[k]
            elif b == 0:
                mask = self._mask(self.angles[k])
            np.multiply(flat[b], mask, out=buf)
            e = m.fft.inverse(buf, out=buf)
            np.multiply(e.real, e.real, out=sq[0])
            np.multiply(e.imag, e.imag, out=sq[1])
            out[b] += sq[0]
            out[b] += sq[1]
        out /= self.n_points
        return out.reshape(focal.shape)


def default_modulation_points(radius: float, q: float) -> int:
    """Modulation points: about two per focal pixel along the circle, a multiple of 4.

    ``2 pi r q`` pixels lie on the circle (75 for r = 3, q = 4); two points per
    pixel (152) keep the interaction matrix within 1% of a twice-denser
    sampling (0.4% measured; one per pixel gave 1.4%; tests check it).
    """
    if radius == 0:
        return 1
    return 4 * max(2, math.ceil(2 * math.pi * radius * q / 2))


class BinnedSensor:
    """A sensor simulated ``factor`` times finer and binned to detector pixels.

    This is the paper's measurement simulator: a ``factor * P``-pixel pupil
    propagated with the same mask and focal sampling (so ``factor`` times the
    field of view), whose detector image is summed over ``factor x factor``
    blocks onto the ``P``-pixel model's detector.

    Parameters
    ----------
    sensor : PyramidModel or ModulatedPyramid
        The high-resolution sensor, ``factor * P`` pupil pixels across.
    factor : int
        The oversampling factor (paper: 4).
    """

    def __init__(self, sensor, factor: int):
        if int(factor) != factor or factor < 1:
            raise ValueError(f"factor: must be an integer >= 1, got {factor}")
        if sensor.n_det % factor or sensor.n_pupil % factor:
            raise ValueError(f"factor: {factor} does not divide the sensor's pupil and detector sizes")
        self.sensor = sensor
        self.factor = int(factor)
        self.n_pupil = sensor.n_pupil  # phases are given on the fine grid
        self.pupil = sensor.pupil

    @property
    def n_det(self) -> int:
        return self.sensor.n_det // self.factor

    @property
    def pupil_energy(self) -> float:
        return self.sensor.pupil_energy

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Binned detector intensity, shape (..., n_det, n_det), from a fine-grid phase."""
        return bin_image(self.sensor.image(phase), self.factor)


def seal_like_models(n_pupil: int = 106, q: float = 4.0, oversample: int = 4, separation: float = 1.2,
                     dtype=np.complex64, fft_backend: str = "auto", threads: int = 1):
    """The reconstruction model and its high-resolution measurement simulator.

    Returns
    -------
    model : PyramidModel
        ``n_pupil`` pixels across, binary circular pupil.
    simulator : BinnedSensor
        The same sensor ``oversample`` times finer, binned to the model's detector;
        it takes phases on the ``oversample * n_pupil`` grid.
    """
    mask = FocalMask.pyramid(separation)
    model = PyramidModel(circular_pupil(n_pupil), mask, q, dtype=dtype, fft_backend=fft_backend, threads=threads)
    fine = PyramidModel(circular_pupil(n_pupil * oversample), mask, q, dtype=dtype,
                        fft_backend=fft_backend, threads=threads)
    return model, BinnedSensor(fine, oversample)


__all__ = ["PyramidModel", "ModulatedPyramid", "BinnedSensor", "default_modulation_points",
           "seal_like_models"]
