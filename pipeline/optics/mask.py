"""Focal-plane phase masks of Fourier-filtering sensors: pyramids, the double rooftop and the Zernike dot.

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

:class:`FacetedPyramid` is a pyramid of any number of faces (the 3-sided one,
``system.mask.kind=pyramid3``), each face the sector where its tilt wins.
:class:`ZernikeDot` is the Zernike WFS's phase dot (``zernike``): of fixed
physical size and depth, it is the one mask here that changes with the
wavelength in ``lambda/D`` units (:meth:`ZernikeDot.at_wavelength`).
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

    def at_wavelength(self, ratio: float) -> "FocalMask":
        """The mask at ``ratio`` times the reference wavelength: the same, in lambda/D (no dispersion)."""
        return self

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
        f = np.fft.fftfreq(n, d=1.0 / n) / q             # focal_coordinates' axis
        # x along the rows, y down the columns: each weight is computed once per column or row and
        # broadcast (the same arithmetic per pixel as on full grids, at a fraction of the passes).
        x, y = (f - offset[0])[None, :], (f - offset[1])[:, None]
        half = 0.5 / q                                   # half a pixel, lambda/D
        wx = np.clip((x + half) / (2 * half), 0, 1)      # fraction of the pixel at x > 0
        wy = np.clip((y + half) / (2 * half), 0, 1)
        delta = np.zeros((n, n))
        for (tx, ty), (sx, sy) in zip(self.tilts, QUADRANT_SIGNS):
            w = (wx if sx > 0 else 1 - wx) * (wy if sy > 0 else 1 - wy)
            delta += w * (tx * x + ty * y)
        return np.exp(-2j * np.pi * delta).astype(dtype)


def separable_factors(field: np.ndarray, rtol: float | None = None):
    """``(m_y, m_x)`` with ``field == m_y[:, None] * m_x[None, :]`` to ``rtol`` of its largest modulus, or None.

    A mask whose field is one outer product (the nominal 4-sided pyramid, with or without an apex offset: its
    phase is a function of ``fx`` plus one of ``fy``, ridge pixels included) filters a field by two 1-D
    filters, one along each axis. The factors are the row and column through the largest element (exactly
    the field's where it is rank 1); ``rtol`` defaults to 64 roundings of the field's precision, and at least
    1e-12 (each element is one exponential of a phase of up to some hundred radians, the factors' product two).
    """
    f = np.asarray(field)
    if f.ndim != 2 or not np.iscomplexobj(f):
        return None
    if rtol is None:
        rtol = max(64 * np.finfo(f.real.dtype).eps, 1e-12)
    i, j = np.unravel_index(int(np.argmax(np.abs(f))), f.shape)
    top = f[i, j]
    if top == 0:
        return None
    m_y, m_x = f[:, j].copy(), (f[i, :] / top).astype(f.dtype)
    if np.max(np.abs(f - m_y[:, None] * m_x[None, :])) > rtol * abs(top):
        return None
    return m_y, m_x


def focal_coordinates(n: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Focal coordinates (lambda/D) of an ``(n, n)`` FFT grid in FFT order.

    ``q`` is the number of pixels per lambda/D (``n / q`` pixels across the
    pupil that was zero-padded to ``n``).
    """
    f = np.fft.fftfreq(n, d=1.0 / n) / q
    return np.meshgrid(f, f)


def disk_share(dx: np.ndarray, dy: np.ndarray, radius: float, per_unit: float,
               subsamples: int | None = None) -> np.ndarray:
    """Share of each square cell (side ``1 / per_unit``, centred ``(dx, dy)`` from the disk's centre) inside a
    disk.

    Cells the rim can reach get ``subsamples`` squared sub-samples (default :data:`DOT_SUBSAMPLES`), each
    covered by the share a straight edge through it would cover: the share moves continuously (piecewise
    linearly) with the radius and the centre, as a least-squares fit needs; the other cells are 0 or 1. All
    lengths in one unit (lambda/D).
    """
    dx, dy = np.broadcast_arrays(np.asarray(dx, float), np.asarray(dy, float))
    r = np.hypot(dx, dy)
    out = (r <= radius).astype(float)
    edge = np.abs(r - radius) <= 0.75 / per_unit    # half a cell's diagonal, and a margin
    k = DOT_SUBSAMPLES if subsamples is None else int(subsamples)
    sub = ((np.arange(k) + 0.5) / k - 0.5) / per_unit
    sx, sy = np.meshgrid(sub, sub)
    ex, ey = dx[edge], dy[edge]
    dist = np.hypot(ex[:, None] + sx.ravel(), ey[:, None] + sy.ravel())
    out[edge] = np.clip((radius - dist) * (k * per_unit) + 0.5, 0, 1).mean(axis=1)
    return out


def _fraction_positive(m: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """``P(m + A + B > 0)`` for ``A ~ U[-alpha, alpha]``, ``B ~ U[-beta, beta]``: the share of a pixel on the
    positive side of a line, ``m`` the line's function at the pixel centre and ``alpha, beta`` its spread
    over the pixel's half-widths (the CDF of a sum of two uniforms is piecewise quadratic)."""
    alpha, beta = max(alpha, beta), min(alpha, beta)
    s = -np.asarray(m, dtype=float)                      # P(A + B > s) = 1 - F(s)
    if beta <= 1e-12 * max(alpha, 1e-300):
        cdf = np.clip((s + alpha) / (2 * alpha), 0, 1) if alpha > 0 else (s >= 0).astype(float)
        return 1 - cdf
    low, mid_hi, top = -alpha + beta, alpha - beta, alpha + beta
    cdf = np.where(s <= -top, 0.0,
                   np.where(s <= low, (s + top) ** 2 / (8 * alpha * beta),
                            np.where(s <= mid_hi, (s + alpha) / (2 * alpha),
                                     np.where(s < top, 1 - (top - s) ** 2 / (8 * alpha * beta), 1.0))))
    return 1 - cdf


@dataclass(frozen=True)
class FacetedPyramid:
    """A pyramid of ``k`` plane faces around its apex: ``Delta(f) = -2 pi max_k (t_k . f)``.

    Face ``k`` is the sector of the focal plane where its tilt ``t_k`` (pupil
    diameters: its pupil image's displacement) wins, which for tilts of equal
    length spread evenly in angle is the ``360/k``-degree sector centred on
    ``t_k``; the four-sided :class:`FocalMask` is the case ``k = 4``. The
    3-sided pyramid (Schatz et al. 2021) is :meth:`three_sided`.

    Parameters
    ----------
    tilts : array_like, shape (k, 2)
        Per face, the (x, y) displacement of its pupil image, pupil diameters.
    """

    tilts: tuple

    def __post_init__(self):
        t = np.asarray(self.tilts, dtype=float)
        if t.ndim != 2 or t.shape[1] != 2 or t.shape[0] < 2 or not np.all(np.isfinite(t)):
            raise ValueError(f"tilts: expected >= 2 finite (x, y) pairs, got {np.asarray(self.tilts).tolist()}")
        object.__setattr__(self, "tilts", tuple(map(tuple, t.tolist())))

    @classmethod
    def three_sided(cls, separation: float) -> "FacetedPyramid":
        """Three faces at 120 degrees, with the face slope of the four-sided pyramid of the same ``separation``.

        The same glass angle deviates each beam by the same amount, so the three
        pupil images lie on the circle of radius ``separation / sqrt(2)``
        (pupil diameters) on which the four-sided pyramid's lie, at 90, 210
        and 330 degrees (the first one up, +y); adjacent centres are
        ``separation * sqrt(3/2)`` apart.
        """
        if not separation > 0:
            raise ValueError(f"separation: must be > 0, got {separation}")
        angles = np.deg2rad([90.0, 210.0, 330.0])
        r = separation / np.sqrt(2)
        return cls(np.stack([r * np.cos(angles), r * np.sin(angles)], axis=1))

    def phase(self, fx: np.ndarray, fy: np.ndarray, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Mask phase ``Delta`` (radians) at focal coordinates (lambda/D), apex at ``offset``."""
        t = np.asarray(self.tilts)
        x = np.asarray(fx, dtype=float) - offset[0]
        y = np.asarray(fy, dtype=float) - offset[1]
        return -2 * np.pi * np.max(t[:, 0].reshape((-1,) + (1,) * x.ndim) * x
                                   + t[:, 1].reshape((-1,) + (1,) * y.ndim) * y, axis=0)

    def field(self, n: int, q: float, offset: tuple[float, float] = (0.0, 0.0),
              dtype=np.complex64) -> np.ndarray:
        """``exp(i Delta)`` on an ``(n, n)`` FFT grid of ``q`` pixels per lambda/D (zero frequency at [0, 0]).

        As :meth:`FocalMask.field` does, a pixel that a ridge crosses takes the
        mean of its faces' phases at the pixel's centre, weighted by the share
        of the pixel each face covers, so the field keeps unit modulus (energy
        is conserved, ``conj(m)`` inverts it) and moves continuously with the
        apex. The share of face ``k`` is the product over the other faces of
        the (exact) fraction of the pixel on ``k``'s side of their dividing
        line, normalised: exact for a pixel one ridge crosses, continuous at
        the apex.
        """
        fx, fy = focal_coordinates(n, q)
        x, y = fx - offset[0], fy - offset[1]
        t = np.asarray(self.tilts)
        half = 0.5 / q
        share = np.ones((len(t),) + x.shape)
        for k in range(len(t)):
            for j in range(len(t)):
                if j != k:
                    a, b = t[k] - t[j]
                    share[k] *= _fraction_positive(a * x + b * y, abs(a) * half, abs(b) * half)
        share /= share.sum(axis=0)
        delta = np.einsum("k...,k...->...", share, t[:, 0, None, None] * x + t[:, 1, None, None] * y)
        return np.exp(-2j * np.pi * delta).astype(dtype)

    def at_wavelength(self, ratio: float) -> "FacetedPyramid":
        """The mask at ``ratio`` times the reference wavelength: the same, in lambda/D (no dispersion)."""
        return self


#: Sub-pixel samples per focal pixel and axis of an area-sampled dot's rim (:attr:`ZernikeDot.rim`).
DOT_SUBSAMPLES = 16


@dataclass(frozen=True)
class ZernikeDot:
    """The Zernike WFS's focal phase dot: ``exp(i theta)`` inside a disk of ``diameter`` lambda/D, 1 outside.

    With ``Psi_d = IFFT(FFT(Psi_p) m)`` the detector field is the pupil field
    plus ``(exp(i theta) - 1)`` times the reference wave (the pupil field
    low-passed by the dot), one pupil image on the optical axis (N'Diaye et
    al. 2013; ZELDA: theta = pi/2, diameter 1.06 lambda/D).

    Parameters
    ----------
    theta : float
        Phase delay of the dot at the reference wavelength, radians, in (0, 2 pi).
    diameter : float
        Dot diameter at the reference wavelength, lambda/D (> 0).
    rim : {"binary", "area"}
        How a focal pixel the dot's rim crosses transmits. ``"binary"``: as its
        centre (a phase mask: unit modulus). ``"area"``: the pixel's mean
        transmission ``1 + (exp(i theta) - 1) a``, ``a`` the share of the pixel
        inside the dot (what a finely sampled dot gives once its field is
        summed over the coarse pixel): the low-pass filter of the reference
        wave then has the dot's true area and moves continuously with the
        dot's diameter and centre (a bench fit needs that), at the cost of a
        mask that is not unitary on the rim's pixels.
    """

    theta: float = np.pi / 2
    diameter: float = 1.06
    rim: str = "binary"

    def __post_init__(self):
        if not (np.isfinite(self.theta) and 0 < self.theta < 2 * np.pi):
            raise ValueError(f"theta: must be in (0, 2 pi) rad, got {self.theta}")
        if not (np.isfinite(self.diameter) and self.diameter > 0):
            raise ValueError(f"dot_diameter: must be > 0 lambda/D, got {self.diameter}")
        if self.rim not in ("binary", "area"):
            raise ValueError(f"rim: must be 'binary' or 'area', got {self.rim!r}")

    def inside(self, fx: np.ndarray, fy: np.ndarray) -> np.ndarray:
        """1.0 inside the dot (centred on the origin), 0.0 outside; focal coordinates in lambda/D."""
        return (np.hypot(fx, fy) <= self.diameter / 2).astype(float)

    def area(self, n: int, q: float, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Share of each pixel of an ``(n, n)`` FFT-order grid (``q`` px per lambda/D) inside the dot at ``offset``.

        :data:`DOT_SUBSAMPLES` squared sub-samples per pixel the rim can reach (others are 0 or 1), each
        covered by the share a straight edge through it would cover.
        """
        fx, fy = focal_coordinates(n, q)
        return disk_share(fx - offset[0], fy - offset[1], self.diameter / 2, q)

    def field(self, n: int, q: float, offset: tuple[float, float] = (0.0, 0.0),
              dtype=np.complex64) -> np.ndarray:
        """The dot on an ``(n, n)`` FFT grid of ``q`` pixels per lambda/D, centred on ``offset`` (lambda/D).

        ``rim="binary"``: a pixel is in the dot when its centre is (the dot is
        13 pixels at q = 4, for an area of 14.1): a pixel the rim crosses cannot
        take a mean of the two transmissions and keep unit modulus, and a mean
        phase (as the pyramid's ridges take) turns the reference wave off the
        ``exp(i theta) - 1`` direction: against HCIpy's finely sampled dot, the
        flat image then differs by 22 % at q = 4, the binary dot's by 1.2 %
        (tests/optics/test_zernike_wfs.py). ``rim="area"``: the mean
        transmission (see the class). Raises ``ValueError`` for a dot wider
        than the grid's field of view ``n / q`` lambda/D.
        """
        if self.diameter >= n / q:
            raise ValueError(f"dot_diameter: {self.diameter} lambda/D does not fit in the model's focal field "
                             f"({n / q:g} lambda/D across)")
        if self.rim == "area":
            return (1 + (np.exp(1j * self.theta) - 1) * self.area(n, q, offset)).astype(dtype)
        fx, fy = focal_coordinates(n, q)
        return np.exp(1j * self.theta * self.inside(fx - offset[0], fy - offset[1])).astype(dtype)

    def at_wavelength(self, ratio: float) -> "ZernikeDot":
        """The dot at ``ratio`` times the reference wavelength: a fixed physical depth and size.

        Its phase is ``theta / ratio`` (the glass's dispersion neglected) and its
        diameter ``diameter / ratio`` in that wavelength's lambda/D.
        """
        return ZernikeDot(self.theta / ratio, self.diameter / ratio, self.rim)


def pyramid_of_tilts(tilts):
    """The pyramid of these tilts (pupil diameters, one row per face): four faces by quadrant
    (:class:`FocalMask`), any other number by sector (:class:`FacetedPyramid`)."""
    tilts = np.asarray(tilts, float)
    return FocalMask(tilts) if len(tilts) == 4 else FacetedPyramid(tilts)


def _pyramid(spec) -> FocalMask:
    return FocalMask.pyramid(float(spec["separation"]))


def _pyramid3(spec) -> FacetedPyramid:
    return FacetedPyramid.three_sided(float(spec["separation"]))


def _zernike(spec) -> ZernikeDot:
    # the area rim: the model propagates the dot's disk by matrix Fourier transforms (pipeline.optics.dot_filter)
    return ZernikeDot(float(spec["theta"]), float(spec["dot_diameter"]), rim="area")


#: ``system.mask.kind`` -> a builder of the mask from the ``system.mask`` config (a mapping).
#: A new Fourier-filtering sensor is one :class:`pipeline.optics.sensor.Mask` class and one entry here.
MASKS = {"pyramid": _pyramid, "pyramid3": _pyramid3, "zernike": _zernike}
#: The ``system.mask`` keys each kind reads (what identifies its matrices in the cache).
MASK_KEYS = {"pyramid": ("separation",), "pyramid3": ("separation",), "zernike": ("theta", "dot_diameter")}


def mask_payload(spec) -> dict:
    """The part of ``spec`` (``system.mask``) that determines the mask: its kind and the keys it reads."""
    kind = spec.get("kind")
    out = {"kind": kind, **{k: spec[k] for k in MASK_KEYS.get(kind, ()) if k in spec}}
    if kind == "zernike":       # the dot's propagation (matrices built with the pixelated dot keep their old key)
        out["dot"] = "area rim by matrix Fourier transforms"
    return out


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
