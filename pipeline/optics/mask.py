"""Focal-plane phase masks of Fourier-filtering sensors: pyramid and double rooftop.

A mask is ``m = exp(i Delta)`` with ``Delta`` piecewise linear: one plane per
face, the four faces being the four quadrants of the focal plane. Face ``k``
carries a tilt vector ``t_k`` (pupil diameters), the displacement its beam
gives the pupil image on the detector::

    Delta(f) = -2 pi t_k . f       for f in quadrant k,  f in lambda/D

(with ``Psi_d = IFFT(FFT(Psi_p) m)``, a focal ramp ``exp(-2i pi t.f)`` moves
the pupil image by ``+t``; this is also the sign of HCIpy's glass pyramid).

Eight numbers describe any four-faced mask: the symmetric pyramid, a double
rooftop with different x and y separations, or tilts fitted on a bench. Since
``Delta`` is homogeneous of degree one in ``f``, the same tilts hold at every
wavelength when ``f`` is in units of that wavelength's ``lambda/D`` (no
dispersion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Face order, as in the bench recording format: the quadrant's sign of (x, y).
QUADRANTS = ("+x+y", "-x+y", "-x-y", "+x-y")
#: :data:`QUADRANTS` as (x, y) signs.
QUADRANT_SIGNS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)


def _step(z: np.ndarray) -> np.ndarray:
    """Heaviside step with H(0) = 1/2, so a ridge pixel takes the mean of its faces."""
    return np.where(z > 0, 1.0, np.where(z < 0, 0.0, 0.5))


@dataclass(frozen=True)
class FocalMask:
    """Four-faced piecewise-linear focal phase mask.

    Parameters
    ----------
    tilts : array_like, shape (4, 2)
        Per face, in the order of :data:`QUADRANTS`, the (x, y) displacement
        of that face's pupil image, in pupil diameters.
    """

    tilts: tuple

    def __post_init__(self):
        t = np.asarray(self.tilts, dtype=float)
        if t.shape != (4, 2) or not np.all(np.isfinite(t)):
            raise ValueError(f"tilts: expected 4 finite (x, y) pairs, got {np.asarray(self.tilts).tolist()}")
        object.__setattr__(self, "tilts", tuple(map(tuple, t.tolist())))

    @classmethod
    def pyramid(cls, separation: float) -> "FocalMask":
        """Symmetric four-sided pyramid.

        Parameters
        ----------
        separation : float
            Centre-to-centre distance of adjacent pupil images, in pupil
            diameters (> 1 for pupils that do not overlap).
        """
        if not separation > 0:
            raise ValueError(f"separation: must be > 0, got {separation}")
        return cls(QUADRANT_SIGNS * separation / 2)

    @classmethod
    def double_rooftop(cls, separation_x: float, separation_y: float | None = None) -> "FocalMask":
        """Two crossed roof prisms, ``Delta = a|f_x| + b|f_y|``.

        In phase this is a pyramid whose x and y separations may differ (the
        prisms' distinct apex angles); the gap between the two prisms is not
        modelled.
        """
        separation_y = separation_x if separation_y is None else separation_y
        if not (separation_x > 0 and separation_y > 0):
            raise ValueError("separation_x: separations must be > 0")
        return cls(QUADRANT_SIGNS * np.array([separation_x, separation_y]) / 2)

    def phase(self, fx: np.ndarray, fy: np.ndarray, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Mask phase ``Delta`` (radians) at focal coordinates (lambda/D).

        Parameters
        ----------
        fx, fy : ndarray
            Focal-plane coordinates in lambda/D (x = columns, y = rows).
        offset : (float, float)
            Position of the apex in lambda/D; a modulated sensor moves the
            PSF, which is the same as moving the apex the other way.
        """
        fx = np.asarray(fx, dtype=float) - offset[0]
        fy = np.asarray(fy, dtype=float) - offset[1]
        delta = np.zeros(np.broadcast(fx, fy).shape)
        for (tx, ty), (sx, sy) in zip(self.tilts, QUADRANT_SIGNS):
            delta += _step(sx * fx) * _step(sy * fy) * (tx * fx + ty * fy)
        return -2 * np.pi * delta

    def field(self, n: int, q: float, offset: tuple[float, float] = (0.0, 0.0),
              dtype=np.complex64) -> np.ndarray:
        """``exp(i Delta)`` on an ``(n, n)`` FFT grid of ``q`` pixels per lambda/D.

        The array is in FFT order (zero frequency at index 0), so the apex lies
        on the pixel where the PSF of a centred pupil peaks. A pixel that a
        ridge crosses takes the mean of its faces' phases weighted by the
        fraction of the pixel each covers (a ridge through its centre: the
        plain mean, as :meth:`phase` gives there), so the field stays of unit
        modulus (energy is conserved, ``conj(m)`` inverts it) and varies
        continuously with the apex ``offset`` and the tilts, as a
        least-squares fit of them needs.
        """
        fx, fy = focal_coordinates(n, q)
        x, y = fx - offset[0], fy - offset[1]
        half = 0.5 / q                                   # half a pixel, lambda/D
        wx = np.clip((x + half) / (2 * half), 0, 1)      # fraction of the pixel at x > 0
        wy = np.clip((y + half) / (2 * half), 0, 1)
        delta = np.zeros(x.shape)
        for (tx, ty), (sx, sy) in zip(self.tilts, QUADRANT_SIGNS):
            w = (wx if sx > 0 else 1 - wx) * (wy if sy > 0 else 1 - wy)
            delta += w * (tx * x + ty * y)
        return np.exp(-2j * np.pi * delta).astype(dtype)


def focal_coordinates(n: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Focal coordinates (lambda/D) of an ``(n, n)`` FFT grid in FFT order.

    ``q`` is the number of pixels per lambda/D (``n / q`` pixels across the
    pupil that was zero-padded to ``n``).
    """
    f = np.fft.fftfreq(n, d=1.0 / n) / q
    return np.meshgrid(f, f)


def _pyramid(spec) -> FocalMask:
    return FocalMask.pyramid(float(spec["separation"]))


#: ``system.mask.kind`` -> a builder of the mask from the ``system.mask`` config (a mapping).
#: A new Fourier-filtering sensor is one :class:`pipeline.optics.sensor.Mask` class and one entry here.
MASKS = {"pyramid": _pyramid}


def build_mask(spec):
    """The focal mask ``spec`` (the ``system.mask`` config: ``kind`` and its parameters) describes.

    Raises ``ValueError`` naming ``system.mask.<key>`` on an unknown kind or an impossible parameter.
    """
    kind = spec.get("kind")
    if kind not in MASKS:
        raise ValueError(f"system.mask.kind: unknown mask {kind!r}; choose from {sorted(MASKS)}")
    try:
        return MASKS[kind](spec)
    except KeyError as exc:
        raise ValueError(f"system.mask.{exc.args[0]}: missing, needed by the {kind!r} mask") from None
    except ValueError as exc:   # the mask's own message starts with its parameter's name
        key, _, why = str(exc).partition(":")
        raise ValueError(f"system.mask.{key.strip()}: {why.strip()}") from None
