"""The constraints of phase retrieval through a Fourier-filtering sensor, as projectors, and the propagation
between the planes they act in.

GS (:mod:`pipeline.reconstruct.gs`) is the alternation of these projections;
the solvers beyond it (:mod:`pipeline.reconstruct.solvers`) combine the same
ones differently (RAAR reflects through them, the gradient solvers
propagate through :class:`Propagation`), so every method runs on the same
pruned transforms, buffers and elementwise kernels.

- :class:`Propagation`: ``D`` (pupil box -> detector: FFT, mask, IFFT) and
  its inverse (back: ``D^H`` for a phase mask, which makes ``D`` unitary), or
  its adjoint for a gradient, with an optional focal-plane constraint applied
  at the mask's plane on the way (f-GS). A mask whose field is one outer
  product (the nominal pyramid) is applied as two 1-D filters, one per axis;
  a model that propagates its Zernike dot by matrix Fourier transforms
  (:meth:`~pipeline.optics.sensor.FourierFilterModel.dot_filters`) through those.
- :class:`AmplitudeConstraint`: ``x <- a x / |x|``, the modulus of a plane
  imposed, its phase kept, everywhere or on a support (elsewhere ``x`` is
  left as it is). The pupil amplitude (GS's step 3), the measured detector
  amplitude (step 4) and f-GS's measured focal amplitude are three of them.

All act in place on arrays of the plan's array module (NumPy or CuPy), in
the model's precision.
"""

from __future__ import annotations

import numpy as np



class AmplitudeConstraint:
    """Projection onto the fields of a given modulus: ``x <- a x / |x|`` (0 where ``|x| = 0``), in place.

    Parameters
    ----------
    amplitude : array, shape (..., M, M)
        The modulus imposed (same units as ``|x|``), on the plan's array module, real, the model's precision.
    kernels
        The elementwise implementation (:func:`pipeline.kernels.kernels`, or NumPy's on the GPU).
    support : array of bool, shape (..., M, M), optional
        Where the modulus is known; elsewhere ``x`` is left unchanged. Default: everywhere.
    shape : tuple, optional
        Shape of the fields projected (``amplitude`` broadcasts to it); default ``amplitude``'s.
    xp : module
        NumPy or CuPy (the work buffer's module).
    """

    def __init__(self, amplitude, kernels, support=None, shape=None, xp=np):
        self.amplitude = amplitude
        self.support = support
        self.kernels = kernels
        self.work = xp.empty(amplitude.shape if shape is None else tuple(shape), amplitude.dtype)

    def project(self, x):
        """``x`` (..., M, M) projected in place; returns it."""
        if self.support is None:
            self.kernels.project(x, self.amplitude, self.work)
        else:
            self.kernels.project_on_support(x, self.amplitude, self.support, self.work)
        return x


class Propagation:
    """``D`` and its inverse between the pupil box (..., P, P) and the detector (..., N, N), pruned.

    The inverse is ``D^H`` for a phase mask (unitary ``D``); a mask that is not unitary (an
    area-sampled Zernike dot) goes back through its :func:`~pipeline.optics.sensor.mask_inverse`.

    The forward transform zero-pads the pupil box (only its rows are
    transformed, :meth:`pipeline.fft.FFT2.forward_padded`); the inverse keeps
    only the pupil box (:meth:`~pipeline.fft.FFT2.inverse_cropped`). Each is two
    FFTs of the model's length: half a GS iteration.

    Parameters
    ----------
    model : pipeline.optics.sensor.Sensor
        Its mask, sizes and precision.
    fft : pipeline.fft.FFT2
        The transforms (the reconstruction's plan).
    frames : int, optional
        Frames per call: the buffers are (frames, ...) ; default one frame without a leading axis.
    focal : AmplitudeConstraint, optional
        Applied to the focal field (centred at index 0, FFT order) on the way in both directions, before
        the mask forward and after its conjugate backward: f-GS's measured PSF amplitude.
    separable : bool
        Where the mask's field (and its inverse's) is one outer product ``m_y m_x^T``
        (:func:`~pipeline.optics.mask.separable_factors`) and no focal constraint needs the focal plane,
        filter by ``U_x = F^-1 diag(m_x) F`` along x and ``U_y`` along y: ``U X = U_y X U_x^T``. The pupil
        box's ``P`` rows are filtered along x, then the ``N`` columns along y (and back the other way):
        ``4 (N + P)`` 1-D transforms an iteration instead of ``6 N + 2 P``, the same numbers to the
        precision's rounding. False: the 2-D path always.

    A model whose dot is its low-pass by matrix Fourier transforms (``model.dot_filters``: the model itself,
    not a faster path to the same numbers) is always propagated through it, whatever ``separable``; a focal
    constraint then acts on the pupil field's spectrum before the dot's low-pass (and after it back): two
    FFTs more each way.
    """

    def __init__(self, model, fft, frames: int | None = None, focal: AmplitudeConstraint | None = None,
                 separable: bool = True):
        self.n, self.p = model.n_fft, model.n_pupil
        self.fft = fft
        self.focal = focal
        xp = fft.xp
        lead = () if frames is None else (int(frames),)
        self.mask = xp.asarray(model.mask_field)
        self.mask_inverse = xp.asarray(model.mask_inverse)
        conj = np.conj(model.mask_field)
        # A phase mask's inverse is its adjoint (the same array); a gradient needs the adjoint of any mask.
        self.mask_adjoint = self.mask_inverse if np.array_equal(conj, model.mask_inverse) else xp.asarray(conj)
        self.rows = xp.zeros(lead + (self.p, self.n), model.dtype)
        self.det = xp.empty(lead + (self.n, self.n), model.dtype)
        # the mask's, its inverse's and its adjoint's 1-D filters, worked out once per model; None: the 2-D path
        own = getattr(model, "separable_filters", None)
        self.separable = own(xp) if focal is None and separable and own is not None else None
        dot = getattr(model, "dot_filters", None)
        self.dot = dot(xp) if dot is not None else None
        self.filters = self.dot if self.dot is not None else self.separable
        if self.dot is not None and focal is not None:
            self.box = xp.empty(lead + (self.p, self.p), model.dtype)

    def forward(self, box):
        """Detector field of the pupil-box field ``box``, in :attr:`det` (2 FFTs)."""
        if self.dot is not None and self.focal is not None:
            x = self.fft.forward_padded(box, self.n, out=self.det, rows=self.rows)
            self.focal.project(x)
            box = self.fft.inverse_cropped(x, self.p, out=self.rows)
            self.box[...] = box
            return self.dot[0].forward(self.fft, self.box, self.n, self.rows, self.det)
        if self.filters is not None:
            return self.filters[0].forward(self.fft, box, self.n, self.rows, self.det)
        x = self.fft.forward_padded(box, self.n, out=self.det, rows=self.rows)
        if self.focal is not None:
            self.focal.project(x)
        x *= self.mask
        return self.fft.inverse(x, out=x)

    def backward(self, det, adjoint: bool = False):
        """The pupil box of ``D^-1 det`` (``D^H det`` for a phase mask, or with ``adjoint``: what a gradient
        needs; 2 FFTs; ``det`` is overwritten): a view of a work buffer."""
        if self.filters is not None:
            box = self.filters[2 if adjoint else 1].backward(self.fft, det, self.p, self.rows)
            if self.dot is None or self.focal is None:
                return box
            x = self.fft.forward_padded(box, self.n, out=det, rows=self.rows)
            self.focal.project(x)
            return self.fft.inverse_cropped(x, self.p, out=self.rows)
        x = self.fft.forward(det, out=det)
        x *= self.mask_adjoint if adjoint else self.mask_inverse
        if self.focal is not None:
            self.focal.project(x)
        return self.fft.inverse_cropped(x, self.p, out=self.rows)


__all__ = ["AmplitudeConstraint", "Propagation"]
