"""Polychromatic nPWFS measurements: a flat spectrum, a fixed OPD, an achromatic pyramid.

At wavelength ``lam`` the phase of a fixed optical path difference is
``phi * lam0 / lam`` and the PSF is ``lam / lam0`` times larger against a
pyramid fixed in physical units, so the focal plane has ``q * lam / lam0``
pixels per ``lam/D``. The pyramid phase is homogeneous of degree one in the
focal coordinate (no dispersion), so in units of ``lam/D`` it is the same mask
at every wavelength: only the focal sampling changes. That is what per-
wavelength zero padding models exactly, at FFT cost, with
``n_lam = round(n_fft * lam / lam0)``; the rounding changes the sampling by
less than ``1 / (2 n_lam)`` (< 0.04% for SEAL), far below a matrix Fourier
transform's cost at 50 wavelengths on a 1696-pixel grid. The detector pixel
is the pupil pixel at every wavelength, and each wavelength's detector frame
is centred on the common one. A mask that is not scale-free in ``lam/D`` (the
Zernike WFS's dot, of fixed physical diameter and depth) is taken at each
wavelength from its ``at_wavelength``.
"""

from __future__ import annotations

import numpy as np

from pipeline.optics.pupil import bin_image
from pipeline.optics.pwfs import PyramidModel


def flat_spectrum(wavelength_min: float, wavelength_max: float, n_samples: int) -> np.ndarray:
    """Equally spaced wavelengths (metres) over ``[min, max]``, equal weights (paper: 550-800 nm, 50)."""
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples: must be an integer >= 1, got {n_samples}")
    if not 0 < wavelength_min <= wavelength_max:
        raise ValueError(f"wavelength_min: need 0 < min <= max, got {wavelength_min}, {wavelength_max}")
    if n_samples == 1:
        return np.array([(wavelength_min + wavelength_max) / 2])
    return np.linspace(wavelength_min, wavelength_max, int(n_samples))


class PolychromaticSensor:
    """nPWFS seen in polychromatic light: the mean of monochromatic images.

    Parameters
    ----------
    model : PyramidModel
        The sensor at the reference wavelength ``wavelength_0`` (its pupil,
        mask, sampling ``q`` and precision; phases are given at ``wavelength_0``).
    wavelengths : array_like
        Wavelengths (metres), equally weighted (a flat photon spectrum).
    wavelength_0 : float
        Wavelength at which the phase is given and ``q`` holds (metres).
    bin_factor : int
        Bin the detector by this factor (for a high-resolution ``model``).
    """

    def __init__(self, model: PyramidModel, wavelengths, wavelength_0: float, bin_factor: int = 1):
        wl = np.atleast_1d(np.asarray(wavelengths, dtype=float))
        if wl.ndim != 1 or not np.all(wl > 0):
            raise ValueError("wavelengths: must be a 1-D array of positive values")
        if not wavelength_0 > 0:
            raise ValueError(f"wavelength_0: must be > 0, got {wavelength_0}")
        self.model = model
        self.wavelengths = wl
        self.wavelength_0 = float(wavelength_0)
        self.bin_factor = int(bin_factor)
        self.n_pupil = model.n_pupil
        self.pupil = model.pupil
        self._models = []
        for lam in wl:
            n = int(round(model.n_fft * lam / self.wavelength_0))
            mask = model.mask.at_wavelength(lam / self.wavelength_0)
            if n == model.n_fft and mask == model.mask:
                self._models.append(model)
            else:
                self._models.append(PyramidModel(model.pupil, mask, n_fft=n, dtype=model.dtype,
                                                 fft_backend=model.fft.backend, threads=model.fft.threads))

    @property
    def n_det(self) -> int:
        return self.model.n_fft // self.bin_factor

    @property
    def pupil_energy(self) -> float:
        return self.model.pupil_energy

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Mean detector image over the band, shape (..., n_det, n_det)."""
        n = self.model.n_fft
        p = self.n_pupil
        total = None
        for lam, mdl in zip(self.wavelengths, self._models):
            im = mdl.image(np.asarray(phase) * (self.wavelength_0 / lam))
            # Align the pupil centre of each wavelength's frame with the common frame.
            shift = (n - p) // 2 - (mdl.n_fft - p) // 2
            frame = np.zeros(im.shape[:-2] + (n, n), dtype=im.dtype)
            src0, dst0 = max(0, -shift), max(0, shift)
            size = min(mdl.n_fft - src0, n - dst0)
            frame[..., dst0:dst0 + size, dst0:dst0 + size] = im[..., src0:src0 + size, src0:src0 + size]
            total = frame if total is None else total + frame
        total /= len(self.wavelengths)
        return bin_image(total, self.bin_factor) if self.bin_factor > 1 else total
