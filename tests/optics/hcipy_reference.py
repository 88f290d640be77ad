"""HCIpy's pyramid WFS as an independent reference model (used by optics and GS tests).

Correspondence with :class:`pipeline.optics.pwfs.PyramidModel`, worked out
analytically and confirmed by experiment (see tests/optics/test_pwfs.py):

* Geometry: HCIpy pupil grid ``make_pupil_grid(P, 1)`` (diameter 1) has the
  same pixel centres as :func:`pipeline.optics.pupil.pupil_coordinates`, x =
  columns; with ``wavelength_0 = 1`` and ``pupil_diameter = 1`` its focal
  coordinates are in lambda/D. The output grid ``make_pupil_grid(N, N / P)``
  is our ``N``-pixel detector (one pixel per pupil pixel, centred).
* Mask: HCIpy's pyramid surface ``-sep / (2 (n - 1)) (|x| + |y|)`` is the
  focal phase ``-2 pi (sep / 2)(|fx| + |fy|)``. :func:`matching_mask` builds
  our :class:`FocalMask` with that same phase (whatever sign convention
  ``FocalMask.pyramid`` uses).
* Orientation: HCIpy goes focal -> detector with a second *forward* Fourier
  transform, we with an inverse one, so its detector is ours rotated by 180
  degrees: ``I_hcipy(phi) = rot180(I_ours(phi))`` for the same mask phase.
* Normalisation: HCIpy returns power per pixel in units of the input
  ``|E|^2 * area``; comparisons use flux-normalised images ``I / sum(I)``.
* Field stop: HCIpy multiplies the focal field by a circular stop of
  diameter ``2 num_airy`` lambda/D, on a square focal grid of side
  ``2 num_airy``. Our FFT model sees the square ``+-P/2`` lambda/D (one
  period of the pixelated pupil's spectrum) with no stop; ``num_airy = P/2``
  with ``circular_stop=False`` reproduces that field of view.
* Focal sampling: HCIpy's focal grid has an even number of pixels, so the
  apex falls between pixels; ours puts it on a pixel. The two converge as q
  grows.
"""

from __future__ import annotations

import numpy as np

from pipeline.hcipy_import import hcipy as _import_hcipy
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import bin_image, circular_pupil

hcipy = _import_hcipy()


def matching_mask(separation: float) -> FocalMask:
    """Our FocalMask whose phase is HCIpy's ``-2 pi (sep/2)(|fx| + |fy|)``."""
    mask = FocalMask.pyramid(separation)
    if mask.phase(np.array(1.0), np.array(1.0)) > 0:
        mask = FocalMask(-np.asarray(mask.tilts))
    return mask


class HcipyPyramid:
    """HCIpy ``PyramidWavefrontSensorOptics`` imaged on our detector grid.

    Parameters
    ----------
    n_pupil : int
        Pupil pixels of our model (the detector has ``q_det * n_pupil`` pixels).
    q_det : float
        Our model's q (sets the detector size ``N = q_det * n_pupil``).
    separation : float
        Pupil-image separation, pupil diameters.
    fine : int
        HCIpy's input pupil and output detector are ``fine`` times finer; the
        output is binned back to our ``N`` pixels.
    q : float
        HCIpy's focal sampling (pixels per lambda/D).
    num_airy : float, optional
        HCIpy's focal field radius, lambda/D; default ``fine * n_pupil / 2``.
    circular_stop : bool
        Keep HCIpy's circular spatial filter (True) or replace it by 1 (the
        square field of view of its focal grid).
    """

    def __init__(self, n_pupil, q_det, separation, fine=1, q=8, num_airy=None, circular_stop=True):
        self.fine = int(fine)
        p = n_pupil * self.fine
        n = int(round(q_det * n_pupil))
        self.n_pupil = p
        self.pupil_grid = hcipy.make_pupil_grid(p, 1.0)
        out_grid = hcipy.make_pupil_grid(n * self.fine, n / n_pupil)
        self.optics = hcipy.PyramidWavefrontSensorOptics(
            self.pupil_grid, out_grid, separation=separation, pupil_diameter=1.0, wavelength_0=1.0,
            q=q, num_airy=p / 2 if num_airy is None else num_airy)
        if not circular_stop:
            self.optics.spatial_filter = hcipy.Apodizer(1)
        self.aperture = circular_pupil(p).ravel()
        self._shape = (n * self.fine,) * 2

    def image(self, phase, rotate=True):
        """Detector power on our N-pixel grid for a phase on the ``fine * P`` grid.

        ``rotate=True`` applies the 180-degree rotation that maps HCIpy's
        detector onto ours.
        """
        phase = np.asarray(phase, dtype=float)
        out = []
        for ph in phase.reshape((-1,) + phase.shape[-2:]):
            wf = hcipy.Wavefront(hcipy.Field(self.aperture * np.exp(1j * ph.ravel()), self.pupil_grid), 1.0)
            im = np.asarray(self.optics.forward(wf).power).reshape(self._shape)
            if rotate:
                im = im[::-1, ::-1]
            out.append(bin_image(im, self.fine))
        return np.array(out).reshape(phase.shape[:-2] + out[0].shape)
