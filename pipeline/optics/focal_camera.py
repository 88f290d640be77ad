"""Focal-plane (PSF) camera before the pyramid apex, for focal-plane-assisted GS.

The camera samples the PSF at ``sampling`` times Nyquist (SEAL: 2.3, i.e.
4.6 pixels per lambda/D), centred on the optical axis (pixel ``n_px // 2``),
computed exactly by a matrix Fourier transform. :func:`psf_on_model_grid`
resamples such an image onto a :class:`~pipeline.optics.pwfs.PyramidModel`'s
focal grid, which is what f-GS consumes.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from pipeline.optics.pupil import pupil_coordinates


def _dft_matrix(n_px: int, pixels_per_lod: float, n_pupil: int) -> np.ndarray:
    f = (np.arange(n_px) - n_px // 2) / pixels_per_lod
    x = pupil_coordinates(n_pupil)[0][0]
    # 1/sqrt(n_pupil * pixels_per_lod) per axis: the orthonormal FFT's scale at integer sampling.
    return np.exp(-2j * np.pi * np.outer(f, x)) / np.sqrt(n_pupil * pixels_per_lod)


def psf_camera(pupil: np.ndarray, phase: np.ndarray, sampling: float = 2.3, n_px: int = 128) -> np.ndarray:
    """PSF image of pupil fields ``pupil * exp(i phase)``.

    Parameters
    ----------
    pupil : ndarray, shape (P, P)
        Pupil amplitude.
    phase : ndarray, shape (..., P, P)
        Pupil phase, radians.
    sampling : float
        Shannon factor: ``2 * sampling`` pixels per lambda/D.
    n_px : int
        Camera pixels across.

    Returns
    -------
    ndarray, shape (..., n_px, n_px): intensity, in the units where the whole
    PSF sums to ``sum(pupil**2)`` (what falls outside the camera is lost).
    """
    pupil = np.asarray(pupil, dtype=float)
    phase = np.asarray(phase)
    p = pupil.shape[-1]
    if phase.shape[-2:] != pupil.shape:
        raise ValueError(f"phase: expected shape (..., {p}, {p}), got {phase.shape}")
    if not sampling > 0:
        raise ValueError(f"sampling: must be > 0, got {sampling}")
    if int(n_px) != n_px or n_px < 1:
        raise ValueError(f"n_px: must be an integer >= 1, got {n_px}")
    w = _dft_matrix(int(n_px), 2 * sampling, p)
    e = w @ (pupil * np.exp(1j * phase)) @ w.T
    return e.real**2 + e.imag**2


def psf_on_model_grid(psf: np.ndarray, sampling: float, n_fft: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample camera PSFs onto a model's centred focal grid.

    Parameters
    ----------
    psf : ndarray, shape (..., h, w)
        Camera images, optical axis on pixel ``(h // 2, w // 2)``.
    sampling : float
        The camera's Shannon factor (``2 * sampling`` pixels per lambda/D).
    n_fft, q : int, float
        The model's grid: ``n_fft`` pixels, ``q`` pixels per lambda/D, axis at ``n_fft // 2``.

    Returns
    -------
    psf_model : ndarray, shape (..., n_fft, n_fft)
        Linearly interpolated intensity (>= 0), zero outside the camera.
    support : ndarray of bool, shape (n_fft, n_fft)
        Model pixels the camera covers.
    """
    psf = np.asarray(psf, dtype=float)
    h, w = psf.shape[-2:]
    f = (np.arange(n_fft) - n_fft // 2) / q * 2 * sampling
    jy, jx = np.meshgrid(f + h // 2, f + w // 2, indexing="ij")
    support = (jy >= 0) & (jy <= h - 1) & (jx >= 0) & (jx <= w - 1)
    flat = psf.reshape((-1, h, w))
    out = np.stack([map_coordinates(im, [jy, jx], order=1, mode="constant", cval=0.0) for im in flat])
    return np.clip(out, 0, None).reshape(psf.shape[:-2] + (n_fft, n_fft)), support
