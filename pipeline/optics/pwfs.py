"""Pyramid wavefront sensor models: the FFT nPWFS, its high-resolution binned
simulation, and the modulated PWFS.

The nPWFS is the Fourier-filtering model of :mod:`pipeline.optics.sensor`
with the pyramid's mask ``m = exp(i Delta)``. The detector is the ``(n_fft, n_fft)`` grid, one
pixel per pupil pixel, so the four pupil images have ``n_pupil`` pixels
across. Every sensor here has ``image(phase) -> (..., n_det, n_det)``.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.kernels import kernels
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image, circular_pupil
from pipeline.optics.sensor import FourierFilterModel, intensity  # noqa: F401 (re-exported)


#: The pyramid's FFT model is the generic Fourier-filtering model with the pyramid's mask.
PyramidModel = FourierFilterModel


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
        self._flat = None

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
        k = kernels()
        # One frame at a time through all the points: its few MB stay in cache, and no temporary is allocated
        # per point.
        # Masks too large to keep are made once per point instead, for every frame.
        pairs = ([(b, i) for b in range(flat.shape[0]) for i in range(self.n_points)] if self._masks is not None
                 else [(b, i) for i in range(self.n_points) for b in range(flat.shape[0])])
        mask = None
        for b, point in pairs:
            if self._masks is not None:
                mask = self._masks[point]
            elif b == 0:
                mask = self._mask(self.angles[point])
            np.multiply(flat[b], mask, out=buf)
            k.add_intensity(out[b], m.fft.inverse(buf, out=buf))
        out /= self.n_points
        return out.reshape(focal.shape)

    def image_derivative(self, direction: np.ndarray) -> np.ndarray:
        """``d image(eps * direction) / d eps`` at a flat wavefront, shape (..., n_fft, n_fft) [per rad].

        The mean over the points of ``2 Re(conj(E0_k) dE_k)`` (see
        :meth:`FourierFilterModel.image_derivative`): one inverse FFT per point
        and direction where a push-pull takes two. The points' flat fields are
        kept while the masks are; otherwise each is made again per direction.
        """
        m = self.model
        df = m.focal_derivative(direction)
        flat = df.reshape((-1, m.n_fft, m.n_fft))
        out = np.zeros(flat.shape, dtype=m.real_dtype)
        buf = np.empty(flat.shape[1:], dtype=m.dtype)
        k = kernels()
        for point in range(self.n_points):
            mask, e0 = self._flat_field(point)
            for b in range(flat.shape[0]):
                np.multiply(flat[b], mask, out=buf)
                k.add_cross(out[b], e0, m.fft.inverse(buf, out=buf))
        out /= self.n_points
        return out.reshape(df.shape)

    def _flat_field(self, point: int) -> tuple[np.ndarray, np.ndarray]:
        """(mask, flat wavefront's detector field) of modulation point ``point``."""
        if self._masks is None:
            mask = self._mask(self.angles[point])
            return mask, self.model.fft.inverse(self.model.flat_focal_field() * mask)
        if self._flat is None:
            f0 = self.model.flat_focal_field()
            self._flat = [self.model.fft.inverse(f0 * mk) for mk in self._masks]
        return self._masks[point], self._flat[point]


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

    def image_derivative(self, direction: np.ndarray) -> np.ndarray:
        """The fine sensor's :meth:`~FourierFilterModel.image_derivative`, binned [per rad]."""
        return bin_image(self.sensor.image_derivative(direction), self.factor)

    def image_jvp(self, directions: np.ndarray, phase: np.ndarray | None = None) -> np.ndarray:
        """The fine sensor's :meth:`~FourierFilterModel.image_jvp` (fine-grid phase and directions), binned
        [per rad]."""
        return bin_image(self.sensor.image_jvp(directions, phase), self.factor)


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
