"""A certificate for every frame: does the reconstructed phase explain the measured image as well as the noise
and the model allow?

A solver that stagnates returns a phase whose model image does not match the
frame; one that converged leaves only the noise and the model's own error.
The certificate propagates the returned phase (continuous, unwrapped: what
the user will apply) through the model once (two FFTs, counted in the
solver's cost) and compares its image ``M`` with the measured one ``I``,
both on the model's intensity scale, over the measured pixels ``i``:

- ``residual``: ``||M - I|| / ||I||``, the relative L2 residual;
- ``noise``: what the noise alone leaves of it, ``sqrt(sum var / sum I**2)``
  (photons and read noise of the :class:`~pipeline.reconstruct.measurement.
  Measurement`; 0 for a noiseless frame);
- ``floor``: the model's floor ``f``, measured at calibration
  (:func:`model_floor`: a frame ``R`` of a known phase against the model's
  image ``M0`` of it, ``f**2 = sum((R - M0)**2 / l) / sum(l)`` with ``l = max(R,
  M0, L)`` the larger light, ``L`` = :data:`DARK_FRACTION` of the brightest
  pixel): the reference frame's (flat), or a curve over the phase's rms
  read at the returned phase's (:meth:`~pipeline.reconstruct.measurement.
  Measurement.floor_at`);
- ``score``: ``sqrt(mean((M - I)**2 / (var + f**2 l mean(l))))`` with
  ``l = max(M, I, L)``: each pixel's difference over what the noise and the
  model's floor allow there, so that a right phase scores about 1, or below
  (exactly 1 in expectation for Poisson noise alone, and for a model error of
  the floor's size alone); ``stagnated``: ``score > SCORE_LIMIT``.

Why per pixel, and why the larger light: a model's error is a small relative
difference where the light is, a wrong phase one of order 1 on many pixels.
The model's error is allowed in proportion to each pixel's light (times the
mean light: a dim pixel's share is its share of the light, not of the
pixels); taking the larger of the model's and the frame's light forgives the
faint light a simulator or a bench puts where the model puts none (halos,
diffraction tails) as much as the converse. A right phase away from flat
leaves more than the flat frame's floor: a model's error grows with the phase
(a pyramid's doubles from flat to 2 rad rms, a Zernike WFS's stays within 30 %),
hence the floor against the phase's rms that a simulated system calibrates
(:attr:`pipeline.system.System.floor`): with it the right phases of the quick
solvers study score at most 1.28 / 1.38 / 1.04 (4-sided, 3-sided pyramid,
ZWFS), its failed frames from 1.73 / 1.77 up (docs/solvers.md); hence the limit.
A phase that explains its frame as well as the model can is
certified even when another phase explains it as well (a Zernike WFS beyond
its range, a saturated pyramid): the certificate checks the data, not the
uniqueness of the answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.atmosphere import pupil_rms
from pipeline.fft import to_host
from pipeline.reconstruct.projectors import Propagation

#: A frame is flagged where its score exceeds this (about 1, or below, where the phase is right).
SCORE_LIMIT = 1.5
#: Dark pixels' light floor, as a fraction of the brightest pixel (the relative difference's scale).
DARK_FRACTION = 1e-3
#: The smallest model floor assumed: no model's image is trusted below 0.1 % of a pixel's light (a model
#: measuring its own frames, noiseless, would otherwise flag its float rounding).
MIN_FLOOR = 1e-3

#: What a store says of a frame's certificate score (``certificate_<solver>``; ``{}``: the phase scored) and of
#: its verdict (``stagnated_<solver>``).
CERTIFICATE_DESCRIPTION = ("the certificate's score of {}: its model image's rms relative difference from the frame "
                           "over what the noise and the model's floor leave (about 1, or below, where the phase is "
                           "right; pipeline.reconstruct.solvers.certificate)")
STAGNATED_DESCRIPTION = ("the certificate's verdict: score above SCORE_LIMIT "
                         "(pipeline.reconstruct.solvers.certificate): a frame the solver did not solve")


@dataclass(frozen=True)
class Certificate:
    """Per (budget, frame): how well the returned phase explains its frame (see the module's docstring).

    Attributes
    ----------
    residual : ndarray, float64, shape (n_budgets, ...)
        ``||M - I|| / ||I||`` over the measured pixels [1].
    noise : ndarray, float64, shape (n_budgets, ...)
        The part of ``residual`` the noise alone leaves [1].
    floor : ndarray, float64, shape (n_budgets, ...)
        The model's floor the score allows for [1]: the measurement's, at the returned phase's rms.
    score : ndarray, float64, shape (n_budgets, ...)
        Each pixel's difference over what the noise and the floor allow, rms [1]: ~1, or below, if right.
    stagnated : ndarray of bool, shape (n_budgets, ...)
        ``score > SCORE_LIMIT``: a frame the solver did not solve.
    """

    residual: np.ndarray
    noise: np.ndarray
    floor: np.ndarray
    score: np.ndarray
    stagnated: np.ndarray

    def _map(self, f) -> "Certificate":
        return Certificate(f(np.asarray(self.residual)), f(np.asarray(self.noise)), f(np.asarray(self.floor)),
                           f(np.asarray(self.score)), f(np.asarray(self.stagnated)))

    def reshape(self, shape) -> "Certificate":
        """The same certificate with its arrays reshaped to ``shape``."""
        return self._map(lambda a: a.reshape(shape))

    def take(self, index) -> "Certificate":
        """The certificate of ``index`` along the leading (budget) axis (an int, or a sequence of them)."""
        return self._map(lambda a: a[index])


def _light(m: np.ndarray, i: np.ndarray) -> np.ndarray:
    light = np.maximum(m, i)
    return np.maximum(light, DARK_FRACTION * float(np.max(light)))


def model_floor(reference: np.ndarray, model_flat: np.ndarray, support: np.ndarray | None = None) -> float:
    """The model's floor in the certificate's metric: the rms relative difference of a reference frame (a flat
    wavefront, measured) and the model's flat image, each scaled to unit sum, over ``support`` (bool)."""
    r, m = np.asarray(reference, np.float64), np.asarray(model_flat, np.float64)
    if support is not None:
        r, m = r[support], m[support]
    r, m = r / r.sum(), m / m.sum()
    light = _light(m, r)
    return float(np.sqrt(np.sum((r - m) ** 2 / light) / np.sum(light)))


def frame_certificate(model_image: np.ndarray, measured: np.ndarray, variance: np.ndarray, floor: float,
                      support: np.ndarray | None = None) -> tuple[float, float, float]:
    """``(residual, noise, score)`` of one frame (model units, shape (N, N)); see the module's docstring."""
    m = np.asarray(model_image, np.float64)
    i = np.asarray(measured, np.float64)
    v = np.asarray(variance, np.float64)
    if support is not None:
        m, i, v = m[support], i[support], v[support]
    d2 = (m - i) ** 2
    i2 = float(np.sum(i * i))
    light = _light(m, i)
    spread = v + max(floor, MIN_FLOOR) ** 2 * light * light.mean()
    return float(np.sqrt(d2.sum() / i2)), float(np.sqrt(v.sum() / i2)), float(np.sqrt(np.mean(d2 / spread)))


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
    a_dev = xp.asarray(a.astype(propagation.det.real.dtype))
    shape = phases.shape[:2]
    out = np.empty((3,) + shape)
    floors = measurement.floor_at(pupil_rms(phases, a > 0))
    for j in range(shape[0]):
        for f in range(shape[1]):
            ph = xp.asarray(np.asarray(phases[j, f], propagation.det.real.dtype))
            e = propagation.forward(a_dev * (xp.cos(ph) + 1j * xp.sin(ph)))
            image = to_host(xp.abs(e) ** 2, xp)
            var = measurement.variance(image, energy, f)
            out[:, j, f] = frame_certificate(image, on_model[f], var, floors[j, f], measurement.support)
    return Certificate(residual=out[0], noise=out[1], floor=floors, score=out[2], stagnated=out[2] > SCORE_LIMIT)


def certify_gs(gs, phases: np.ndarray, measurement) -> Certificate:
    """:func:`certify` through a :class:`~pipeline.reconstruct.gs.GerchbergSaxton`'s model, FFT plan and pupil
    amplitude: ``phases`` (n_budgets, ..., P, P) of ``measurement``'s frames (..., N, N), the certificate's arrays
    (n_budgets, ...)."""
    a = to_host(gs.pupil_amplitude, gs.xp)
    lead = measurement.lead
    p = gs.model.n_pupil
    phases = np.asarray(phases)
    flat = phases.reshape((phases.shape[0], -1, p, p))
    prop = Propagation(gs.model, gs.fft, separable=gs.separable)
    return certify(prop, a, flat, measurement.flat(), gs.energy).reshape((phases.shape[0],) + lead)


__all__ = ["Certificate", "DARK_FRACTION", "MIN_FLOOR", "SCORE_LIMIT", "certify", "certify_gs", "frame_certificate",
           "model_floor"]
