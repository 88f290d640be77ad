"""Linear (matrix) reconstruction: an interaction matrix over a modal basis and its pseudo-inverse.

Signal: the full frame ``s = I / sum(I) - I0 / sum(I0)``. The interaction
matrix column of mode ``k`` is the push-pull ``(s(+a Z_k) - s(-a Z_k)) / (2 a)``
(what a bench measures), or, on a model that has ``image_derivative``, its
limit ``a -> 0``, ``ds/dc_k`` at a flat wavefront (``method="derivative"``:
one propagation per mode instead of two; the two differ as ``a**2``). The
command matrix is its pseudo-inverse, with no mode filtered (the paper's
choice: the over-sampled pupils keep it well conditioned).

Build the matrix on whatever makes the measurements (a bench measures its
own; in simulation, the measurement simulator), or say that you did not.
"""

from __future__ import annotations

import numpy as np


def normalised_signal(images: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``I / sum(I) - I0 / sum(I0)`` for frames of shape (..., H, W) (dimensionless)."""
    images = np.asarray(images, dtype=np.float64)
    total = images.sum(axis=(-2, -1), keepdims=True)
    if np.any(total <= 0):
        raise ValueError("images: a frame has no flux")
    ref = np.asarray(reference, dtype=np.float64)
    return images / total - ref / ref.sum()


def push_pull_columns(sensor, modes: np.ndarray, amplitude: float, batch: int = 1) -> np.ndarray:
    """Interaction-matrix columns ``(s(+a Z) - s(-a Z)) / (2 a)`` of modes (K, n, n) -> (H*W, K).

    The reference cancels in the difference, so any subset of modes can be
    computed apart (e.g. in parallel) and the columns concatenated. ``batch``
    modes are propagated per call: one at a time is fastest on the CPU (SEAL's
    4x simulator, 1728² FFTs: 62 ms an image one by one, 82 ms in stacks of 8,
    whose 190 MB arrays stream through memory on every elementwise pass).
    """
    modes = np.asarray(modes)
    cols = []
    for k in range(0, modes.shape[0], int(batch)):
        z = modes[k:k + int(batch)]
        push = sensor.image(amplitude * z).astype(np.float64)
        pull = sensor.image(-amplitude * z).astype(np.float64)
        d = push / push.sum(axis=(-2, -1), keepdims=True) - pull / pull.sum(axis=(-2, -1), keepdims=True)
        cols.append((d / (2 * amplitude)).reshape(z.shape[0], -1))
    return np.concatenate(cols).T


def derivative_columns(sensor, modes: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Interaction-matrix columns ``ds/dc`` at ``c = 0`` of modes (K, n, n) -> (H*W, K).

    With ``I' = sensor.image_derivative(Z)`` and the sensor's own flat image
    ``reference`` (``I0``): ``ds = I' / sum(I0) - I0 sum(I') / sum(I0)**2``,
    the derivative of the signal's normalisation included.
    """
    modes = np.asarray(modes)
    ref = np.asarray(reference, dtype=np.float64)
    total = ref.sum()
    cols = np.empty((modes.shape[0], ref.size))
    for k in range(modes.shape[0]):
        d = np.asarray(sensor.image_derivative(modes[k]), dtype=np.float64)
        cols[k] = (d / total - ref * (d.sum() / total**2)).reshape(-1)
    return cols.T


#: How an interaction matrix is made: ``push_pull`` (images at +-a, as a bench measures) or
#: ``derivative`` (its small-signal limit, on a model with ``image_derivative``).
IM_METHODS = ("derivative", "push_pull")


def interaction_columns(sensor, modes: np.ndarray, amplitude: float, method: str = "push_pull",
                        reference: np.ndarray | None = None, batch: int = 1) -> np.ndarray:
    """Columns (H*W, K) of modes (K, n, n) by ``method`` (:data:`IM_METHODS`).

    ``reference``: the sensor's own flat image for ``derivative`` (made here when not given);
    ``batch``: see :func:`push_pull_columns`.
    """
    if method == "push_pull":
        return push_pull_columns(sensor, modes, amplitude, batch)
    if method != "derivative":
        raise ValueError(f"method: unknown interaction-matrix method {method!r}; choose from {IM_METHODS}")
    if not hasattr(sensor, "image_derivative"):
        raise ValueError(f"method: a {type(sensor).__name__} has no image_derivative (measured frames): "
                         "use push_pull")
    if reference is None:
        reference = sensor.image(np.zeros(np.shape(modes)[1:]))
    return derivative_columns(sensor, modes, reference)


def interaction_chunk(sensor, modes, n_modes: int, i: int, n_chunks: int, amplitude: float, reference=None,
                      method: str = "push_pull") -> dict:
    """Chunk ``i`` of ``n_chunks`` of an interaction matrix: the columns of a share of the modes.

    Parameters
    ----------
    sensor
        Anything with ``image(phase)`` (and ``image_derivative`` for ``method="derivative"``).
    modes : ndarray (K, n, n), or callable(indices) -> ndarray
        The modes [rad per unit], or a function making those of the chunk's indices only
        (e.g. a DM's influence functions, too many to hold at once).
    n_modes : int
        ``K``.
    amplitude : float
        Push-pull amplitude [rad] (unused by ``derivative``).
    reference : ndarray, optional
        Chunk 0 carries the reference image: ``sensor.image(0)`` unless given (a bench's measured one).
    method : str
        :data:`IM_METHODS`.

    Returns
    -------
    dict
        ``columns`` (H*W, share of K), and ``reference`` for chunk 0; chunks in order,
        side by side, are the whole matrix.
    """
    sel = np.array_split(np.arange(int(n_modes)), int(n_chunks))[i]
    maps = modes(sel) if callable(modes) else np.asarray(modes)[sel]
    flat = np.zeros(maps.shape[1:])
    # A push-pull's chunk 0 takes its reference after its columns: a noisy sensor's draws follow the frames'
    # order, so the matrix's numbers depend on it.
    own = sensor.image(flat) if method == "derivative" else None
    out = {"columns": interaction_columns(sensor, maps, amplitude, method, reference=own)}
    if i == 0:
        out["reference"] = reference if reference is not None else own if own is not None else sensor.image(flat)
    return out


def tall_pinv(d: np.ndarray, dtype=None, block: int = 8192) -> np.ndarray:
    """Pseudo-inverse (K, M) of a tall matrix ``d`` (M, K), M >> K, through its K x K Gram matrix.

    An SVD of the whole matrix holds three M x K float64 arrays at once
    (3 GB for SEAL's 179 776 x 500 interaction matrix, 4 GB of peak memory
    measured); this holds only the output beyond ``d``. It squares the
    condition number: accurate to ~cond(d)^2 x 1e-16, so it falls back to
    :func:`numpy.linalg.pinv` when cond(d) > 1e4 or ``d`` is not tall (the
    nPWFS's and modulated PWFS's 500-mode Zernike matrices at SEAL scale
    have cond 3 and 12; the two agree there to float32 rounding, 1.5e-7).

    Parameters
    ----------
    d : ndarray, shape (M, K)
    dtype : numpy dtype, optional
        Of the result (default: ``d``'s, at least float64 for the solve).
    block : int
        Rows of ``d`` multiplied at a time (memory of one (K, block) temporary).
    """
    d = np.asarray(d)
    out_dtype = np.dtype(dtype) if dtype is not None else np.result_type(d.dtype, np.float64)
    m, k = d.shape
    g = np.zeros((k, k))
    for i in range(0, m, block):   # in float64 whatever d's precision, a block at a time
        b = d[i:i + block].astype(np.float64, copy=False)
        g += b.T @ b
    w, v = np.linalg.eigh(g)
    if m < k or w[-1] <= 0 or w[0] < 1e-8 * w[-1]:
        return np.linalg.pinv(d.astype(np.float64, copy=False)).astype(out_dtype, copy=False)
    ginv = (v / w) @ v.T
    out = np.empty((k, m), dtype=out_dtype)
    for i in range(0, m, block):
        out[:, i:i + block] = ginv @ d[i:i + block].astype(np.float64, copy=False).T
    return out


def restricted_product(images, pixels, reference_signal, command_matrix, xp=np):
    """Commands (..., K) of frames (..., H, W) read on the flat ``pixels`` only (None: every pixel; any array
    module ``xp``): each frame's share of its flux there less the reference's (``reference_signal``), by
    ``command_matrix`` (K, n).

    The difference in float64 (two near-equal fluxes), the product in the matrix's precision.
    """
    flat = images.reshape(images.shape[:-2] + (-1,))
    total = flat.sum(axis=-1, keepdims=True, dtype=np.float64)
    s = (flat if pixels is None else flat[..., pixels]) / total - reference_signal
    return s.astype(command_matrix.dtype) @ command_matrix.T


class LinearReconstructor:
    """An interaction matrix (push-pull, or its derivative limit) and its pseudo-inverse.

    Parameters
    ----------
    sensor
        Anything with ``image(phase) -> (..., H, W)``: the sensor whose
        measurements will be reconstructed (e.g. the binned high-resolution
        simulator, a modulated PWFS, a bench).
    modes : ndarray, shape (K, n, n)
        Mode maps on the sensor's phase grid, radians per unit coefficient.
    amplitude : float
        Push–pull amplitude, radians rms per mode (small: the linear regime).
    batch : int
        Modes propagated per call (see :func:`push_pull_columns`).
    method : str
        :data:`IM_METHODS`: ``derivative`` needs a sensor with ``image_derivative``.

    Attributes
    ----------
    interaction_matrix : ndarray, shape (H*W, K)
        Signal per radian of each mode.
    command_matrix : ndarray, shape (K, H*W)
        Pseudo-inverse of the interaction matrix.
    reference : ndarray, shape (H, W)
        The flat-wavefront image.
    pixels : ndarray of int, optional
        Flat detector pixels the command matrix reads (:meth:`restricted`); None: every pixel.
    """

    pixels = None

    def __init__(self, sensor, modes: np.ndarray, amplitude: float = 0.01, batch: int = 1,
                 method: str = "push_pull"):
        modes = np.asarray(modes)
        if modes.ndim != 3:
            raise ValueError(f"modes: expected shape (K, n, n), got {modes.shape}")
        if not amplitude > 0:
            raise ValueError(f"amplitude: must be > 0, got {amplitude}")
        if int(batch) != batch or batch < 1:
            raise ValueError(f"batch: must be an integer >= 1, got {batch}")
        self.reference = np.asarray(sensor.image(np.zeros(modes.shape[1:])), dtype=np.float64)
        self.shape = self.reference.shape
        self.interaction_matrix = interaction_columns(sensor, modes, amplitude, method, self.reference, batch)
        self.command_matrix = tall_pinv(self.interaction_matrix)

    @classmethod
    def from_matrices(cls, reference: np.ndarray, interaction_matrix: np.ndarray,
                      command_matrix: np.ndarray | None = None) -> "LinearReconstructor":
        """Rebuild from a stored (or bench-measured) reference and interaction matrix.

        ``command_matrix`` (its pseudo-inverse) is computed when not given.
        """
        self = cls.__new__(cls)
        self.reference = np.asarray(reference, dtype=np.float64)
        self.shape = self.reference.shape
        d = np.asarray(interaction_matrix)
        if not np.issubdtype(d.dtype, np.floating):
            d = d.astype(np.float64)
        if d.shape[0] != self.reference.size:
            raise ValueError(f"interaction_matrix: {d.shape[0]} rows for a {self.shape} reference")
        # Kept in the precision it comes in: a stored float32 matrix at SEAL scale is 360 MB,
        # and a float64 copy per reconstructor would double every worker's share of it.
        self.interaction_matrix = d
        if command_matrix is None:
            command_matrix = tall_pinv(d, dtype=np.float64)
        elif np.shape(command_matrix) != d.shape[::-1]:
            raise ValueError(f"command_matrix: shape {np.shape(command_matrix)} is not {d.shape[::-1]}")
        self.command_matrix = np.asarray(command_matrix)
        return self

    def restricted(self, energy: float = 1e-6, dtype=np.float32) -> "LinearReconstructor":
        """The reconstructor over the pixels the interaction matrix sees, in ``dtype``: a frame at memory speed.

        The pixels kept are the fewest whose command-matrix columns hold all but ``energy`` of its squared
        norm (its noise propagation: a pixel the matrix barely reads barely moves a command); the command
        matrix is the pseudo-inverse of the interaction matrix's rows at those pixels, so it is a
        reconstructor of its own, not the full one truncated. Frames are still normalised by their whole
        sum.

        Parameters
        ----------
        energy : float
            In (0, 1): the share of the command matrix's squared norm left out (dimensionless).
        dtype : numpy float dtype
            Of the command matrix and of the signal it multiplies.

        Returns
        -------
        LinearReconstructor
            With :attr:`pixels` set. On a zonal nPWFS matrix its commands are within 4e-4 / 4e-5 / 1.5e-5 of
            the full matrix's largest at energies 1e-3 / 1e-5 / 1e-7 (``tests/reconstruct/
            test_linear_restricted.py``; 2.4e-5 at 1e-6 on SEAL's 484 actuators).
        """
        if not 0 < energy < 1:
            raise ValueError(f"energy: must be in (0, 1), got {energy!r}")
        if self.pixels is not None:
            raise ValueError("restricted: this reconstructor is restricted already")
        share = np.einsum("ij,ij->j", self.command_matrix, self.command_matrix, dtype=np.float64)
        order = np.argsort(-share, kind="stable")
        kept = np.cumsum(share[order]) / share.sum()
        n = min(int(np.searchsorted(kept, 1.0 - energy)) + 1, share.size)
        out = LinearReconstructor.__new__(LinearReconstructor)
        out.reference, out.shape, out.interaction_matrix = self.reference, self.shape, self.interaction_matrix
        out.pixels = np.sort(order[:n])
        out.command_matrix = tall_pinv(self.interaction_matrix[out.pixels], dtype=dtype)
        out._reference_signal = self.reference.ravel()[out.pixels] / self.reference.sum()
        return out

    def reconstruct(self, images: np.ndarray) -> np.ndarray:
        """Modal coefficients (rad rms) of frames of shape (..., H, W) -> (..., K)."""
        images = np.asarray(images)
        if images.shape[-2:] != self.shape:
            raise ValueError(f"images: expected shape (..., {self.shape[0]}, {self.shape[1]}), got {images.shape}")
        if not np.all(np.isfinite(images)):
            raise ValueError("images: contains NaN or infinite values")
        if self.pixels is not None:
            if np.any(images.sum(axis=(-2, -1), dtype=np.float64) <= 0):
                raise ValueError("images: a frame has no flux")
            return restricted_product(images, self.pixels, self._reference_signal, self.command_matrix)
        s = normalised_signal(images, self.reference)
        # In the command matrix's precision: a float64 signal would make NumPy cast the
        # whole (K, H*W) matrix to float64 on every call (28x slower at SEAL scale).
        s = s.reshape(s.shape[:-2] + (-1,)).astype(self.command_matrix.dtype, copy=False)
        return s @ self.command_matrix.T
