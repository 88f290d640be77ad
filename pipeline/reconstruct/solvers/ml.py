"""``ml``: Poisson maximum a posteriori over the modal coefficients, from a GS hand-off.

Variable: the coefficients ``c`` of the modal basis (the system's Zernike
modes, as the linear reconstructor's), so the phase ``phi = Z c`` is
continuous and needs no unwrapping: noise cannot be spread by an unwrapper,
and none lands outside the modes a modal reconstructor can carry.

Cost: the Poisson negative log-likelihood of the counts (read noise as a
shifted Poisson, :class:`~pipeline.reconstruct.solvers.costs.PoissonCost`) plus
a Gaussian prior on the coefficients::

    C(c) = NLL(n | k |D A e^{i Z c}|**2) + regularisation / 2 * sum_j c_j**2 / s_j**2

with ``s_j**2`` the turbulence's: von Kármán's Zernike variances at the
system's outer scale ``l0_over_d`` (:func:`pipeline.atmosphere.zernike_variances`,
their shape over the modes), scaled to a total of ``prior_rms**2`` [rad**2]:
given, or (``prior_rms=None``, the default) estimated per frame as the
energy of the GS start's coefficients (an empirical-Bayes scale: the
screen's strength, which a sensor's user seldom knows, read off the frame).
The likelihood is in photons and the prior in rad**2, so the prior's
relative weight falls as 1/flux: it matters where the data are poor (low
flux, high orders) and fades at high flux. ``regularisation = 0`` is plain
maximum likelihood; so is a noiseless frame (infinite flux: the
likelihood's weight is infinite against the prior's), whose counts' scale is
then the model's own (it moves no minimiser).

The counts and their scale ``k`` come from the
:class:`~pipeline.reconstruct.measurement.Measurement`: ``k`` = photons /
pupil energy, the photons over the model's whole detector plane, so that a
detector support hiding part of the light leaves the scale right.

Start: GS's estimate after ``h`` iterations (as ``gs_qn``'s hand-off) or after one, unwrapped
and projected on the modes, whichever has the lower cost (two evaluations); then L-BFGS within
the rest of the budget. One cost and gradient is one forward and one back-propagation (one
equivalent) and two products with the (n_modes, pupil pixels) mode matrix.
"""

from __future__ import annotations

import numpy as np

from pipeline.atmosphere import zernike_variances
from pipeline.basis.zernike import radial_order  # noqa: F401 (re-exported)
from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.costs import PoissonCost, PupilPhaseObjective, gs_run_cost
from pipeline.reconstruct.solvers.handoff import check_handoff, handoffs, refine
from pipeline.reconstruct.solvers.solver import Solver


def turbulence_variances(noll, prior_rms: float, l0_over_d: float = np.inf) -> np.ndarray:
    """Prior variances [rad**2] per mode: von Kármán's at outer scale ``l0_over_d`` [D], summing to
    ``prior_rms**2``."""
    v = zernike_variances(noll, 1.0, l0_over_d)
    return prior_rms**2 * v / v.sum()


#: The least prior rms a frame's estimate may give [rad]: a flat frame's start holds only noise.
MIN_PRIOR_RMS = 0.05


def prior_precision(noll, start_c, regularisation: float, prior_rms: float | None,
                    l0_over_d: float = np.inf) -> np.ndarray:
    """The prior's weight per mode, ``regularisation / s_j**2`` [rad**-2]: von Kármán's shape at
    ``l0_over_d``, scaled to ``prior_rms**2``, or (None) to the start's coefficients' energy ``sum(start_c**2)``
    (at least :data:`MIN_PRIOR_RMS` squared)."""
    total = (float(prior_rms) ** 2 if prior_rms is not None
             else max(float(np.sum(np.asarray(start_c, np.float64) ** 2)), MIN_PRIOR_RMS**2))
    return regularisation / turbulence_variances(noll, np.sqrt(total), l0_over_d)


class _ModalObjective:
    """``c -> (C, dC/dc)``: the pupil-phase objective composed with ``phi = Z c`` and the prior."""

    def __init__(self, pixel: PupilPhaseObjective, modes_in: np.ndarray, precision: np.ndarray):
        self.pixel, self.z, self.precision = pixel, modes_in, precision

    def __call__(self, c):
        phi = c.astype(self.z.dtype) @ self.z
        f, g = self.pixel(phi)
        grad = self.z @ g.astype(self.z.dtype)
        return f + 0.5 * float(np.sum(self.precision * c * c)), grad.astype(np.float64) + self.precision * c


class PoissonML(Solver):
    """Poisson MAP over modal coefficients (L-BFGS), started from GS + unwrap projected on the modes."""

    name = "ml"
    variable = "modal coefficients (continuous phase, no unwrapping)"
    unwraps = False
    defaults = {"handoff": 20, "handoff_fraction": 0.8, "memory": 10, "regularisation": 1.0, "prior_rms": None,
                "l0_over_d": np.inf}

    def _check_options(self):
        o = self.options
        if self.basis is None:
            raise ValueError("solver.ml: needs the modal basis (basis=...)")
        if self.basis.n_px != self.model.n_pupil:
            raise ValueError(f"solver.ml: the basis has {self.basis.n_px} px across, the model {self.model.n_pupil}")
        check_handoff(self)
        if not o["regularisation"] >= 0:
            self._refuse("regularisation", "the prior's weight must be >= 0")
        if o["prior_rms"] is not None and not o["prior_rms"] > 0:
            self._refuse("prior_rms", "must be > 0 (rad rms), or null (estimated per frame)")
        if not o["l0_over_d"] > 0:
            self._refuse("l0_over_d", "the prior's outer scale must be > 0 (telescope diameters)")

    def _solve(self, meas, budgets, starts):
        o = self.options
        m, gs = self.model, self.gs
        groups = handoffs(budgets, o["handoff"], o["handoff_fraction"])
        hs = sorted(groups)
        # GS's estimates at 1 and at each hand-off, from one run: the candidate starts.
        at = sorted(set(hs) | {1})
        wrapped = self.gs_phases(meas.for_gs(gs.energy), at, meas.support, starts)
        starts_c = self.basis.project(self.unwrap(wrapped)).astype(np.float64)      # (len(at), B, K)
        prop = Propagation(m, gs.fft, separable=gs.separable)
        pixel = PupilPhaseObjective(prop, np.asarray(gs.pupil_amplitude))
        z = np.ascontiguousarray(self.basis.modes[:, pixel.inside].astype(m.real_dtype))
        on_model = meas.on_model(gs.energy)
        gain = meas.gain(gs.energy)
        out_c = np.zeros((len(budgets), on_model.shape[0], len(self.basis)))
        cost = np.zeros((len(budgets), on_model.shape[0]))
        where = {b: i for i, b in enumerate(budgets)}
        for f in range(on_model.shape[0]):
            noiseless = np.isinf(gain[f])
            # Noiseless: the likelihood's weight is infinite against the prior's, so no prior; the counts'
            # scale does not move the minimiser, so the model's own.
            pixel.cost = (PoissonCost(on_model[f], 1.0, 0.0, meas.support) if noiseless else
                          PoissonCost(on_model[f] * gain[f], gain[f], meas.read_noise, meas.support))
            for h in hs:
                # From the lower cost of GS after h iterations and after one: on noisy frames GS's later
                # iterates carry the noise into wrapped, then unwrapped, low orders; on large phases its
                # first one is far off.
                cands = [starts_c[at.index(h), f]] + ([starts_c[0, f]] if h > 1 else [])
                precision = (np.zeros(len(self.basis)) if noiseless else prior_precision(
                    self.basis.noll, cands[0], o["regularisation"], o["prior_rms"], float(o["l0_over_d"])))
                objective = _ModalObjective(pixel, z, precision)
                for b, (c, s_) in zip(groups[h], refine(objective, h, groups[h], cands, o["memory"])):
                    out_c[where[b], f] = c
                    cost[where[b], f] = gs_run_cost(h) + s_
        phase = self.basis.synthesize(out_c) * (m.pupil > 0)
        return phase.astype(np.float32), cost


__all__ = ["PoissonML", "prior_precision", "turbulence_variances", "radial_order", "MIN_PRIOR_RMS"]
