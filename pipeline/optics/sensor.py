"""What every Fourier-filtering sensor is: the :class:`Mask` and :class:`Sensor` protocols, and the FFT model.

A Fourier-filtering wavefront sensor (the pyramid, the Zernike WFS, ...)
propagates the pupil field ``Psi_p = A exp(+i phi)``, zero padded to
``n_fft = q * n_pupil``, to the detector through a focal-plane mask ``m``::

    Psi_d = IFFT(FFT(Psi_p) * m)

and back with ``conj(m)`` (``|m| = 1``: a phase mask conserves energy). Only
the mask tells one sensor from another, so GS, the linear reconstructor and
the interaction-matrix build take any :class:`Sensor` and a new sensor is one
:class:`Mask` class (plus its factory entry in :data:`pipeline.optics.mask.MASKS`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from pipeline.fft import FFT2, resolve_backend
from pipeline.kernels import kernels
from pipeline.optics.dot_filter import DotLowPass
from pipeline.optics.mask import ZernikeDot
from pipeline.optics.pupil import crop, pad
from pipeline.optics.separable import SeparableFilter


@runtime_checkable
class Mask(Protocol):
    """A focal-plane mask: its complex transmission on the model's focal grid."""

    def field(self, n: int, q: float, offset: tuple[float, float] = (0.0, 0.0),
              dtype=np.complex64) -> np.ndarray:
        """The mask on an ``(n, n)`` grid of ``q`` pixels per lambda/D, FFT order (zero frequency at [0, 0]).

        ``offset`` (x, y) [lambda/D] moves the mask's centre (the pyramid's apex)
        off the optical axis. A phase mask has unit modulus.
        """

    def at_wavelength(self, ratio: float) -> "Mask":
        """The same mask seen at ``ratio`` times the reference wavelength, in that wavelength's lambda/D.

        A pyramid (homogeneous of degree one in ``f``, no dispersion) is itself;
        a Zernike dot of fixed physical size and depth shrinks and thins by ``ratio``.
        """


@runtime_checkable
class Sensor(Protocol):
    """What GS, the linear reconstructor and the interaction-matrix build use of a sensor model.

    Attributes
    ----------
    n_pupil, n_fft : int
        Pupil pixels across; FFT (and detector) pixels across.
    q : float
        Focal sampling, pixels per lambda/D (``n_fft / n_pupil``).
    pupil : ndarray, shape (n_pupil, n_pupil)
        Pupil amplitude.
    dtype, real_dtype : numpy dtype
        Precision of fields and of intensities.
    mask_field : ndarray, shape (n_fft, n_fft)
        The focal mask, FFT order.
    fft : pipeline.fft.FFT2
        The transforms the model runs.
    """

    n_pupil: int
    n_fft: int
    q: float
    pupil: np.ndarray
    dtype: np.dtype
    real_dtype: type
    mask_field: np.ndarray
    fft: FFT2

    def pupil_field(self, phase: np.ndarray, amplitude: np.ndarray | None = None) -> np.ndarray:
        """Padded pupil field ``A exp(i phase)``, shape (..., n_fft, n_fft)."""

    def propagate(self, pupil_field: np.ndarray) -> np.ndarray:
        """Detector field from a padded pupil field."""

    def backpropagate(self, detector_field: np.ndarray) -> np.ndarray:
        """Padded pupil field from a detector field (through ``conj(m)``)."""

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Detector intensity of pupil phases [rad], shape (..., n_det, n_det); sums to ``sum(pupil**2)``."""

    @property
    def n_det(self) -> int:
        """Detector pixels across."""

    @property
    def pupil_energy(self) -> float:
        """``sum(pupil**2)``: what the detector receives."""


def check_square(values, n: int, name: str = "phase") -> np.ndarray:
    """``values`` as an array of shape (..., n, n) with finite entries; a ``ValueError`` naming ``name`` otherwise."""
    values = np.asarray(values)
    if values.ndim < 2 or values.shape[-2:] != (n, n):
        raise ValueError(f"{name}: expected shape (..., {n}, {n}), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return values


def intensity(field: np.ndarray, dtype) -> np.ndarray:
    """``|field|**2`` in ``dtype``, a frame at a time (one frame's arrays stay in cache)."""
    flat = field.reshape((-1,) + field.shape[-2:])
    out = np.empty(flat.shape, dtype)
    k = kernels()
    for b in range(flat.shape[0]):
        k.intensity(out[b], flat[b])
    return out.reshape(field.shape)


#: Smallest mask modulus :func:`mask_inverse` divides by (a focal pixel passing less is inverted as if it passed this).
MASK_FLOOR = 0.1


def mask_inverse(mask_field: np.ndarray) -> np.ndarray:
    """What GS's back-propagation multiplies the focal field by: ``1 / m``, which is ``conj(m)`` for a phase mask.

    A phase mask (``|m| = 1`` to 1e-5 everywhere) gets ``conj(m)`` itself. A mask
    that is not unitary (an area-sampled dot's rim, :class:`~pipeline.optics.mask.ZernikeDot`)
    gets ``conj(m) / max(|m|^2, MASK_FLOOR^2)``: with the inverse the measured field
    goes back to the pupil it came from (the solution stays a fixed point of GS,
    which the adjoint ``conj(m)`` would filter on those pixels), the floor bounding
    its gain where a pixel transmits almost nothing.
    """
    power = mask_field.real.astype(np.float64) ** 2 + mask_field.imag.astype(np.float64) ** 2
    if np.all(np.abs(power - 1) < 1e-5):
        return np.conj(mask_field)
    return (np.conj(mask_field) / np.maximum(power, MASK_FLOOR**2)).astype(mask_field.dtype)


class FourierFilterModel:
    """A Fourier-filtering WFS propagated with FFTs: pupil -> focal mask -> detector.

    The non-modulated pyramid is this model with the pyramid's mask
    (:meth:`pipeline.optics.mask.FocalMask.pyramid`); any :class:`Mask` makes
    another sensor of the family. It implements :class:`Sensor`.

    Parameters
    ----------
    pupil : ndarray, shape (P, P)
        Pupil amplitude (transmission), ``P`` pixels across.
    mask : Mask
        Focal-plane mask (anything with the :class:`Mask` protocol's ``field``).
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
    structured : bool
        A Zernike dot with the area rim (:class:`~pipeline.optics.mask.ZernikeDot`, ``rim="area"``) is
        propagated as its low-pass by matrix Fourier transforms of the dot alone, finely sampled
        (:class:`~pipeline.optics.dot_filter.DotLowPass`: the dot's true disk, not the focal grid's pixels,
        on an aperiodic detector; :meth:`dot_filters`); False: through :attr:`mask_field` by FFTs.
    """

    def __init__(self, pupil: np.ndarray, mask: FocalMask, q: float = 4.0, n_fft: int | None = None,
                 dtype=np.complex64, fft_backend="auto", threads: int = 1,
                 apex_offset: tuple[float, float] = (0.0, 0.0), structured: bool = True):
        pupil = np.asarray(pupil, dtype=float)
        if pupil.ndim != 2 or pupil.shape[0] != pupil.shape[1] or pupil.shape[0] < 2:
            raise ValueError(f"pupil: expected a square 2-D array, got shape {pupil.shape}")
        if not np.all(np.isfinite(pupil)) or pupil.min() < 0 or pupil.max() <= 0:
            raise ValueError("pupil: amplitudes must be finite, >= 0 and not all zero")
        if not isinstance(mask, Mask):
            raise ValueError(f"mask: expected a focal mask (a field(n, q, offset, dtype) method), "
                             f"got {type(mask).__name__}")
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
        self.mask_inverse = mask_inverse(self.mask_field)
        self.fft = FFT2(resolve_backend(fft_backend, self.n_fft), threads)
        self._flat_focal = self._flat = None
        self._separable_of = self._separable = None
        self.structured = bool(structured)
        self._dot = (DotLowPass(self.n_fft, p, self.q, mask.theta, mask.diameter, apex_offset, self.dtype)
                     if self.structured and isinstance(mask, ZernikeDot) and mask.rim == "area" else None)
        self._dot_filters = {}

    # -- planes ---------------------------------------------------------------
    def pupil_field(self, phase: np.ndarray, amplitude: np.ndarray | None = None) -> np.ndarray:
        """Padded pupil field ``A exp(i phase)``, shape (..., n_fft, n_fft)."""
        phase = check_square(phase, self.n_pupil)
        a = self.pupil if amplitude is None else amplitude
        return pad((a * np.exp(1j * phase)).astype(self.dtype), self.n_fft)

    def focal_field(self, phase: np.ndarray) -> np.ndarray:
        """Field at the mask's centre (the pyramid's apex; FFT order, orthonormal), before the mask."""
        return self.focal_of(self._pupil_box(check_square(phase, self.n_pupil)))

    def _pupil_box(self, phase: np.ndarray) -> np.ndarray:
        """``A exp(i phase)`` on the pupil box, in the fields' precision."""
        # as cos and sin in the field's precision: 7x faster than a complex128 exp
        rd = self.real_dtype
        box = np.empty(phase.shape, self.dtype)
        np.cos(phase, out=box.real, dtype=rd)
        np.sin(phase, out=box.imag, dtype=rd)
        box *= self.pupil.astype(rd)
        return box

    def focal_of(self, box: np.ndarray) -> np.ndarray:
        """Focal field (FFT order, orthonormal) of a pupil-plane field ``box`` (..., n_pupil, n_pupil), zero padded.

        ``box`` is overwritten only where the transform can work in place.
        """
        n, lead = self.n_fft, box.shape[:-2]
        # Only the pupil's rows are non-zero: the pruned transform does (n + p) / 2n of the work.
        return self.fft.forward_padded(box, n, out=np.empty(lead + (n, n), self.dtype),
                                       rows=np.empty(lead + (self.n_pupil, n), self.dtype))

    def propagate(self, pupil_field: np.ndarray) -> np.ndarray:
        """Detector field from a padded pupil field (pupil -> mask -> detector; the dot's low-pass reads the
        pupil box alone, where a padded pupil field is non-zero)."""
        if self._dot is not None:
            return self.detector_of(crop(np.asarray(pupil_field, self.dtype), self.n_pupil))
        f = self.fft.forward(pupil_field)
        f *= self.mask_field
        return self.fft.inverse(f, out=f)

    def backpropagate(self, detector_field: np.ndarray) -> np.ndarray:
        """Padded pupil field from a detector field, through ``conj(m)``: the adjoint ``D^H`` (of the dot's
        low-pass: zero outside the pupil box).

        (GS goes back through :attr:`mask_inverse`, the same array for a phase mask.)
        """
        if self._dot is not None:
            det = np.array(detector_field, self.dtype)
            rows = np.empty(det.shape[:-2] + (self.n_pupil, self.n_fft), self.dtype)
            return pad(self.dot_filters()[2].backward(self.fft, det, self.n_pupil, rows), self.n_fft)
        f = self.fft.forward(detector_field)
        f *= np.conj(self.mask_field)
        return self.fft.inverse(f, out=f)

    def detector_of(self, box: np.ndarray, separable: bool = False) -> np.ndarray:
        """Detector field(s) (..., n_fft, n_fft) of pupil-box field(s) ``box`` (..., n_pupil, n_pupil), zero
        padded: through the dot's low-pass (:meth:`dot_filters`), the mask's two 1-D filters with
        ``separable`` (:meth:`separable_filters`), or the 2-D FFTs of :attr:`mask_field`. ``box`` may be
        overwritten."""
        filters = self.dot_filters() or (self.separable_filters() if separable else None)
        n, lead = self.n_fft, box.shape[:-2]
        if filters is None:
            f = self.focal_of(box)
            f *= self.mask_field
            return self.fft.inverse(f, out=f)
        return filters[0].forward(self.fft, box, n, rows=np.empty(lead + (self.n_pupil, n), self.dtype),
                                  out=np.empty(lead + (n, n), self.dtype))

    # -- measurements ---------------------------------------------------------
    def detector_field(self, phase: np.ndarray) -> np.ndarray:
        """Detector field for a pupil phase (radians), shape (..., n_fft, n_fft).

        A mask that is one outer product (the nominal pyramid) is applied as its two 1-D filters
        (:class:`~pipeline.optics.separable.SeparableFilter`: the same field to the precision's rounding).
        """
        return self.detector_of(self._pupil_box(check_square(phase, self.n_pupil)), separable=True)

    def separable_filter(self):
        """The mask's :class:`~pipeline.optics.separable.SeparableFilter` where its field is one outer product,
        else None."""
        filters = self.separable_filters()
        return None if filters is None else filters[0]

    def dot_filters(self, xp=np):
        """``(U, U^-1, U^H)`` of the dot's low-pass as :class:`~pipeline.optics.dot_filter.DotFilter` on
        array module ``xp`` where the model propagates its dot so (``structured``, a Zernike dot with the area
        rim), else None: the model itself, which every propagation of it takes."""
        if self._dot is None:
            return None
        key = getattr(xp, "__name__", str(xp))
        if key not in self._dot_filters:
            self._dot_filters[key] = self._dot.filters(xp)
        return self._dot_filters[key]

    def separable_filters(self, xp=np):
        """``(mask, inverse, adjoint)`` as :class:`~pipeline.optics.separable.SeparableFilter` on array module
        ``xp`` where each is one outer product, else None: worked out once per mask field and module (a loop's
        frame builds its propagation every frame)."""
        if self._separable_of is not self.mask_field:
            self._separable, self._separable_of = {}, self.mask_field
        key = getattr(xp, "__name__", str(xp))
        if key not in self._separable:
            fields = (self.mask_field, self.mask_inverse, np.conj(self.mask_field))
            filters = [SeparableFilter.of(f, self.dtype, xp) for f in fields]
            self._separable[key] = tuple(filters) if all(f is not None for f in filters) else None
        return self._separable[key]

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Detector intensity, shape (..., n_fft, n_fft); sums to ``sum(pupil**2)``."""
        return intensity(self.detector_field(phase), self.real_dtype)

    def image_derivative(self, direction: np.ndarray) -> np.ndarray:
        """``d image(eps * direction) / d eps`` at ``eps = 0`` (a flat wavefront), shape (..., n_fft, n_fft) [per rad].

        ``2 Re(conj(E0) dE)`` with ``E0`` the flat wavefront's detector field and
        ``dE = IFFT(m FFT(i A direction))``: the limit that a push-pull
        ``(image(a Z) - image(-a Z)) / 2a`` approaches as ``a**2`` (6.5e-5 of the
        column at a = 0.01 rad, complex128), at one propagation per direction
        instead of two and without the push-pull's cancellation in float32.
        """
        e0 = self.flat_detector_field()
        de = self.detector_of(self._derivative_box(direction))
        out = np.zeros(de.shape, self.real_dtype)
        kernels().add_cross(out, e0, de)
        return out

    def image_jvp(self, directions: np.ndarray, phase: np.ndarray | None = None) -> np.ndarray:
        """``d image(phase + eps * d) / d eps`` at ``eps = 0`` for each direction ``d`` [per rad].

        The image's Jacobian-vector products, shape (K, n_fft, n_fft) for
        directions (K, n_pupil, n_pupil): ``2 Re(conj(E) dE)`` with ``E = D psi``,
        ``psi = A exp(i phase)`` and ``dE = D(i psi d)`` (one propagation per
        direction). ``phase=None`` is a flat wavefront: :meth:`image_derivative`.
        """
        directions = check_square(directions, self.n_pupil, "directions")
        if phase is None:
            return self.image_derivative(directions)
        phase = check_square(phase, self.n_pupil)
        if phase.ndim != 2:
            raise ValueError(f"phase: expected one (n_pupil, n_pupil) phase, got shape {phase.shape}")
        rd = self.real_dtype
        psi = np.empty(phase.shape, self.dtype)
        np.cos(phase, out=psi.real, dtype=rd)
        np.sin(phase, out=psi.imag, dtype=rd)
        psi *= self.pupil.astype(rd)
        e = self.detector_of(psi.copy())
        box = np.empty(directions.shape, self.dtype)       # i psi d
        np.multiply(-psi.imag, directions, out=box.real, dtype=rd, casting="same_kind")
        np.multiply(psi.real, directions, out=box.imag, dtype=rd, casting="same_kind")
        de = self.detector_of(box)
        out = np.zeros(de.shape, rd)
        kernels().add_cross(out, e, de)
        return out

    def image_vjp(self, phase: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``d/dphi sum(weights * image(phase))`` [per rad], shape (..., n_pupil, n_pupil): the image's adjoint step.

        The vector-Jacobian product a gradient method needs: for a cost
        ``C(I)`` pass ``weights = dC/dI``. With ``psi = A exp(i phi)`` and
        ``E = D psi`` (``D = IFFT m FFT``, unitary), ``dI = 2 Re(conj(E) D(i psi dphi))``, so the
        product is ``Im(conj(psi) D^H(2 weights E))`` on the pupil: one propagation and one
        back-propagation. Zero outside the pupil.
        """
        phase = check_square(phase, self.n_pupil)
        weights = check_square(weights, self.n_fft, "weights")
        psi = self.pupil_field(phase)
        e = self.propagate(psi)
        e *= (2 * weights).astype(self.real_dtype)
        b = self.backpropagate(e)
        o, p = self.offset, self.n_pupil
        psi, b = psi[..., o:o + p, o:o + p], b[..., o:o + p, o:o + p]
        return (psi.real * b.imag - psi.imag * b.real).astype(self.real_dtype)

    def focal_derivative(self, direction: np.ndarray) -> np.ndarray:
        """``d focal_field(eps * direction) / d eps`` at a flat wavefront: the focal field of ``i A direction``."""
        return self.focal_of(self._derivative_box(direction))

    def _derivative_box(self, direction: np.ndarray) -> np.ndarray:
        """``i A direction`` on the pupil box."""
        direction = check_square(direction, self.n_pupil)
        box = np.zeros(direction.shape, self.dtype)
        np.multiply(direction, self.pupil, out=box.imag, dtype=self.real_dtype, casting="same_kind")
        return box

    def flat_focal_field(self) -> np.ndarray:
        """:meth:`focal_field` of a flat wavefront (kept, read-only: every derivative starts from it)."""
        if self._flat_focal is None:
            f = self.focal_field(np.zeros((self.n_pupil, self.n_pupil)))
            f.flags.writeable = False
            self._flat_focal = f
        return self._flat_focal

    def flat_detector_field(self) -> np.ndarray:
        """:meth:`detector_field` of a flat wavefront (kept, read-only)."""
        if self._flat is None:
            if self._dot is not None:
                f = self.detector_of(self._pupil_box(np.zeros((self.n_pupil, self.n_pupil))))
            else:
                f = self.flat_focal_field() * self.mask_field
                f = self.fft.inverse(f, out=f)
            f.flags.writeable = False
            self._flat = f
        return self._flat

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
