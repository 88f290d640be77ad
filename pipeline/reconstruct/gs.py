"""Gerchberg–Saxton reconstruction of nPWFS images, and its focal-plane-assisted variant.

One iteration is the paper's four steps (four FFTs)::

    1. detector field  Psi_d = A_d exp(i phi_d)           (phi_d of a flat
                                                          wavefront at start)
    2. back-propagate  Psi_p = IFFT(FFT(Psi_d) conj(m))   -> estimate phi_p
    3. Psi_p = A_p exp(i phi_p), propagate Psi_d = IFFT(FFT(Psi_p) m)
    4. keep phi_d, go to 1.

The estimate of iteration ``k`` is the pupil phase of its step 2, so one
iteration already gives a phase. f-GS replaces the focal amplitude at the
apex by the square root of a measured PSF in steps 2 and 3.

Steps 2-4 are the constraints and the propagation of
:mod:`pipeline.reconstruct.projectors` (the solvers beyond GS reuse them):
amplitude projections ``x * A / |x|`` (no ``angle``/``exp``), in place on
preallocated buffers, through the kernels of :mod:`pipeline.kernels`
(fused numba loops where installed, NumPy otherwise; the two agree to the
rounding of the field's precision), and pruned transforms.
"""

from __future__ import annotations

import numpy as np

from pipeline.fft import FFT2, to_host
from pipeline.kernels import NumpyKernels, kernels as _kernels
from pipeline.optics.sensor import Sensor, check_square
from pipeline.reconstruct.projectors import AmplitudeConstraint, Propagation


def detector_amplitudes(images: np.ndarray, energy: float, dtype, support: np.ndarray | None = None) -> np.ndarray:
    """The amplitude GS imposes on the detector: sqrt of frames clipped at 0 (noise can make pixels < 0).

    Without ``support`` each frame is scaled to ``energy``; with one (bool, the measured pixels) the frames
    are taken on the model's intensity scale as they are, and zero off the support.
    """
    if support is not None:
        amp = np.sqrt(np.clip(images, 0, None) * support).astype(dtype)
        if np.any((amp**2).sum(axis=(-2, -1)) <= 0):
            raise ValueError("images: a frame has no positive pixel on detector_support")
        return amp
    i = np.clip(np.asarray(images).astype(np.float64), 0, None)
    total = i.sum(axis=(-2, -1), keepdims=True)
    if np.any(total <= 0):
        raise ValueError("images: a frame has no positive pixel")
    return np.sqrt(i * (energy / total)).astype(dtype)


class GerchbergSaxton:
    """GS (and f-GS) phase retrieval through any Fourier-filtering sensor model.

    Parameters
    ----------
    model : pipeline.optics.sensor.Sensor
        The reconstruction model (its precision is the loop's precision), e.g.
        :class:`~pipeline.optics.sensor.FourierFilterModel` with any mask.
    pupil_amplitude : ndarray, shape (P, P), optional
        Pupil amplitude imposed in step 3; default the model's pupil.
    backend : str, optional
        FFT backend of the loop (see :class:`pipeline.fft.FFT2`); default the
        model's. ``"cupy"`` runs the loop on the GPU (inputs and outputs stay
        NumPy arrays).
    threads : int, optional
        Threads per FFT of the loop; default the model's.
    kernels : {"auto", "numba", "numpy"}
        The elementwise steps' implementation (:func:`pipeline.kernels.kernels`);
        on the GPU always CuPy's ufuncs.
    separable : bool
        Propagate a mask that is one outer product (the nominal pyramid) by two 1-D filters
        (:class:`~pipeline.reconstruct.projectors.Propagation`; the same numbers to rounding); False: the 2-D
        transforms always. The solvers over this GS follow it.
    """

    def __init__(self, model: Sensor, pupil_amplitude: np.ndarray | None = None,
                 backend: str | None = None, threads: int | None = None, kernels: str = "auto",
                 separable: bool = True):
        if not isinstance(model, Sensor):
            raise ValueError(f"model: expected a sensor model (pipeline.optics.sensor.Sensor), "
                             f"got {type(model).__name__}")
        self.model = model
        self.separable = bool(separable)
        a = model.pupil if pupil_amplitude is None else np.asarray(pupil_amplitude, dtype=float)
        if a.shape != (model.n_pupil, model.n_pupil) or not np.all(np.isfinite(a)) or a.min() < 0:
            raise ValueError(f"pupil_amplitude: expected finite values >= 0 of shape {(model.n_pupil,) * 2}")
        rd = model.real_dtype
        if backend is None and threads is None:
            self.fft = model.fft
        else:
            self.fft = FFT2(model.fft.backend if backend is None else backend,
                            model.fft.threads if threads is None else threads)
        xp = self.xp = self.fft.xp
        self.kernels = _kernels(kernels) if xp is np else NumpyKernels
        self.energy = float(np.sum(a.astype(np.float64) ** 2))
        self.inside = a > 0
        # Step 1 of the first iteration: the phase of a flat wavefront on the detector.
        flat = model.propagate(model.pupil_field(np.zeros((model.n_pupil,) * 2), amplitude=a))
        flat_phasor = (flat / np.maximum(np.abs(flat), np.finfo(rd).tiny)).astype(model.dtype)
        self.pupil_amplitude = xp.asarray(a.astype(rd))
        self._inside = xp.asarray(self.inside)
        self._mask = xp.asarray(model.mask_field)
        self._flat_phasor = xp.asarray(flat_phasor)
        self._flat_field = xp.asarray(flat.astype(model.dtype))

    def reconstruct(self, images: np.ndarray, n_iter: int | None = None, record_at=None,
                    focal_amplitude: np.ndarray | None = None,
                    focal_support: np.ndarray | None = None,
                    detector_support: np.ndarray | None = None,
                    start: np.ndarray | None = None, return_start: bool = False):
        """Reconstruct wrapped pupil phases from detector images.

        Parameters
        ----------
        images : ndarray, shape (..., N, N)
            Detector intensities on the model's grid (any linear unit).
        n_iter : int, optional
            Iterations; the estimate after ``n_iter`` is returned. Give either
            this or ``record_at``.
        record_at : sequence of int, optional
            Iterations at which to record the estimate, from one loop run to
            ``max(record_at)`` (e.g. ``(1, 25, 200, 2000)``).
        focal_amplitude : ndarray, shape (..., N, N), optional
            f-GS: amplitude at the apex (sqrt of a PSF, centred, on the
            model's focal grid: ``q`` pixels per lambda/D); any scale.
        focal_support : ndarray of bool, shape (N, N) or (..., N, N), optional
            Where ``focal_amplitude`` is measured (centred); elsewhere the
            simulated amplitude is kept. Default: everywhere.
        detector_support : ndarray of bool, shape (N, N), optional
            Where the detector measures (a camera smaller than the model's
            grid); elsewhere step 4 keeps the model's own amplitude instead of
            forcing zero. With a support, ``images`` must already be on the
            model's intensity scale (a flat wavefront gives ``model.image(0)``
            there), since the unmeasured part is the model's: no per-frame
            renormalisation is done.
        start : ndarray, shape (..., N, N) or (N, N), optional
            Detector phase (radians) of step 1 of the first iteration, e.g. the
            one a previous reconstruction of a similar frame ended with (a warm
            start); default that of a flat wavefront through the model. A
            complex ``start`` is a whole detector field: its phase, and off
            ``detector_support`` its amplitude (elsewhere a phase start takes
            the flat wavefront's amplitude there).
        return_start : bool
            Also return the detector phase the last iteration started from,
            to warm-start the next reconstruction with.

        Returns
        -------
        ndarray
            Shape ``(len(record_at),) + images.shape[:-2] + (P, P)`` with
            ``record_at``, or ``images.shape[:-2] + (P, P)`` with ``n_iter``:
            wrapped phases in (-pi, pi] radians, zero outside the pupil, with
            the global phase set so the pupil field's mean phasor is real.
            With ``return_start``, a pair of that and the detector phases,
            shape ``images.shape``.
        """
        m = self.model
        n, p = m.n_fft, m.n_pupil
        if (n_iter is None) == (record_at is None):
            raise ValueError("n_iter: give exactly one of n_iter or record_at")
        images = np.asarray(images)
        if self.xp is np and images.ndim > 2 and int(np.prod(images.shape[:-2])) > 1:
            # On the CPU one frame at a time, so that its buffers stay in cache; the frames are independent (a
            # stacked transform may round differently, to float32 rounding: ducc0 vectorises across frames).
            return self._frame_by_frame(images, n_iter, record_at, focal_amplitude, focal_support,
                                        detector_support, start, return_start)
        record = _recorded(n_iter, record_at)
        images = check_square(images, n, "images")
        lead = images.shape[:-2]
        imgs = images.reshape((-1, n, n))
        b = imgs.shape[0]
        rd = m.real_dtype
        xp, fft, k = self.xp, self.fft, self.kernels
        if detector_support is None:
            amp_d = detector_amplitudes(imgs, self.energy, rd)
            detector = None
        else:
            ds = np.asarray(detector_support, bool)
            if ds.shape != (n, n):
                raise ValueError(f"detector_support: expected shape ({n}, {n}), got {ds.shape}")
            amp_d = detector_amplitudes(imgs, self.energy, rd, ds)
            detector = xp.asarray(ds)

        focal = None if focal_amplitude is None else self._focal(focal_amplitude, focal_support, b)
        amp_d = xp.asarray(amp_d)
        focal_c = (None if focal is None
                   else AmplitudeConstraint(focal[0], k, support=focal[1], shape=(b, n, n), xp=xp))
        prop = Propagation(m, fft, frames=b, focal=focal_c, separable=self.separable)
        pupil_c = AmplitudeConstraint(self.pupil_amplitude, k, shape=(b, p, p), xp=xp)       # step 3
        detector_c = AmplitudeConstraint(amp_d, k, support=detector, xp=xp)                 # step 4
        phasor, field = (self._flat_phasor, self._flat_field) if start is None else self._start(start, images.shape)
        det = prop.det
        if detector is None:
            xp.multiply(amp_d, phasor, out=det)        # step 1, first iteration
        else:  # measured amplitude on the support, the model's field elsewhere
            xp.multiply(xp.ones_like(amp_d), field, out=det)
            detector_c.project(det)
        out = np.empty((len(record), b, p, p), rd)
        last = record[-1]
        k_rec = 0
        det_start = None
        for it in range(1, last + 1):
            if return_start and it == last:
                det_start = xp.angle(det)
            yb = prop.backward(det)                            # step 2 (only the pupil's box is computed)
            if it == record[k_rec]:
                ph = self._phase(yb)
                out[k_rec] = to_host(ph, xp)
                k_rec += 1
                if it == last:
                    break
            pupil_c.project(yb)                                # step 3: pupil amplitude, then propagation
            det = detector_c.project(prop.forward(yb))         # step 4: detector amplitude
        out = out[0].reshape(lead + (p, p)) if n_iter is not None else out.reshape((len(record),) + lead + (p, p))
        if not return_start:
            return out
        det_start = to_host(det_start, xp)
        return out, det_start.astype(rd).reshape(lead + (n, n))

    def _focal(self, focal_amplitude, focal_support, b: int) -> tuple:
        """f-GS's (amplitude, support) on the focal grid in FFT order, on GS's array module: the measured
        amplitude scaled so that the focal plane holds the pupil's energy."""
        n, rd = self.model.n_fft, self.model.real_dtype
        fa = check_square(focal_amplitude, n, "focal_amplitude").reshape((-1, n, n))
        if fa.shape[0] not in (1, b):
            raise ValueError(f"focal_amplitude: {fa.shape[0]} frames for {b} images")
        if np.any(fa < 0):
            raise ValueError("focal_amplitude: must be >= 0 (an amplitude, not an intensity)")
        support = np.ones((n, n), bool) if focal_support is None else np.asarray(focal_support, bool)
        if support.shape[-2:] != (n, n):
            raise ValueError(f"focal_support: expected shape (..., {n}, {n}), got {support.shape}")
        fa = np.fft.ifftshift(fa * support, axes=(-2, -1))
        s = np.ascontiguousarray(np.fft.ifftshift(np.broadcast_to(support, fa.shape), axes=(-2, -1)))
        # With a camera over part of the plane this puts all the pupil's energy on the support: neither keeping
        # the estimate's energy there nor a least-squares scale per projection does better at every D/r0
        # (docs/solvers.md, f-GS with a partial camera).
        focal_energy = (fa.astype(np.float64) ** 2).sum(axis=(-2, -1), keepdims=True)
        if np.any(focal_energy <= 0):
            raise ValueError("focal_amplitude: a frame has no light on focal_support")
        scale = np.sqrt(self.energy / focal_energy)
        return tuple(self.xp.asarray(v) for v in ((fa * scale).astype(rd), s))

    def _start(self, start, shape) -> tuple:
        """Step 1's (phasor, field) of a warm start: a detector phase, or a whole complex detector field (its
        phase, and off the detector support its amplitude)."""
        n, cd, rd, xp = self.model.n_fft, self.model.dtype, self.model.real_dtype, self.xp
        st = check_square(start, n, "start")
        if st.shape != shape and st.shape != (n, n):
            raise ValueError(f"start: expected shape {shape} or ({n}, {n}), got {st.shape}")
        st = np.broadcast_to(st, shape).reshape((-1, n, n))
        if np.iscomplexobj(st):
            field = xp.asarray(st.astype(cd))
            return field / xp.maximum(xp.abs(field), np.finfo(rd).tiny), field
        phasor = xp.asarray(np.exp(1j * st).astype(cd))
        return phasor, xp.abs(self._flat_field) * phasor

    def _frame_by_frame(self, images, n_iter, record_at, focal_amplitude, focal_support, detector_support, start,
                        return_start):
        n = self.model.n_fft
        lead = images.shape[:-2]
        frames = check_square(images, n, "images").reshape((-1, n, n))
        b = frames.shape[0]

        def per_frame(a, name):
            if a is None or np.ndim(a) == 2:
                return lambda i: a
            flat = np.asarray(a).reshape((-1,) + np.shape(a)[-2:])
            if flat.shape[0] not in (1, b):
                raise ValueError(f"{name}: {flat.shape[0]} frames for {b} images")
            return (lambda i: flat[0]) if flat.shape[0] == 1 else (lambda i: flat[i])

        fa, fs, st = (per_frame(focal_amplitude, "focal_amplitude"), per_frame(focal_support, "focal_support"),
                      per_frame(start, "start"))
        res = [self.reconstruct(frames[i], n_iter=n_iter, record_at=record_at, focal_amplitude=fa(i),
                                focal_support=fs(i), detector_support=detector_support, start=st(i),
                                return_start=return_start) for i in range(b)]
        phases = [r[0] for r in res] if return_start else res
        axis = 0 if n_iter is not None else 1
        out = np.stack(phases, axis=axis)
        out = out.reshape(out.shape[:axis] + lead + out.shape[axis + 1:])
        if not return_start:
            return out
        return out, np.stack([r[1] for r in res]).reshape(lead + (n, n))

    def flat_start(self):
        """``(phasor, field)``: step 1's detector phasor and field of a flat wavefront (the first iteration's
        start), on GS's array module."""
        return self._flat_phasor, self._flat_field

    def readout(self, field_box):
        """GS's estimate of a back-propagated pupil box: its wrapped phase, the global phase removed."""
        return self._phase(field_box)

    def _phase(self, field_box: np.ndarray) -> np.ndarray:
        """Wrapped phase with the global phase removed (mean phasor made real)."""
        xp, w = self.xp, self.pupil_amplitude
        mean = xp.sum(field_box * w, axis=(-2, -1), keepdims=True)
        rot = xp.conj(mean) / xp.maximum(xp.abs(mean), np.finfo(w.dtype).tiny)
        return xp.angle(field_box * rot) * self._inside


def _recorded(n_iter, record_at) -> list:
    """The iterations a run records: ``[n_iter]``, or ``record_at`` sorted and distinct."""
    if n_iter is not None:
        if int(n_iter) != n_iter or n_iter < 1:
            raise ValueError(f"n_iter: must be an integer >= 1, got {n_iter}")
        return [int(n_iter)]
    record = sorted({int(k) for k in record_at})
    if not record or record[0] < 1:
        raise ValueError(f"record_at: iterations must be integers >= 1, got {record_at}")
    return record


__all__ = ["GerchbergSaxton", "detector_amplitudes"]
