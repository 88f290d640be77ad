"""A certificate for every frame: does the reconstructed phase explain the measured image as well as the noise
and the model allow?

A solver that stagnates returns a phase whose model image does not match the
frame; one that converged leaves only the noise and the model's own error.
The certificate propagates the returned phase (continuous, unwrapped: what
the user will apply) through the model once (two FFTs, counted in the
solver's cost) and compares its image ``M`` with the measured one ``I``,
both on the model's intensity scale, over the measured pixels:

- ``residual``: ``||M - I|| / ||I||`` (relative L2);
- ``expected``: what ``residual`` is for a phase that is right, from the
  noise (photons and read noise of the :class:`~pipeline.reconstruct.
  measurement.Measurement`) and the model's floor ``f`` measured at
  calibration (its flat image against the reference frame):
  ``sqrt(sum var / sum I**2 + f**2)``;
- ``ratio``: ``residual / expected``;
- ``score``: the residual normalised pixel by pixel,
  ``sqrt(mean((M - I)**2 / (var + f**2 max(M, M_min)**2)))``: the model's
  error taken as the fraction ``f`` of the light the model puts in each
  pixel (``f`` at least :data:`MIN_FLOOR`; ``M_min`` = :data:`DARK_FRACTION`
  of its brightest pixel, so that dark pixels do not weigh without bound);
- ``stagnated``: ``ratio > RATIO_LIMIT`` and ``score > SCORE_LIMIT``.

Two tests, because a model's error is not the same at every phase: the
floor measured on a flat wavefront holds the pyramid's residual at any
phase (a right phase leaves less than it), but not the Zernike WFS's (whose
flat image is nearly uniform: its residual grows with the phase), where the
per-pixel score still holds; and the score alone flags right phases where
the model misplaces light that the frame has in dark pixels (a simulator's
halo). A phase that explains its frame as well as the model can is
certified even when another phase explains it too (a Zernike WFS beyond its
range, a saturated pyramid): the certificate checks the data, not the
uniqueness of the answer. How well the verdicts follow the truth is measured
in docs/solvers.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A frame is flagged where its residual exceeds this multiple of its expectation ...
RATIO_LIMIT = 1.1
#: ... and its per-pixel score exceeds this (both are about 1, or below, where the phase is right).
SCORE_LIMIT = 2.0
#: Dark pixels' light floor in the score's model-error term, as a fraction of the model image's brightest pixel.
DARK_FRACTION = 1e-3
#: The smallest model floor the score assumes: no model's image is trusted below 0.1 % of a pixel's light (a
#: model measuring its own frames, noiseless, would otherwise flag its float rounding).
MIN_FLOOR = 1e-3


@dataclass(frozen=True)
class Certificate:
    """Per (budget, frame): how well the returned phase explains its frame.

    Attributes
    ----------
    residual : ndarray, float64, shape (n_budgets, ...)
        ``||M - I|| / ||I||`` over the measured pixels [1].
    expected : ndarray, float64, shape (n_budgets, ...)
        ``residual``'s value for a right phase, from the noise and the model's floor [1].
    score : ndarray, float64, shape (n_budgets, ...)
        The residual normalised pixel by pixel by its expected spread [1].
    stagnated : ndarray of bool, shape (n_budgets, ...)
        ``ratio > RATIO_LIMIT`` and ``score > SCORE_LIMIT``.
    """

    residual: np.ndarray
    expected: np.ndarray
    score: np.ndarray
    stagnated: np.ndarray

    @property
    def ratio(self) -> np.ndarray:
        """``residual / expected`` [1]: about 1, or below, where the phase is right."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.expected > 0, self.residual / self.expected,
                            np.where(self.residual > 0, np.inf, 0.0))

    def reshape(self, shape) -> "Certificate":
        """The same certificate with its arrays reshaped to ``shape``."""
        return Certificate(*(np.reshape(a, shape) for a in (self.residual, self.expected, self.score,
                                                             self.stagnated)))

    def take(self, index) -> "Certificate":
        """The certificate of ``index`` along the leading (budget) axis."""
        return Certificate(*(np.asarray(a)[index] for a in (self.residual, self.expected, self.score,
                                                            self.stagnated)))


def frame_certificate(model_image: np.ndarray, measured: np.ndarray, variance: np.ndarray, floor: float,
                      support: np.ndarray | None = None) -> tuple[float, float, float]:
    """``(residual, expected, score)`` of one frame (model units, shape (N, N)); see the module's docstring."""
    m = np.asarray(model_image, np.float64)
    i = np.asarray(measured, np.float64)
    v = np.asarray(variance, np.float64)
    if support is not None:
        m, i, v = m[support], i[support], v[support]
    d2 = (m - i) ** 2
    i2 = float(np.sum(i * i))
    residual = float(np.sqrt(d2.sum() / i2))
    expected = float(np.sqrt(v.sum() / i2 + max(floor, MIN_FLOOR) ** 2))
    level = np.maximum(m, DARK_FRACTION * float(np.max(m)))     # the model's error follows the model's light
    spread = v + (max(floor, MIN_FLOOR) * level) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(spread > 0, d2 / spread, np.where(d2 > 0, np.inf, 0.0))
    return residual, expected, float(np.sqrt(np.mean(ratio)))


def certify(propagation, pupil_amplitude: np.ndarray, phases: np.ndarray, measurement, energy: float) -> Certificate:
    """The certificate of each returned phase.

    Parameters
    ----------
    propagation : pipeline.reconstruct.projectors.Propagation
        The model's propagation (its FFT plan: one forward, two FFTs, per phase).
    pupil_amplitude : ndarray, shape (P, P)
        The model's pupil amplitude (what GS imposes).
    phases : ndarray, shape (n_budgets, B, P, P)
        The phases a solver returns [rad], for the B frames of ``measurement`` (flat).
    measurement : pipeline.reconstruct.measurement.Measurement
        Flat: frames (B, N, N).
    energy : float
        The pupil's energy in model units (``sum(pupil_amplitude**2)``).
    """
    a = np.asarray(pupil_amplitude)
    on_model = measurement.on_model(energy)
    xp = propagation.fft.xp
    host = (lambda x: x) if xp is np else xp.asnumpy
    a_dev = xp.asarray(a.astype(propagation.det.real.dtype))
    shape = phases.shape[:2]
    out = np.empty((3,) + shape)
    for j in range(shape[0]):
        for f in range(shape[1]):
            ph = xp.asarray(np.asarray(phases[j, f], propagation.det.real.dtype))
            e = propagation.forward(a_dev * (xp.cos(ph) + 1j * xp.sin(ph)))
            image = host(xp.abs(e) ** 2)
            var = measurement.variance(image, energy, f)
            out[:, j, f] = frame_certificate(image, on_model[f], var, measurement.floor, measurement.support)
    return Certificate(residual=out[0], expected=out[1], score=out[2],
                       stagnated=(out[0] > RATIO_LIMIT * out[1]) & (out[2] > SCORE_LIMIT))


__all__ = ["Certificate", "DARK_FRACTION", "MIN_FLOOR", "RATIO_LIMIT", "SCORE_LIMIT", "certify", "frame_certificate"]
