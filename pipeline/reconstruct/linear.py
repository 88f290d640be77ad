"""Linear (matrix) reconstruction: push–pull interaction matrix over a modal basis.

Signal: the full frame ``s = I / sum(I) - I0 / sum(I0)``. The interaction
matrix column of mode ``k`` is ``(s(+a Z_k) - s(-a Z_k)) / (2 a)``; the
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


class LinearReconstructor:
    """Push–pull interaction matrix and its pseudo-inverse.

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
        Modes propagated per call (memory against overhead).

    Attributes
    ----------
    interaction_matrix : ndarray, shape (H*W, K)
        Signal per radian of each mode.
    command_matrix : ndarray, shape (K, H*W)
        Pseudo-inverse of the interaction matrix.
    reference : ndarray, shape (H, W)
        The flat-wavefront image.
    """

    def __init__(self, sensor, modes: np.ndarray, amplitude: float = 0.01, batch: int = 8):
        modes = np.asarray(modes)
        if modes.ndim != 3:
            raise ValueError(f"modes: expected shape (K, n, n), got {modes.shape}")
        if not amplitude > 0:
            raise ValueError(f"amplitude: must be > 0, got {amplitude}")
        if int(batch) != batch or batch < 1:
            raise ValueError(f"batch: must be an integer >= 1, got {batch}")
        self.reference = np.asarray(sensor.image(np.zeros(modes.shape[1:])), dtype=np.float64)
        self.shape = self.reference.shape
        columns = []
        for k in range(0, modes.shape[0], int(batch)):
            z = modes[k:k + int(batch)]
            push = normalised_signal(sensor.image(amplitude * z), self.reference)
            pull = normalised_signal(sensor.image(-amplitude * z), self.reference)
            columns.append(((push - pull) / (2 * amplitude)).reshape(z.shape[0], -1))
        self.interaction_matrix = np.concatenate(columns).T
        self.command_matrix = np.linalg.pinv(self.interaction_matrix)

    @classmethod
    def from_matrices(cls, reference: np.ndarray, interaction_matrix: np.ndarray) -> "LinearReconstructor":
        """Rebuild from a stored (or bench-measured) reference and interaction matrix."""
        self = cls.__new__(cls)
        self.reference = np.asarray(reference, dtype=np.float64)
        self.shape = self.reference.shape
        d = np.asarray(interaction_matrix, dtype=np.float64)
        if d.shape[0] != self.reference.size:
            raise ValueError(f"interaction_matrix: {d.shape[0]} rows for a {self.shape} reference")
        self.interaction_matrix = d
        self.command_matrix = np.linalg.pinv(d)
        return self

    def reconstruct(self, images: np.ndarray) -> np.ndarray:
        """Modal coefficients (rad rms) of frames of shape (..., H, W) -> (..., K)."""
        images = np.asarray(images)
        if images.shape[-2:] != self.shape:
            raise ValueError(f"images: expected shape (..., {self.shape[0]}, {self.shape[1]}), got {images.shape}")
        if not np.all(np.isfinite(images)):
            raise ValueError("images: contains NaN or infinite values")
        s = normalised_signal(images, self.reference)
        return s.reshape(s.shape[:-2] + (-1,)) @ self.command_matrix.T
