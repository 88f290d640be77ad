"""``ml``: Poisson maximum a posteriori over the modal coefficients, from a GS hand-off.

Variable: the coefficients ``c`` of the modal basis (the system's Zernike
modes, as the linear reconstructor's), so the phase ``phi = Z c`` is
continuous and needs no unwrapping: noise cannot be spread by an unwrapper,
and none lands outside the modes a modal reconstructor can carry.

Cost: the Poisson negative log-likelihood of the counts (read noise as a
shifted Poisson, :class:`~pipeline.reconstruct.solvers.base.PoissonCost`) plus
a Gaussian prior on the coefficients::

    C(c) = NLL(n | k |D A e^{i Z c}|**2) + regularisation / 2 * sum_j c_j**2 / s_j**2

with ``s_j**2 = prior_rms**2 (n_j + 1)**(-11/3) / sum_k (n_k + 1)**(-11/3)``,
``n_j`` the radial order of mode ``j``: Kolmogorov's large-order scaling of
the Zernike variances (Noll 1976), normalised to a total of ``prior_rms``
[rad rms]. The likelihood is in photons and the prior in rad**2, so the
prior's relative weight falls as 1/flux: it matters where the data are
poor (low flux, high orders) and fades at high flux. ``regularisation = 0``
is plain maximum likelihood; so is a noiseless frame (infinite flux: the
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

from pipeline.reconstruct.projectors import Propagation
from pipeline.reconstruct.solvers.base import PoissonCost, PupilPhaseObjective, gs_run_cost
from pipeline.reconstruct.solvers.handoff import check_handoff, handoffs, refine
from pipeline.reconstruct.solvers.solver import Solver


def radial_order(noll) -> np.ndarray:
    """Radial order ``n`` of Noll indices ``j`` (>= 1): ``n (n + 1) / 2 < j <= (n + 1)(n + 2) / 2``."""
    j = np.asarray(noll, dtype=np.int64)
    n = np.ceil((-3 + np.sqrt(9 + 8 * (j - 1.0))) / 2).astype(np.int64)
    n = np.maximum(n, 0)
    # Guard the float square root at triangular numbers.
    n -= ((n * (n + 1)) // 2 >= j).astype(np.int64)
    n += (((n + 1) * (n + 2)) // 2 < j).astype(np.int64)
    return n


def kolmogorov_variances(noll, prior_rms: float) -> np.ndarray:
    """Prior variances [rad**2] per mode: ``(n + 1)**(-11/3)``, summing to ``prior_rms**2``."""
    v = (radial_order(noll) + 1.0) ** (-11.0 / 3.0)
    return prior_rms**2 * v / v.sum()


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
    defaults = {"handoff": 20, "handoff_fraction": 0.8, "memory": 10, "regularisation": 1.0, "prior_rms": 1.0}

    def _check_options(self):
        o = self.options
        if self.basis is None:
            raise ValueError("solver.ml: needs the modal basis (basis=...)")
        if self.basis.n_px != self.model.n_pupil:
            raise ValueError(f"solver.ml: the basis has {self.basis.n_px} px across, the model {self.model.n_pupil}")
        check_handoff(self)
        if not o["regularisation"] >= 0:
            self._refuse("regularisation", "the prior's weight must be >= 0")
        if not o["prior_rms"] > 0:
            self._refuse("prior_rms", "must be > 0 (rad rms)")

    def _solve(self, meas, budgets, starts):
        o = self.options
        m, gs = self.model, self.gs
        groups = handoffs(budgets, o["handoff"], o["handoff_fraction"])
        hs = sorted(groups)
        # GS's estimates at 1 and at each hand-off, from one run: the candidate starts.
        at = sorted(set(hs) | {1})
        wrapped = self.gs_phases(meas.for_gs(gs.energy), at, meas.support, starts)
        starts_c = self.basis.project(self.unwrap(wrapped)).astype(np.float64)      # (len(at), B, K)
        prop = Propagation(m, gs.fft)
        pixel = PupilPhaseObjective(prop, np.asarray(gs.pupil_amplitude))
        z = np.ascontiguousarray(self.basis.modes[:, pixel.inside].astype(m.real_dtype))
        prior = o["regularisation"] / kolmogorov_variances(self.basis.noll, o["prior_rms"])
        on_model = meas.on_model(gs.energy)
        gain = meas.gain(gs.energy)
        out_c = np.zeros((len(budgets), on_model.shape[0], len(self.basis)))
        cost = np.zeros((len(budgets), on_model.shape[0]))
        where = {b: i for i, b in enumerate(budgets)}
        for f in range(on_model.shape[0]):
            if np.isinf(gain[f]):
                # Noiseless: the likelihood's weight is infinite against the prior's, so no prior; the counts'
                # scale does not move the minimiser, so the model's own.
                pixel.cost = PoissonCost(on_model[f], 1.0, 0.0, meas.support)
                objective = _ModalObjective(pixel, z, np.zeros_like(prior))
            else:
                pixel.cost = PoissonCost(on_model[f] * gain[f], gain[f], meas.read_noise, meas.support)
                objective = _ModalObjective(pixel, z, prior)
            for h in hs:
                # From the lower cost of GS after h iterations and after one: on noisy frames GS's later
                # iterates carry the noise into wrapped, then unwrapped, low orders; on large phases its
                # first one is far off.
                cands = [starts_c[at.index(h), f]] + ([starts_c[0, f]] if h > 1 else [])
                for b, (c, s_) in zip(groups[h], refine(objective, h, groups[h], cands, o["memory"])):
                    out_c[where[b], f] = c
                    cost[where[b], f] = gs_run_cost(h) + s_
        phase = self.basis.synthesize(out_c) * (m.pupil > 0)
        return phase.astype(np.float32), cost


__all__ = ["PoissonML", "kolmogorov_variances", "radial_order"]
