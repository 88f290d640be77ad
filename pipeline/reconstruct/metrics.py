"""Reconstruction metrics: phase errors, image residuals, the noise a reconstructor propagates, the linear range."""

from __future__ import annotations

import numpy as np

from pipeline.atmosphere import remove_piston


def residual_rms(phase_rec: np.ndarray, phase_in: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """``rms(phase_rec - phase_in)`` over the pupil, piston removed from both (radians)."""
    w = np.asarray(pupil, dtype=float)
    d = remove_piston(np.asarray(phase_rec) - np.asarray(phase_in), w)
    return np.sqrt(np.sum(d**2 * w, axis=(-2, -1)) / w.sum())


def relative_error(phase_rec: np.ndarray, phase_in: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """The paper's error ``eps = rms(phase_rec - phase_in) / rms(phase_in)`` over the pupil.

    Parameters
    ----------
    phase_rec, phase_in : ndarray, shape (..., P, P)
        Reconstructed and true phases, radians; they broadcast.
    pupil : ndarray, shape (P, P)
        Weights (binary pupil, or an eroded one for the interior error).

    Returns
    -------
    ndarray of shape (...): dimensionless; ``inf`` where the input is flat.
    """
    w = np.asarray(pupil, dtype=float)
    num = residual_rms(phase_rec, phase_in, w)
    p = remove_piston(np.asarray(phase_in), w)
    den = np.sqrt(np.sum(p**2 * w, axis=(-2, -1)) / w.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1), np.inf)


#: The linear range: the largest A with |measured - a| <= TOLERANCE |a| for every tested |a| <= A ...
TOLERANCE = 0.1
#: ... amplitudes below this are exempt (their relative error is noise).
EXEMPT = 0.02


def linear_range(a, measured) -> float:
    """Largest A with ``|m - a| <= 0.1 |a|`` for every tested ``|a| <= A`` (``|a| < 0.02`` exempt).

    ``a`` and ``measured`` in the same unit (rad rms); the result in that unit, rounded to 1e-6.
    """
    a, measured = np.asarray(a, float), np.asarray(measured, float)
    ok = (np.abs(measured - a) <= TOLERANCE * np.abs(a)) | (np.abs(a) < EXEMPT)
    best = 0.0
    for level in np.unique(np.abs(a)):
        if np.all(ok[np.abs(a) <= level]):
            best = float(level)
        else:
            break
    return round(best, 6)


def relative_residual(model_images: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``||I_m / sum I_m - I / sum I|| / ||I / sum I||`` per frame (relative L2 over the detector, 1): how far a
    model's images (..., H, W) of a reconstruction are from the measured frames, whatever either's unit."""
    m = np.asarray(model_images, float)
    f = np.asarray(frames, float)
    m = m / m.sum(axis=(-2, -1), keepdims=True)
    f = f / f.sum(axis=(-2, -1), keepdims=True)
    return np.sqrt(((m - f) ** 2).sum(axis=(-2, -1)) / (f**2).sum(axis=(-2, -1)))


def modal_noise(coefficients: np.ndarray, truth: np.ndarray | None = None) -> tuple[float, float]:
    """The noise a reconstructor propagates, from its modal coefficients (draw, mode) [rad] of photon-noise draws
    of one frame: (the variance over draws summed over the modes [rad^2], the rms over the modes of the draws'
    mean less ``truth`` [rad]; NaN without ``truth``)."""
    c = np.asarray(coefficients)
    var = float(c.var(axis=0, ddof=1).sum())
    bias = np.nan if truth is None else float(np.sqrt(np.mean((c.mean(axis=0) - truth) ** 2)))
    return var, bias
