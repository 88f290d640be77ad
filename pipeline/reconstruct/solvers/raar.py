"""``raar``: relaxed averaged alternating reflections (Luke 2005, Inverse Problems 21, 37).

Two constraint sets on the detector field ``x`` (N, N):

- ``M``: the measured modulus, ``P_M(x) = a x / |x|`` on the measured pixels
  (GS's step-4 projection; unmeasured pixels are left free);
- ``S``: fields a pupil of amplitude ``A`` makes, ``P_S(x) = D P_A(D^H x)``
  with ``P_A(psi) = A psi / |psi|`` on the pupil box (GS's steps 2-3; ``D`` is
  unitary, so this is the projection onto ``S``). A mask that is not unitary
  (an area-sampled Zernike dot's rim passes ``|m| < 1`` on a few focal pixels)
  goes back through ``D^-1`` (:func:`~pipeline.optics.sensor.mask_inverse`):
  ``D P_A D^-1`` is then still a projection onto ``S`` (idempotent, the nearest
  point in the norm ``||D^-1 x||``), as long as ``D^-1`` is the inverse, i.e.
  ``|m| >= MASK_FLOOR`` everywhere; a mask below it (a pi-dot's rim, whose
  sub-pixels' phasors cancel) is refused. The Euclidean projection, through the
  unitary completion of ``m`` by the light it loses, converges more slowly
  (docs/solvers.md).

RAAR iterates ``x <- beta/2 (R_S R_M + I) x + (1 - beta) P_M x`` with
``R = 2 P - I``, i.e. ``x <- beta (x + P_S(2 P_M x - x)) + (1 - 2 beta) P_M x``:
one ``P_S`` (four FFTs: one iteration-equivalent) per iteration. ``beta = 1``
is Douglas–Rachford (HIO's form without support); ``beta -> 0`` tends to GS.
The relaxation lets the iterate leave the stagnation points of the plain
alternating projection (GS) while staying attracted to consistent fields.

Noise. With photon noise the two sets do not intersect and the reflections
carry the noise around, so that RAAR drifts off a noisy frame. Two guards,
both on by default:

- ``tolerance``: ``P_M`` moves ``|x|`` only into the band ``a +- t``, with ``t``
  ``tolerance`` standard deviations of the measured amplitude (the square root
  of a Poisson count has a standard deviation of 1/2, read noise adds
  ``sigma**2 / (4 n)`` to its variance), from the measurement's flux; a
  noiseless frame has no band (the exact projection), as has ``0``;
- ``polish``: the last ``g = min(polish, budget // 5)`` equivalents are GS
  iterations from ``P_M(x)`` (error reduction settles where RAAR keeps moving).

Variable: the detector field; the estimate is the pupil phase of
``D^H P_M(x)`` (a back-propagation: half an equivalent) or of GS's polish,
unwrapped. The first iterate is GS's: ``a`` times the flat wavefront's
detector phase (or the warm start). Budget ``b`` is ``b - g`` RAAR iterations
then the ``g`` GS iterations (whose last skips its propagation: half an
equivalent), or without a polish ``b - 1`` iterations and the readout: both
``b - 1/2`` equivalents, the last half left for the certificate's propagation.
"""

from __future__ import annotations

import numpy as np

from pipeline.fft import to_host
from pipeline.optics.sensor import MASK_FLOOR
from pipeline.reconstruct.projectors import AmplitudeConstraint, Propagation
from pipeline.reconstruct.solvers.costs import detector_amplitude
from pipeline.reconstruct.solvers.solver import Solver


class RAAR(Solver):
    """RAAR with the pupil amplitude and the detector modulus as its constraints."""

    name = "raar"
    variable = "detector field (estimate: its pupil phase, wrapped)"
    unwraps = True
    defaults = {"beta": 0.9, "tolerance": 2.0, "polish": 5}

    def _check_options(self):
        o = self.options
        if not 0 < o["beta"] <= 1:
            self._refuse("beta", "the relaxation must be in (0, 1]")
        if not o["tolerance"] >= 0:
            self._refuse("tolerance", "the modulus band must be >= 0 standard deviations")
        if int(o["polish"]) != o["polish"] or o["polish"] < 0:
            self._refuse("polish", "GS iterations after RAAR must be an integer >= 0")
        least = float(np.sqrt(np.min(self.model.mask_field.real.astype(np.float64) ** 2
                                     + self.model.mask_field.imag.astype(np.float64) ** 2)))
        if least < MASK_FLOOR:
            raise ValueError(f"solver.{self.name}: the mask passes {least:.3g} of the field on some focal pixel, "
                             f"below MASK_FLOOR = {MASK_FLOOR}: D P_A D^-1 is no projection there; use gs or ml")

    def polish(self, budget: int) -> int:
        """GS iterations that end a run of ``budget`` equivalents."""
        return min(int(self.options["polish"]), budget // 5)

    def iterations(self, budget: int) -> int:
        """RAAR iterations of a run of ``budget`` equivalents (before its polish or readout)."""
        g = self.polish(budget)
        return budget - g if g else budget - 1

    def _solve(self, meas, budgets, starts):
        polish = [self.polish(b) for b in budgets]
        runs = [self.iterations(b) for b in budgets]
        order = np.argsort(runs, kind="stable")
        p = self.model.n_pupil
        out = np.zeros((len(budgets), meas.frames.shape[0], p, p), np.float32)
        for f in range(meas.frames.shape[0]):
            run = self.begin(meas.frame(f), None if starts is None else starts[f])
            for i in order:
                run.advance(runs[i] - run.iterations)
                out[i, f] = run.estimate(polish[i])
        spent = np.asarray(budgets, float) - 0.5          # RAAR's iterations, then a GS run or a readout
        return self.unwrap(out), np.broadcast_to(spent[:, None], out.shape[:2])

    def begin(self, one, start=None) -> "RaarRun":
        """The iterate of a measurement of one frame ``one`` at GS's start (or the detector phase ``start``),
        advanced and read on demand (:class:`RaarRun`)."""
        return RaarRun(self, one, start)

    def _band(self, amp, sup, gain, read_noise):
        """``(lo, hi)``: the modulus band ``P_M`` projects into (the measured amplitude +- the tolerance)."""
        t = float(self.options["tolerance"])
        if t > 0 and np.isfinite(gain):
            # sqrt of a count n with variance n + sigma**2: std sqrt(1 + sigma**2 / n) / 2, in model units.
            n = np.maximum(amp.astype(np.float64) ** 2 * gain, 1.0)
            t = t * 0.5 * np.sqrt((1.0 + read_noise**2 / n) / gain)
        else:
            t = 0.0
        lo, hi = np.maximum(amp - t, 0).astype(amp.dtype), (amp + t).astype(amp.dtype)
        if sup is not None:
            lo[~sup], hi[~sup] = 0, np.inf
        return lo, hi


class RaarRun:
    """One frame's RAAR iterate: :meth:`advance` it by iterations, read it at any point (:meth:`estimate`), then
    advance it further; what ``raar`` does to every budget of one run, and what ``certified`` resumes.

    Costs [iteration-equivalents]: an iteration is 1; an estimate ``polish - 1/2`` (its GS iterations, the last
    without its propagation) or, without a polish, 1/2 (the readout's back-propagation). The iterate is left as
    it was by an estimate.
    """

    def __init__(self, raar: RAAR, one, start=None):
        m, gs = raar.model, raar.gs
        n, p = m.n_fft, m.n_pupil
        self.gs, self.k, self.xp = gs, gs.kernels, gs.xp   # on GS's array module: NumPy, or CuPy on the GPU
        self.beta = float(raar.options["beta"])
        self.prop = Propagation(m, gs.fft, separable=gs.separable)
        self.pupil_c = AmplitudeConstraint(gs.pupil_amplitude, self.k, shape=(p, p), xp=self.xp)   # GS's step 3
        xp = self.xp
        self.support = one.support
        self.frame = one.for_gs(gs.energy)
        amp = detector_amplitude(self.frame, gs.energy, m.real_dtype, self.support)
        self.lo, self.hi = (xp.asarray(v) for v in raar._band(amp, self.support, float(one.gain(gs.energy)),
                                                              one.read_noise))
        flat_phasor, flat_field = gs.flat_start()
        phasor = flat_phasor if start is None else xp.asarray(np.exp(1j * start).astype(m.dtype))
        x = (xp.asarray(amp) * phasor).astype(m.dtype)
        if self.support is not None:   # off the support the model's own field, as GS starts
            x = xp.where(xp.asarray(self.support), x, xp.abs(flat_field) * phasor).astype(m.dtype)
        self.x, self.y = x, xp.empty((n, n), m.dtype)
        self.iterations = 0

    def advance(self, n: int) -> None:
        """``n`` RAAR iterations (``n`` equivalents)."""
        k, prop, x, y = self.k, self.prop, self.x, self.y
        for _ in range(int(n)):
            r = prop.det
            k.modulus_reflect(x, self.lo, self.hi, y, r)          # y = P_M x, r = R_M x
            box = prop.backward(r)                                # P_S(R_M x) = D P_A D^H (R_M x)
            k.relax(x, prop.forward(self.pupil_c.project(box)), y, self.beta)
        self.iterations += int(max(n, 0))

    def estimate(self, polish: int) -> np.ndarray:
        """The wrapped pupil phase (P, P) of ``P_M x``: ``polish`` GS iterations from it, or (0) its readout."""
        xp, gs = self.xp, self.gs
        r = self.prop.det
        self.k.modulus_reflect(self.x, self.lo, self.hi, self.y, r)
        if polish:
            # From P_M x whole: off the support its own amplitude, not the flat wavefront's.
            y = self.y
            return gs.reconstruct(self.frame, n_iter=int(polish), detector_support=self.support,
                                  start=to_host(y if self.support is not None else xp.angle(y), xp))
        r[...] = self.y
        return to_host(gs.readout(self.prop.backward(r)), xp)     # GS's readout: global phase removed


__all__ = ["RAAR", "RaarRun"]
