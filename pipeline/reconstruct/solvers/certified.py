"""``certified``: RAAR judged by its certificate, restarted where it stagnates, then refined by the likelihood.

Per frame, within a budget ``b`` (iteration-equivalents, every part counted):

1. **Escape.** RAAR (:mod:`~pipeline.reconstruct.solvers.raar`) from GS's
   flat-wavefront start within ``first * b`` equivalents (0.8 b), its
   certificate included (:mod:`~pipeline.reconstruct.solvers.certificate`).
2. **Restarts**, while the best estimate so far is flagged and the budget
   allows (``restarts`` at most, each ``first * b`` again): RAAR from the
   model's detector phase of the best estimate scaled by ``1 + stretch``
   (a saturated nPWFS's stagnation point is an underestimate of the phase,
   the paper's section 4.3), then from a deterministic random detector phase
   (a start unrelated to any of the former). The best by the certificate's
   score is kept.
3. **Refinement** with what is left: L-BFGS on the Poisson likelihood of the
   counts (read noise as a shifted Poisson) over the phase of the pupil
   pixels, from the kept estimate (continuous: it is moved continuously, not
   unwrapped again); on a noiseless frame the amplitude cost (the same
   minimiser without noise). Only from a certified estimate (from a flagged
   one the refinement could fit the frame with the wrong phase, and its
   certificate would vouch for it: the flagged estimate is returned as it
   is), and kept only where its certificate's score is no worse.

Its phase is continuous (RAAR's unwrapped), filled on unlit pixels as every
solver's.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.base import (CERTIFICATE_COST, AmplitudeCost, PoissonCost, PupilPhaseObjective,
                                               detector_amplitude)
from pipeline.reconstruct.solvers.certificate import certify_gs
from pipeline.reconstruct.solvers.lbfgs import minimize_within
from pipeline.reconstruct.solvers.raar import RAAR
from pipeline.reconstruct.solvers.solver import Solver

#: The seed of the random restart's detector phase (the same for every frame: deterministic).
RESTART_SEED = 20_241_224


class Certified(Solver):
    """RAAR with certificate-judged restarts, then a likelihood refinement (see the module's docstring)."""

    name = "certified"
    variable = "detector field (RAAR), then pupil-pixel phase (L-BFGS)"
    unwraps = True
    defaults = {"first": 0.8, "restarts": 2, "stretch": 0.5, "memory": 10, "beta": 0.9, "tolerance": 2.0,
                "polish": 5}

    def _check_options(self):
        o = self.options
        if not 0 < o["first"] <= 1:
            self._refuse("first", "the share of the budget of each RAAR run must be in (0, 1]")
        if int(o["restarts"]) != o["restarts"] or o["restarts"] < 0:
            self._refuse("restarts", "must be an integer >= 0")
        if not o["stretch"] >= 0:
            self._refuse("stretch", "the restart's scaling of the best estimate must be >= 0")
        if int(o["memory"]) != o["memory"] or o["memory"] < 1:
            self._refuse("memory", "must be an integer >= 1")
        self.raar = RAAR(self.gs, unwrap=self.unwrap_method,
                         beta=o["beta"], tolerance=o["tolerance"], polish=o["polish"])

    def _solve(self, meas, budgets, starts):
        p = self.model.n_pupil
        out = np.zeros((len(budgets), meas.frames.shape[0], p, p), np.float32)
        cost = np.zeros((len(budgets), meas.frames.shape[0]))
        for f in range(meas.frames.shape[0]):
            one = meas.frame(f)
            for i, b in enumerate(budgets):
                start = None if starts is None else starts[f]
                out[i, f], cost[i, f] = self._frame(one, int(b), start)
        return out, cost

    def _frame(self, one: Measurement, budget: int, start) -> tuple[np.ndarray, float]:
        """(phase (P, P), equivalents spent, the final certificate's excluded) of one frame within ``budget``."""
        o = self.options
        if budget < 2:       # one RAAR run, its certificate the base class's
            sol = self.raar.solve(one, budget, start=start, certify=False)
            return sol.phase[0], float(sol.cost[0])
        # Every RAAR run ends with its own certificate (in its cost); the final one (the base class's) is the
        # last half equivalent.
        left = budget - CERTIFICATE_COST
        run = min(max(1, int(np.floor(o["first"] * budget))), int(np.floor(left)))
        sol = self.raar.solve(one, run, start=start)
        spent = float(sol.cost[0])
        best, score = sol.phase[0], float(sol.certificate.score[0])
        flagged = bool(sol.certificate.stagnated[0])
        for k in range(int(o["restarts"])):
            stretched = k == 0
            if not flagged or left - spent < run + (CERTIFICATE_COST if stretched else 0):
                break
            if stretched:      # the best estimate scaled, through the model: one propagation (half an equivalent)
                restart = np.angle(self.model.detector_field(best * (1.0 + float(o["stretch"]))))
                spent += CERTIFICATE_COST
            else:
                rng = np.random.default_rng(RESTART_SEED + k)
                restart = rng.uniform(-np.pi, np.pi, size=(self.model.n_fft,) * 2)
            sol = self.raar.solve(one, run, start=restart.astype(self.model.real_dtype))
            spent += float(sol.cost[0])
            if float(sol.certificate.score[0]) < score:
                best, score = sol.phase[0], float(sol.certificate.score[0])
                flagged = bool(sol.certificate.stagnated[0])
        evaluations = int(np.floor(left - spent - CERTIFICATE_COST))    # the refinement's certificate too
        if evaluations < 2 or flagged:
            # A flagged estimate is returned as it is: a refinement could fit the frame with the wrong phase
            # (many pixel phases explain one image), and its certificate would then vouch for it.
            return best, spent
        refined, used = self._refine(one, best, evaluations)
        spent += used + CERTIFICATE_COST
        cert = certify_gs(self.gs, refined[None], one)
        return (refined, spent) if float(cert.score[0]) <= score else (best, spent)

    def _refine(self, one: Measurement, phase: np.ndarray, evaluations: int):
        """(phase, evaluations spent) of L-BFGS on the frame's likelihood from ``phase``."""
        gs = self.gs
        prop = Propagation(self.model, gs.fft)
        objective = PupilPhaseObjective(prop, np.asarray(gs.pupil_amplitude))
        gain = float(one.gain(gs.energy))
        if np.isinf(gain):
            frames = one.for_gs(gs.energy)[None]
            objective.cost = AmplitudeCost(detector_amplitude(frames, gs.energy, self.model.real_dtype,
                                                              one.support)[0], one.support)
        else:
            objective.cost = PoissonCost(one.on_model(gs.energy) * gain, gain, one.read_noise, one.support)
        inside = objective.inside
        x0 = np.asarray(phase, np.float64)[inside]
        points, spent = minimize_within(objective, x0, [evaluations], int(self.options["memory"]))
        out = np.zeros(phase.shape, np.float32)
        out[inside] = points[0]
        return out, int(spent[0])


__all__ = ["Certified", "RESTART_SEED"]
