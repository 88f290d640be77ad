"""von Kármán phase screens, generated with HCIpy.

Screens live on the pupil grid of :mod:`pipeline.optics.pupil` (pixel
centres, diameter 1), with the telescope diameter as the length unit:
``r0 = 1 / D_over_r0`` and ``L0 = L0_over_D``.
"""

from __future__ import annotations

import numpy as np

from pipeline.hcipy_import import hcipy as import_hcipy

#: Wavelength at which r0 is given and the phase returned (any value: only the ratio matters).
_WAVELENGTH = 500e-9


def von_karman_screen(n_px: int, d_over_r0: float, l0_over_d: float = 25 / 8, seed: int | np.random.SeedSequence = 0,
                      oversampling: int = 4, pupil: np.ndarray | None = None) -> np.ndarray:
    """One static von Kármán phase screen over the pupil.

    Parameters
    ----------
    n_px : int
        Pixels across the pupil.
    d_over_r0 : float
        Telescope diameter over Fried parameter, at the wavelength of the phase.
    l0_over_d : float
        Outer scale in telescope diameters (default 25 m on an 8 m telescope).
    seed : int or SeedSequence
        Random seed (the same seed gives the same screen).
    oversampling : int
        HCIpy's spectral oversampling, which sets how well scales beyond ``D``
        (tip-tilt, low orders) are represented.
    pupil : ndarray, optional
        ``(n_px, n_px)`` weights; piston is removed over it (default: disk).

    Returns
    -------
    ndarray, shape (n_px, n_px), radians, zero-mean over the pupil and zero outside it.
    """
    if not d_over_r0 > 0:
        raise ValueError(f"d_over_r0: must be > 0, got {d_over_r0}")
    if not l0_over_d > 0:
        raise ValueError(f"l0_over_d: must be > 0, got {l0_over_d}")
    if int(n_px) != n_px or n_px < 2:
        raise ValueError(f"n_px: must be an integer >= 2, got {n_px}")
    hcipy = import_hcipy()

    grid = hcipy.make_pupil_grid(int(n_px), 1.0)
    cn2 = hcipy.Cn_squared_from_fried_parameter(1.0 / d_over_r0, _WAVELENGTH)
    if isinstance(seed, np.random.SeedSequence):
        seed = int(seed.generate_state(1, dtype=np.uint32)[0])
    layer = hcipy.FiniteAtmosphericLayer(grid, cn2, L0=l0_over_d, oversampling=int(oversampling), seed=int(seed))
    phase = np.asarray(layer.phase_for(_WAVELENGTH)).reshape(int(n_px), int(n_px))
    if pupil is None:
        x = (np.arange(n_px) - (n_px - 1) / 2) / n_px
        pupil = ((x[None, :] ** 2 + x[:, None] ** 2) <= 0.25).astype(float)
    return remove_piston(phase, pupil)


def remove_piston(phase: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """Subtract the pupil-weighted mean and zero the phase outside the pupil."""
    w = np.asarray(pupil, dtype=float)
    mean = np.sum(phase * w, axis=(-2, -1), keepdims=True) / w.sum()
    return (phase - mean) * (w > 0)


def scale_to_rms(phase: np.ndarray, pupil: np.ndarray, rms: float) -> np.ndarray:
    """Rescale phase maps (piston removed) to a target rms over the pupil (radians)."""
    phase = remove_piston(phase, pupil)
    current = pupil_rms(phase, pupil)
    scale = np.divide(rms, current, out=np.zeros_like(np.asarray(current, dtype=float)), where=current > 0)
    return phase * np.asarray(scale)[..., None, None]


def pupil_rms(phase: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """Pupil-weighted rms of phase maps after piston removal (radians)."""
    w = np.asarray(pupil, dtype=float)
    p = remove_piston(phase, w)
    return np.sqrt(np.sum(p**2 * w, axis=(-2, -1)) / w.sum())
