"""The Zernike WFS's analytic reconstruction: N'Diaye et al. (2013), second order in the phase.

With the dot's phase delay ``theta`` and the detector field
``Psi_d = P exp(i phi) + (exp(i theta) - 1) b`` (``P`` the pupil amplitude,
``b`` the reference wave: the pupil field low-passed by the dot, real for a
flat symmetric pupil), the ZWFS intensity is::

    I = P^2 + 2 b^2 (1 - cos theta) + 2 P b [sin(phi) sin(theta) - cos(phi) (1 - cos theta)]

Expanding ``sin`` and ``cos`` to second order in ``phi`` gives a quadratic
whose root near zero is the reconstruction::

    phi = [-sin(theta) + sqrt(sin^2(theta) - (1 - cos theta) c / (P b))] / (1 - cos theta)
    c   = P^2 + 2 b^2 (1 - cos theta) - 2 P b (1 - cos theta) - I

The reference wave is the model's, for a flat wavefront (what ZELDA's users
compute): it ignores that a large aberration scatters light out of the dot
and weakens ``b``, one of the reasons the formula's range is about ±pi/4.
The quadratic is written with the model's own ``beta = Psi_d(0) - P``,
``I = P^2 + |beta|^2 + 2 P (Re beta cos phi + Im beta sin phi)``, which is the
formula above when ``beta = (exp(i theta) - 1) b`` with ``b`` real (a centred
binary dot on a symmetric pupil) and stays exact for a flat wavefront when it
is not (a dot off the axis, a rim of partial delays: with such a rim at q = 4,
``b``'s real part alone read 0.13 rad on a flat wavefront).
Pure: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np

from pipeline.optics.mask import ZernikeDot
from pipeline.optics.pupil import crop
from pipeline.optics.sensor import check_square


#: A pixel's quadratic coefficient ``alpha`` below this fraction of the pupil's largest is no measurement:
#: its root ``-gamma / alpha``-like grows without bound as ``alpha`` -> 0 (an edge pixel barely lit).
ALPHA_FLOOR = 1e-2


class ZernikeAnalytic:
    """N'Diaye et al. (2013)'s second-order ZWFS reconstructor, its reference wave from the model.

    Parameters
    ----------
    model : pipeline.optics.sensor.FourierFilterModel
        The reconstruction model with a :class:`~pipeline.optics.mask.ZernikeDot` mask.
    clear_pupil : ndarray, shape (P, P), optional
        The pupil's image on the detector without the dot (what ZELDA records
        beside each measurement), any scale: ``P = sqrt`` of it, scaled to the
        model pupil's energy, and the reference wave is that pupil's. Default:
        the model's pupil. A measured one weighs the pupil's edge pixels as the
        measurement does (a binary pupil's edge reads radians of error there).
    variance : ndarray, shape (P, P), optional
        Intensity each pupil pixel holds beyond its mean amplitude squared (a bench
        pupil's sub-pixel edges, :mod:`pipeline.bench.zernike_calibration`), in the
        model's units: the model pupil is then the mean amplitude, which the
        interference term takes, and this is added to the intensity it predicts.
    """

    def __init__(self, model, clear_pupil: np.ndarray | None = None, variance: np.ndarray | None = None):
        if not isinstance(getattr(model, "mask", None), ZernikeDot):
            raise ValueError(f"model: the analytic reconstructor needs a Zernike WFS model, "
                             f"got a {type(getattr(model, 'mask', None)).__name__} mask")
        self.model = model
        p, n = model.n_pupil, model.n_fft
        if clear_pupil is None:
            self.pupil = np.asarray(model.pupil, dtype=float)
        else:
            clear = check_square(clear_pupil, p, "clear_pupil").astype(float)
            if clear.ndim != 2 or clear.min() < 0 or clear.sum() <= 0:
                raise ValueError("clear_pupil: expected one image of values >= 0 holding light")
            self.pupil = np.sqrt(clear * (model.pupil_energy / clear.sum()))
        whole = model.propagate(model.pupil_field(np.zeros((p, p)), amplitude=self.pupil))
        flat = crop(whole, p)
        #: ``beta = (exp(i theta) - 1) b``: the dot's share of the flat detector field, in the pupil image.
        self.beta = flat - self.pupil
        # Second-order coefficients of  alpha phi^2 + gamma phi + kappa(I) = 0.
        self._alpha = -self.pupil * self.beta.real
        self._gamma = 2 * self.pupil * self.beta.imag
        self._kappa0 = self.pupil**2 + np.abs(self.beta) ** 2 + 2 * self.pupil * self.beta.real
        if variance is not None:
            self._kappa0 = self._kappa0 + check_square(variance, p, "variance")
        # Relative to the pupil's scale: an absolute alpha > 0 let a barely lit edge pixel read a huge phase.
        self.inside = (self.pupil > 0) & (self._alpha > ALPHA_FLOOR * float(np.max(self._alpha, initial=0.0)))
        # what the detector holds of a flat wavefront: the pupil's energy through a unitary mask; less through
        # the dot's low-pass on its aperiodic window, whose halo reaches beyond it
        self.energy = float(np.sum(whole.real.astype(np.float64) ** 2 + whole.imag.astype(np.float64) ** 2))
        self.n_det = n

    def reconstruct(self, images: np.ndarray, normalise: bool = True, return_clipped: bool = False):
        """Phases [rad] from ZWFS detector images.

        Parameters
        ----------
        images : ndarray, shape (..., n_fft, n_fft)
            Detector intensities on the model's grid.
        normalise : bool
            Scale each frame so that it holds what the model's detector receives of a flat wavefront (any
            linear unit in; the pupil's energy through a unitary mask). False: the images are in the model's units already (a bench's
            frames through its calibrated gain, whose detector sees only part of the halo).
        return_clipped : bool
            Also return, per frame, the count of pupil pixels whose measured intensity lies beyond
            the quadratic's turning point (negative discriminant: the root is taken at it).

        Returns
        -------
        phase : ndarray, shape (..., P, P)
            The phase, zero outside the pupil (and where ``alpha`` is below :data:`ALPHA_FLOOR` of its
            largest value).
        clipped : ndarray of int, shape (...)
            With ``return_clipped``.
        """
        images = check_square(images, self.n_det, "images").astype(float)
        if normalise:
            total = images.sum(axis=(-2, -1), keepdims=True)
            if np.any(total <= 0):
                raise ValueError("images: a frame holds no light")
            images = images * (self.energy / total)
        i = crop(images, self.model.n_pupil)
        al, ga = self._alpha, self._gamma
        with np.errstate(divide="ignore", invalid="ignore"):
            disc = ga**2 - 4 * al * (self._kappa0 - i)
            phi = (-ga + np.sqrt(np.clip(disc, 0, None))) / (2 * al)
        phase = np.where(self.inside, phi, 0.0)
        if not return_clipped:
            return phase
        return phase, ((disc < 0) & self.inside).sum(axis=(-2, -1))
