"""``certified``: RAAR judged by its certificate, restarted where it stagnates, then refined by the likelihood.

Per frame, within a budget ``b`` (iteration-equivalents, every part counted):

1. **Escape.** RAAR (:mod:`~pipeline.reconstruct.solvers.raar`) from GS's
   flat-wavefront start, read every ``check * b`` equivalents (0.25 b; a
   read is its readout and its certificate, one equivalent:
   :mod:`~pipeline.reconstruct.solvers.certificate`). A run the certificate
   flags is resumed (:class:`~pipeline.reconstruct.solvers.raar.RaarRun`:
   nothing it did is lost) while its score falls by ``progress`` (10 %) or
   more between reads; a run that stalls, flagged, is **restarted**
   (``restarts`` at most, each read after ``check * b`` again): from the
   model's detector phase of its estimate scaled by ``1 + stretch`` (a
   saturated nPWFS's stagnation point is an underestimate of the phase, the
   paper's section 4.3), then from a deterministic random detector phase. The
   better-scoring run goes on.
2. **Noiseless frame**: the kept run resumed to the whole budget, ended by
   RAAR's GS polish. No refinement: there is no noise to refine for, and a
   refinement would fit the model's own error (a Zernike WFS at 0.1 rad rms:
   interior eps 0.011 -> 0.060 at 25 equivalents, its score lower).
3. **Noisy frame**, once certified: the kept run's polished estimate is
   projected on the modal basis and certified (half an equivalent); where its
   score stays within ``modal_slack`` (5 %) of the estimate's own (or of 1,
   the noise's), ``ml``'s Poisson MAP over the modal coefficients refines it
   with the rest of the budget (:mod:`~pipeline.reconstruct.solvers.ml`: its
   von Kármán prior, scaled to the projection's energy), so that the noise
   stays in the modes a modal reconstructor carries. Otherwise (a frame holding
   phase the modes cannot carry: a real screen's high orders, a bench's) the
   run is resumed to ``first * b`` (0.8 b), read with its polish and
   certified, and L-BFGS on the Poisson likelihood of the counts (read noise as
   a shifted Poisson) over the pupil pixels' phase refines it with the rest.
   A refinement is kept where its certificate's score is no worse. A noisy
   frame still flagged after the escape is not refined (refined, it could fit
   its frame with the wrong phase, and its certificate would vouch for it): its
   run is resumed to the whole budget, as a noiseless frame's.

Its phase is continuous (RAAR's unwrapped), filled on unlit pixels as every
solver's.
"""

from __future__ import annotations

import numpy as np

from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.costs import CERTIFICATE_COST, PoissonCost, PupilPhaseObjective
from pipeline.reconstruct.solvers.certificate import certify_gs
from pipeline.reconstruct.solvers.lbfgs import minimize_within
from pipeline.reconstruct.solvers.ml import _ModalObjective, prior_precision
from pipeline.reconstruct.solvers.raar import RAAR
from pipeline.reconstruct.solvers.solver import Solver

#: The seed of the random restart's detector phase (the same for every frame: deterministic).
RESTART_SEED = 20_241_224


class Certified(Solver):
    """RAAR with certificate-judged restarts, then a likelihood refinement (see the module's docstring)."""

    name = "certified"
    variable = "detector field (RAAR), then modal coefficients or pupil-pixel phase (L-BFGS)"
    unwraps = True
    defaults = {"check": 0.25, "progress": 0.1, "first": 0.8, "restarts": 2, "stretch": 0.5, "memory": 10,
                "beta": 0.9, "tolerance": 2.0, "polish": 5, "modal_slack": 0.05, "regularisation": 1.0,
                "l0_over_d": np.inf}

    def _check_options(self):
        o = self.options
        if not 0 < o["check"] <= 1:
            self._refuse("check", "the share of the budget at which RAAR's certificate is read must be in (0, 1]")
        if not 0 <= o["progress"] < 1:
            self._refuse("progress", "the score's relative fall between reads that is progress must be in [0, 1)")
        if not o["check"] <= o["first"] <= 1:
            self._refuse("first", "RAAR's share of the budget on a noisy frame must be in [check, 1]")
        if int(o["restarts"]) != o["restarts"] or o["restarts"] < 0:
            self._refuse("restarts", "must be an integer >= 0")
        if not o["stretch"] >= 0:
            self._refuse("stretch", "the restart's scaling of the best estimate must be >= 0")
        if int(o["memory"]) != o["memory"] or o["memory"] < 1:
            self._refuse("memory", "must be an integer >= 1")
        if not o["modal_slack"] >= 0:
            self._refuse("modal_slack", "the modal projection's allowed rise of the score must be >= 0")
        if not o["regularisation"] >= 0:
            self._refuse("regularisation", "the modal prior's weight must be >= 0")
        if not o["l0_over_d"] > 0:
            self._refuse("l0_over_d", "the modal prior's outer scale must be > 0 (telescope diameters)")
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
        if budget < 3:       # one RAAR run, its certificate the base class's
            sol = self.raar.solve(one, budget, start=start, certify=False)
            return sol.phase[0], float(sol.cost[0])
        left = budget - CERTIFICATE_COST          # the base class's certificate of the returned phase
        check = max(2, int(np.floor(o["check"] * budget)))
        spent = 0.0

        def reading(run, start_score=None):
            """The run advanced to its next read (``check`` equivalents with its readout and certificate)."""
            run.advance(check - 1)
            phase, cert = self._read(run, one, 0)
            return {"run": run, "phase": phase, "score": float(cert.score[0]), "flagged": bool(cert.stagnated[0]),
                    "before": start_score}

        kept = reading(self.raar.begin(one, start))
        spent += check
        restarts = 0
        while kept["flagged"]:
            stalled = kept["before"] is not None and kept["score"] > (1 - float(o["progress"])) * kept["before"]
            if stalled and restarts < int(o["restarts"]):
                stretched = restarts == 0
                if left - spent < check + (CERTIFICATE_COST if stretched else 0):
                    break
                if stretched:  # the best estimate scaled, through the model: one propagation (half an equivalent)
                    restart = np.angle(self.model.detector_field(kept["phase"] * (1.0 + float(o["stretch"]))))
                    spent += CERTIFICATE_COST
                else:
                    restart = np.random.default_rng(RESTART_SEED + restarts).uniform(
                        -np.pi, np.pi, size=(self.model.n_fft,) * 2)
                restarts += 1
                other = reading(self.raar.begin(one, restart.astype(self.model.real_dtype)))
                spent += check
                # The better one goes on; the stalled one, kept, is no more resumed unless it stays the better.
                kept = other if other["score"] < kept["score"] else {**kept, "before": None}
                continue
            if stalled or left - spent < check:
                break
            kept = reading(kept["run"], kept["score"])    # still improving: resumed
            spent += check
        best_run, best, score, flagged = kept["run"], kept["phase"], kept["score"], kept["flagged"]
        noisy = np.isfinite(float(one.gain(self.gs.energy)))
        polish = self.raar.polish(budget)
        read = polish - 0.5 if polish else 0.5
        if noisy and not flagged and self.basis is not None and left - spent >= read + 2 * CERTIFICATE_COST + 1:
            # Escaped, on a frame whose estimate the modes carry: the rest of the budget to the modal MAP, from
            # the run's polished estimate (GS's iterations settle the noise band's drift: RAAR's readout at 1e4
            # photons is biased).
            best = self.raar.unwrap(best_run.estimate(polish)[None])[0]
            spent += read
            c0 = self.basis.project(best)
            projected = (self.basis.synthesize(c0) * (self.model.pupil > 0)).astype(np.float32)
            cert = certify_gs(self.gs, projected[None], one)
            spent += CERTIFICATE_COST
            if float(cert.score[0]) <= max(score, 1.0) * (1 + float(o["modal_slack"])):
                evaluations = int(np.floor(left - spent - CERTIFICATE_COST))    # the refinement's certificate too
                if evaluations < 1:
                    return projected, spent
                refined, used = self._refine_modal(one, c0, evaluations)
                return self._kept(one, projected, float(cert.score[0]), refined, spent + used + CERTIFICATE_COST)
        # The kept run resumed: to the whole budget on a noiseless frame (no refinement: it would fit the model's
        # own error) or a flagged one (no refinement from a flagged estimate: RAAR has it all), to first * b on a
        # certified noisy one; read with RAAR's polish (its GS iterations, the last without its propagation:
        # polish - 1/2) or its readout (1/2).
        final = not noisy or flagged
        end = left if final else float(np.floor(o["first"] * budget))
        more = int(np.floor(end - spent - read - (0 if final else CERTIFICATE_COST)))
        if more >= 1 or (flagged and more >= 0):      # a flagged run is read again even unadvanced: polished
            best_run.advance(max(more, 0))
            spent += max(more, 0) + read
            if final:
                return self.raar.unwrap(best_run.estimate(polish)[None])[0], spent
            best, cert = self._read(best_run, one, polish)
            spent += CERTIFICATE_COST
            score, flagged = float(cert.score[0]), bool(cert.stagnated[0])
        evaluations = int(np.floor(left - spent - CERTIFICATE_COST))    # the refinement's certificate too
        if evaluations < 2 or flagged or not noisy:
            # A flagged estimate is returned as it is: a refinement could fit the frame with the wrong phase
            # (many pixel phases explain one image), and its certificate would then vouch for it. A noiseless
            # frame has no noise to refine for: there a refinement fits the model's own error, lowering the score
            # while the phase moves away (docs/solvers.md).
            return best, spent
        refined, used = self._refine(one, best, evaluations)
        return self._kept(one, best, score, refined, spent + used + CERTIFICATE_COST)

    def _read(self, run, one: Measurement, polish: int):
        """(unwrapped phase, its certificate) of a run's estimate (``polish`` GS iterations, or its readout)."""
        phase = self.raar.unwrap(run.estimate(polish)[None])[0]
        return phase, certify_gs(self.gs, phase[None], one)

    def _kept(self, one, best, score, refined, spent):
        """(the refinement where its certificate's score is no worse than ``score``, else ``best``; spent)."""
        cert = certify_gs(self.gs, refined[None], one)
        return (refined, spent) if float(cert.score[0]) <= score else (best, spent)

    def _objective(self, one: Measurement) -> PupilPhaseObjective:
        """The frame's Poisson likelihood (read noise as a shifted Poisson) over the pupil pixels' phase."""
        gs = self.gs
        prop = Propagation(self.model, gs.fft, separable=gs.separable)
        objective = PupilPhaseObjective(prop, np.asarray(gs.pupil_amplitude))
        gain = float(one.gain(gs.energy))
        objective.cost = PoissonCost(one.on_model(gs.energy) * gain, gain, one.read_noise, one.support)
        return objective

    def _refine_modal(self, one: Measurement, c0: np.ndarray, evaluations: int):
        """(phase, evaluations spent) of ``ml``'s Poisson MAP over the modal coefficients from ``c0``."""
        o = self.options
        pixel = self._objective(one)
        z = np.ascontiguousarray(self.basis.modes[:, pixel.inside].astype(self.model.real_dtype))
        precision = prior_precision(self.basis.noll, c0, o["regularisation"], None, float(o["l0_over_d"]))
        points, spent = minimize_within(_ModalObjective(pixel, z, precision), np.asarray(c0, np.float64),
                                        [evaluations], int(o["memory"]))
        phase = self.basis.synthesize(points[0]) * (self.model.pupil > 0)
        return phase.astype(np.float32), int(spent[0])

    def _refine(self, one: Measurement, phase: np.ndarray, evaluations: int):
        """(phase, evaluations spent) of L-BFGS on the frame's Poisson likelihood from ``phase``."""
        objective = self._objective(one)
        inside = objective.inside
        x0 = np.asarray(phase, np.float64)[inside]
        points, spent = minimize_within(objective, x0, [evaluations], int(self.options["memory"]))
        out = np.zeros(phase.shape, np.float32)
        out[inside] = points[0]
        return out, int(spent[0])


__all__ = ["Certified", "RESTART_SEED"]
