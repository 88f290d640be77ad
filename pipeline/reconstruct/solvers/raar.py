"""``raar``: relaxed averaged alternating reflections (Luke 2005, Inverse Problems 21, 37).

Two constraint sets on the detector field ``x`` (N, N):

- ``M``: the measured modulus, ``P_M(x) = a x / |x|`` on the measured pixels
  (GS's step-4 projection; unmeasured pixels are left free);
- ``S``: fields a pupil of amplitude ``A`` makes, ``P_S(x) = D P_A(D^H x)``
  with ``P_A(psi) = A psi / |psi|`` on the pupil box (GS's steps 2-3; ``D`` is
  unitary, so this is the projection onto ``S``).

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

from pipeline.reconstruct.projectors import AmplitudeConstraint, Propagation
from pipeline.reconstruct.solvers.base import detector_amplitude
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

    def polish(self, budget: int) -> int:
        """GS iterations that end a run of ``budget`` equivalents."""
        return min(int(self.options["polish"]), budget // 5)

    def iterations(self, budget: int) -> int:
        """RAAR iterations of a run of ``budget`` equivalents (before its polish or readout)."""
        g = self.polish(budget)
        return budget - g if g else budget - 1

    def _solve(self, meas, budgets, starts):
        m, gs = self.model, self.gs
        n, p = m.n_fft, m.n_pupil
        k, rd, xp = gs.kernels, m.real_dtype, gs.xp    # on GS's array module: NumPy, or CuPy with GS on the GPU
        host = (lambda a: a) if xp is np else xp.asnumpy
        beta = float(self.options["beta"])
        prop = Propagation(m, gs.fft)
        pupil_c = AmplitudeConstraint(gs.pupil_amplitude, k, shape=(p, p), xp=xp)    # GS's step 3
        support = meas.support
        frames = meas.for_gs(gs.energy)
        amp = detector_amplitude(frames, gs.energy, rd, support)
        gain = meas.gain(gs.energy)
        polish = [self.polish(b) for b in budgets]
        runs = [self.iterations(b) for b in budgets]
        order = np.argsort(runs, kind="stable")
        y = xp.empty((n, n), m.dtype)
        out = np.zeros((len(budgets), frames.shape[0], p, p), np.float32)
        flat_phasor, flat_field = gs.flat_start()
        for f in range(frames.shape[0]):
            lo, hi = (xp.asarray(v) for v in self._band(amp[f], support, gain[f], meas.read_noise))
            phasor = flat_phasor if starts is None else xp.asarray(np.exp(1j * starts[f]).astype(m.dtype))
            x = (xp.asarray(amp[f]) * phasor).astype(m.dtype)
            if support is not None:   # off the support the model's own field, as GS starts
                x = xp.where(xp.asarray(support), x, xp.abs(flat_field) * phasor).astype(m.dtype)
            done = 0
            for i in order:
                for _ in range(runs[i] - done):
                    r = prop.det
                    k.modulus_reflect(x, lo, hi, y, r)          # y = P_M x, r = R_M x
                    box = prop.backward(r)                      # P_S(R_M x) = D P_A D^H (R_M x)
                    k.relax(x, prop.forward(pupil_c.project(box)), y, beta)
                done = max(done, runs[i])
                r = prop.det
                k.modulus_reflect(x, lo, hi, y, r)
                if polish[i]:
                    # From P_M x whole: off the support its own amplitude, not the flat wavefront's.
                    out[i, f] = gs.reconstruct(frames[f], n_iter=polish[i], detector_support=support,
                                               start=host(y) if support is not None else host(xp.angle(y)))
                else:
                    r[...] = y
                    out[i, f] = host(gs.readout(prop.backward(r)))     # GS's readout: global phase removed
        spent = np.asarray(budgets, float) - 0.5          # RAAR's iterations, then a GS run or a readout
        return self.unwrap(out), np.broadcast_to(spent[:, None], out.shape[:2])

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


__all__ = ["RAAR"]
