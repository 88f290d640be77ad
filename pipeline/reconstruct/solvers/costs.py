"""What every solver shares: budgets in iteration-equivalents, the data costs and the objective through GS's
pruned propagation (:class:`pipeline.reconstruct.projectors.Propagation`).

Cost unit. One GS iteration is four FFTs of the model's length (the paper's
count); an **iteration-equivalent** is four such FFTs, whatever a solver does
with them. One evaluation of a data cost and its gradient is one forward
propagation (two FFTs) and one back-propagation (two FFTs): one equivalent,
on the same pruned transforms as GS (:meth:`pipeline.fft.FFT2.forward_padded`,
:meth:`~pipeline.fft.FFT2.inverse_cropped`).

Gradients. A detector field ``E = D psi`` with ``psi = A exp(i phi)`` on the
pupil box and ``D`` the unitary IFFT * m * FFT. For a real cost ``C(|E|**2)``
with ``g = dC/dI`` per detector pixel,

    dC/dphi = Im(conj(psi) * D^H(2 g E))

on the pupil pixels. The data costs below write ``2 g E`` over ``E`` in place
(the "residual field"), so a cost and its gradient is: forward, residual,
backward, one product on the pupil.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.kernels import kernels as _kernels
from pipeline.reconstruct.gs import detector_amplitudes
from pipeline.reconstruct.projectors import Propagation

#: FFTs of the model's length in one iteration-equivalent (one GS iteration).
FFTS_PER_EQUIVALENT = 4
#: Equivalents of the certificate's propagation of a returned phase (two FFTs).
CERTIFICATE_COST = 0.5


def gs_run_cost(iterations: int) -> float:
    """Equivalents of a GS run to its estimate of iteration ``k``: ``k`` back-propagations and the ``k - 1``
    propagations between them (the estimate is step 2's: the last iteration's propagation is not run)."""
    return float(iterations) - 0.5


@dataclass(frozen=True)
class Solution:
    """A solver's result at each requested budget.

    Attributes
    ----------
    phase : ndarray, float32, shape (n_budgets, ..., P, P)
        Pupil phase [rad]: continuous (unwrapped where the solver's variable is
        a wrapped phase), filled harmonically on unlit pixels of the pupil's
        footprint, zero outside it; piston free is not implied.
    cost : ndarray, float64, shape (n_budgets, ...)
        Iteration-equivalents spent per frame: the FFTs of the model's length a
        run to that budget alone performs, over 4, the certificate's included
        (never above the budget; below it where a solver stopped first).
    budgets : tuple of int
        The budgets, increasing, in iteration-equivalents.
    certificate : Certificate, optional
        Per budget and frame (:mod:`pipeline.reconstruct.solvers.certificate`); None when not asked for.
    """

    phase: np.ndarray
    cost: np.ndarray
    budgets: tuple
    certificate: object = None


def check_budgets(budgets) -> list[int]:
    """Budgets as sorted distinct integers >= 1 (iteration-equivalents); a ``ValueError`` naming ``budget`` else."""
    if np.ndim(budgets) == 0:
        budgets = [budgets]
    out = []
    for b in budgets:
        if isinstance(b, bool) or not np.isfinite(float(b)) or int(b) != float(b) or int(b) < 1:
            raise ValueError(f"budget: iteration-equivalents must be integers >= 1, got {b!r}")
        out.append(int(b))
    if not out:
        raise ValueError("budget: needs at least one budget")
    return sorted(set(out))


def detector_amplitude(images: np.ndarray, energy: float, dtype, support=None) -> np.ndarray:
    """GS's detector amplitude of ``images`` (:func:`pipeline.reconstruct.gs.detector_amplitudes`)."""
    return detector_amplitudes(images, energy, dtype, None if support is None else np.asarray(support, bool))


class AmplitudeCost:
    """``C = 1/2 sum (|E| - a)**2`` over the measured pixels (the amplitude cost of phase retrieval).

    Its residual field is ``E - a E / |E|``: the field minus its GS detector
    projection, zero where ``|E| = 0`` or off the support.

    Parameters
    ----------
    amplitude : ndarray, shape (N, N)
        Measured detector amplitude ``a`` (model units: sum of ``a**2`` is the pupil energy).
    support : ndarray of bool, shape (N, N), optional
        Measured pixels; elsewhere the cost is zero.
    kernels : optional
        The elementwise implementation (:func:`pipeline.kernels.kernels`); default ``auto``'s.
    """

    def __init__(self, amplitude, support=None, kernels=None):
        self.a = np.asarray(amplitude)
        self.support = None if support is None else np.asarray(support, bool)
        self.k = _kernels() if kernels is None else kernels
        self._work = np.empty(self.a.shape, self.a.dtype)

    def residual(self, e) -> float:
        """``C`` at the field ``e``; ``e`` becomes its residual field ``2 (dC/dI) e`` (in place)."""
        return self.k.amplitude_residual(e, self.a, self.support, self._work)


class PoissonCost:
    """Poisson negative log-likelihood of photon counts, as a deviance (0 at a perfect fit).

    The model counts are ``mu = k |E|**2`` with ``k = photons / energy``; read
    noise of ``sigma`` e- rms enters as the shifted-Poisson approximation
    (counts and model both shifted by ``sigma**2``)::

        C = sum  mu + s - (n + s) + (n + s) log((n + s) / (mu + s)),   s = sigma**2

    Parameters
    ----------
    counts : ndarray, shape (N, N)
        Measured counts ``n`` (photo-electrons; negative values allowed with read noise).
    scale : float
        ``k``: counts per unit of model intensity (photons / pupil energy).
    read_noise : float
        e- rms per pixel.
    support : ndarray of bool, optional
        Measured pixels.
    kernels : optional
        The elementwise implementation; default ``auto``'s.
    """

    def __init__(self, counts, scale: float, read_noise: float = 0.0, support=None, kernels=None):
        s = float(read_noise) ** 2
        self.k = float(scale)
        # A pixel's shifted count must stay >= 0 for the log: without read noise counts are >= 0.
        self.ns = np.maximum(np.asarray(counts, dtype=np.float64) + s, 0.0)
        self.s = s
        self.support = None if support is None else np.asarray(support, bool)
        self.kernels = _kernels() if kernels is None else kernels
        self._work = (np.empty(self.ns.shape), np.empty(self.ns.shape))

    def residual(self, e) -> float:
        """``C`` at the field ``e``; ``e`` becomes its residual field ``2 (dC/dI) e`` (in place)."""
        return self.kernels.poisson_residual(e, self.ns, self.k, self.s, self.support, self._work)


class PupilPhaseObjective:
    """A data cost and its gradient over the phase of the pupil pixels (one iteration-equivalent a call).

    Parameters
    ----------
    propagation : Propagation
    amplitude : ndarray, shape (P, P)
        Pupil amplitude ``A``; the variable is the phase where ``A > 0``.
    cost : AmplitudeCost or PoissonCost
        Reset per frame through :attr:`cost`.
    """

    def __init__(self, propagation: Propagation, amplitude: np.ndarray, cost=None):
        self.prop = propagation
        self.inside = np.asarray(amplitude) > 0
        self.a_in = np.asarray(amplitude)[self.inside]
        self.box = np.zeros(self.inside.shape, propagation.det.dtype)
        self.cost = cost

    def field(self, phi_in: np.ndarray) -> np.ndarray:
        """The pupil box ``A exp(i phi)`` for phases of the pupil pixels (written into a kept buffer)."""
        rd = self.a_in.dtype
        ph = np.asarray(phi_in).astype(rd, copy=False)
        self.box[self.inside] = self.a_in * (np.cos(ph) + 1j * np.sin(ph))
        return self.box

    def __call__(self, phi_in: np.ndarray) -> tuple[float, np.ndarray]:
        """``(C, dC/dphi)`` at the pupil-pixel phases ``phi_in`` [rad] (float64 gradient, per rad)."""
        box = self.field(phi_in)
        psi = box[self.inside].copy()
        e = self.prop.forward(box)
        c = self.cost.residual(e)
        b = self.prop.backward(e, adjoint=True)[self.inside]
        grad = psi.real.astype(np.float64) * b.imag - psi.imag.astype(np.float64) * b.real
        return c, grad


__all__ = ["AmplitudeCost", "CERTIFICATE_COST", "FFTS_PER_EQUIVALENT", "PoissonCost", "PupilPhaseObjective",
           "Solution", "check_budgets", "detector_amplitude", "gs_run_cost"]
