"""The Cramér–Rao bound: the least variance any unbiased estimator of a sensor's modal coefficients can reach.

A frame of ``photons`` photo-electrons is Poisson with mean
``mu = photons * I(c) / sum(I(c))`` (the normalisation
:func:`pipeline.noise.photon_noise` applies), plus Gaussian read noise of
``sigma`` e- rms per pixel. With ``G = d mu / d c`` (the normalisation's
derivative included) the Fisher information of the coefficients ``c`` is::

    F = G^T diag(1 / (mu + sigma^2)) G

exact for Poisson noise (``sigma = 0``) and the shifted-Poisson approximation
otherwise (a Gaussian of the same variance: the usual model of an EMCCD- or
sCMOS-like frame, tight once ``mu + sigma^2`` is a few e-). Any unbiased
estimator's covariance is at least ``F^-1``: ``diag(F^-1)`` is each mode's
bound [rad^2 for modes in rad rms], ``trace(F^-1)`` the bound on the noise
summed over the modes. Biased estimators (GS's few iterations, a prior) may
fall below it; the ratio then says what the bias buys.

The Jacobian comes from the sensor's Jacobian-vector products
(``image_jvp``: one propagation per mode), at the true phase, on whatever
makes the frames (the measurement simulator, not the reconstruction model).
"""

from __future__ import annotations

import numpy as np


def image_jacobian(sensor, modes: np.ndarray, phase: np.ndarray | None = None, chunk: int = 8) -> np.ndarray:
    """``d image / d c_k`` for the modes (K, n, n) at ``phase`` (None: flat), shape (K, n_det * n_det).

    ``sensor`` is anything with ``image_jvp(directions, phase)``
    (:meth:`pipeline.optics.sensor.FourierFilterModel.image_jvp`, a binned one);
    ``chunk`` modes are propagated per call (bounds the memory).
    """
    if not hasattr(sensor, "image_jvp"):
        raise ValueError(f"sensor: a {type(sensor).__name__} has no image_jvp (its Jacobian is needed for the "
                         "Cramér–Rao bound)")
    modes = np.asarray(modes)
    n = int(sensor.n_det)
    out = np.empty((modes.shape[0], n * n), np.float64)
    for k in range(0, modes.shape[0], int(chunk)):
        d = sensor.image_jvp(modes[k:k + int(chunk)], phase)
        out[k:k + d.shape[0]] = d.reshape(d.shape[0], -1)
    return out


def normalised_jacobian(jacobian: np.ndarray, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(d i / d c, i)`` for the normalised image ``i = I / sum(I)``: ``(J - i sum(J)) / sum(I)``.

    ``jacobian`` (K, H*W) of the image ``image`` (H, W) (any linear unit, the same for both).
    """
    image = np.asarray(image, np.float64).reshape(-1)
    total = image.sum()
    if not total > 0:
        raise ValueError("image: has no flux")
    norm = image / total
    return (jacobian - np.outer(jacobian.sum(axis=1), norm)) / total, norm


def fisher_information(jacobian: np.ndarray, image: np.ndarray, photons, read_noise: float = 0.0) -> np.ndarray:
    """The Fisher information (n_photons, K, K) [rad^-2] of frames of ``photons`` photo-electrons each.

    Parameters
    ----------
    jacobian : ndarray, shape (K, H*W)
        ``d image / d c`` (:func:`image_jacobian`), per rad of each coefficient.
    image : ndarray, shape (H, W)
        The noiseless image at the same phase, same unit.
    photons : float or sequence of float
        Photo-electrons per frame (> 0, finite).
    read_noise : float
        Gaussian read noise, e- rms per pixel.
    """
    photons = np.atleast_1d(np.asarray(photons, float))
    if photons.ndim != 1 or not np.all(np.isfinite(photons)) or np.any(photons <= 0):
        raise ValueError(f"photons: needs finite fluxes > 0, got {photons}")
    if not read_noise >= 0:
        raise ValueError(f"read_noise: must be >= 0 (e- rms), got {read_noise}")
    g, norm = normalised_jacobian(np.asarray(jacobian, np.float64), image)
    # No light, no information (nor derivative: dI = 2 Re(conj(E) dE)): those pixels weigh 0.
    inv = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
    out = np.empty((photons.size, g.shape[0], g.shape[0]))
    if read_noise == 0:
        g *= np.sqrt(inv)
        unit = g @ g.T                    # Poisson's information grows as the flux: photons * unit
        for f, p in enumerate(photons):
            out[f] = p * unit
        return out
    for f, p in enumerate(photons):
        h = g * np.sqrt(np.where(norm > 0, p**2 / (p * norm + read_noise**2), 0.0))
        out[f] = h @ h.T
    return out


#: Eigenvalues of the Fisher matrix below this fraction of its largest are directions the frames do not see.
UNSEEN = 1e-12


def cramer_rao(fisher: np.ndarray) -> np.ndarray:
    """``diag(F^-1)`` per Fisher matrix (..., K, K) -> (..., K) [rad^2]; ``inf`` on a mode the frames cannot see.

    Through the eigen-decomposition, so that a mode the sensor is blind to
    (an eigenvalue below :data:`UNSEEN` of the largest) reads an infinite bound
    instead of a rounding error's.
    """
    fisher = np.asarray(fisher, np.float64)
    lam, vec = np.linalg.eigh(0.5 * (fisher + np.swapaxes(fisher, -1, -2)))
    blind = lam <= UNSEEN * lam[..., -1:]
    inv = np.where(blind, 0.0, 1.0 / np.where(blind, 1.0, lam))
    bound = np.einsum("...jk,...k->...j", vec**2, inv)
    seen_blind = np.einsum("...jk,...k->...j", vec**2, blind.astype(float)) > 1e-6
    return np.where(seen_blind, np.inf, bound)


def modal_crb(sensor, modes: np.ndarray, photons, phase: np.ndarray | None = None, read_noise: float = 0.0,
              image: np.ndarray | None = None) -> np.ndarray:
    """Each mode's Cramér–Rao bound (n_photons, K) [rad^2] for frames of ``sensor`` at ``phase`` (None: flat).

    ``modes`` (K, n, n) on the sensor's pupil grid [rad per unit coefficient];
    ``image``: the sensor's noiseless image at ``phase`` where the caller has it.
    Sum over the modes for the bound on a noise summed over them.
    """
    if image is None:
        image = sensor.image(np.zeros(np.shape(modes)[1:], np.float32) if phase is None else phase)
    return cramer_rao(fisher_information(image_jacobian(sensor, modes, phase), image, photons, read_noise))
