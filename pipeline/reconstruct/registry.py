"""Every reconstructor by name: what it needs, the masks it works with, what it returns, and how it runs.

A study, bench replay or loop lists names; :func:`check_names` refuses an
unknown one, or one its mask has not, in one line naming the config key;
:func:`reconstruct` runs the named reconstructors on a
:class:`~pipeline.system.System` and returns, per name, a
:class:`Reconstruction`: the pupil phase (or, for the modal reconstructors,
their coefficients, from which the phase is synthesised on demand) at each
budget. A reconstructor added here is known to every study that takes
``study.reconstructors``.

==============  ==========================  ============  ===========  =========================
name            method                      masks         budgeted     native output
==============  ==========================  ============  ===========  =========================
``linear``      interaction-matrix inverse  every         no           modal coefficients
``modulated``   the modulated PWFS's        pyramid(3)    no           modal coefficients
``analytic``    N'Diaye et al. 2013         zernike       no           pupil phase
``gs``          the paper's GS              every         iterations   wrapped pupil phase
``gs_unwrap``   GS, then unwrapping         every         iterations   pupil phase
``gs_qn`` ...   the solvers beyond GS       every         equivalents  pupil phase
==============  ==========================  ============  ===========  =========================

(the solvers: every name of :data:`pipeline.reconstruct.solvers.SOLVERS` but
``gs``, whose solver is ``gs_unwrap`` here). A budgeted name may carry its
budget: ``gs_unwrap_25``, ``raar_200`` (:func:`parse`).

Precision: a phase is returned in the precision its method computes it in
(GS and the solvers: the model's real precision, float32 by default; the
unwrapping, the analytic formula and the modal syntheses: float64), so that
no stored number moves with the registry; a consumer that needs one
precision casts once, where it stores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.reconstruct.fill import fill_unlit
from pipeline.reconstruct.measurement import Measurement, as_measurement
from pipeline.reconstruct.solvers import SOLVERS
from pipeline.reconstruct.solvers.costs import CERTIFICATE_COST, gs_run_cost
from pipeline.reconstruct.solvers.certificate import Certificate, certify_gs
from pipeline.reconstruct.unwrap import unwrap_phase


@dataclass(frozen=True)
class Reconstructor:
    """One entry of :data:`RECONSTRUCTORS`.

    Attributes
    ----------
    name : str
    description : str
    masks : tuple of str, optional
        The mask kinds it works with; None: every mask.
    budgeted : bool
        Whether it takes a budget (GS iterations, a solver's iteration-equivalents: the same unit).
    modal : bool
        Its native output is modal coefficients (else a pupil phase).
    needs : str, optional
        The part of the system it needs beyond the model: ``"linear"``, ``"modulated"`` (the modulated
        sensor, its matrix and its own images), ``"analytic"``.
    """

    name: str
    description: str
    masks: tuple | None = None
    budgeted: bool = False
    modal: bool = False
    needs: str | None = None

    def supports(self, kind: str) -> bool:
        """Whether the ``kind`` mask has this reconstructor."""
        return self.masks is None or kind in self.masks


#: The solvers beyond the paper's GS, by name (budgeted in iteration-equivalents).
SOLVER_NAMES = tuple(name for name in SOLVERS if name != "gs")

RECONSTRUCTORS = {r.name: r for r in (
    Reconstructor("linear", "the linear reconstructor (interaction-matrix pseudo-inverse)", modal=True,
                  needs="linear"),
    Reconstructor("modulated", "the modulated PWFS's linear reconstructor, on its own images",
                  masks=("pyramid", "pyramid3"), modal=True, needs="modulated"),
    Reconstructor("analytic", "the ZWFS's analytic formula (N'Diaye et al. 2013)", masks=("zernike",),
                  needs="analytic"),
    Reconstructor("gs", "the paper's GS, its wrapped phase", budgeted=True),
    Reconstructor("gs_unwrap", "the paper's GS, then unwrapping", budgeted=True),
    *(Reconstructor(name, f"the {name} solver (docs/solvers.md)", budgeted=True) for name in SOLVER_NAMES),
)}


def parse(name: str) -> tuple[str, int | None]:
    """``(reconstructor, budget)`` of a name: ``"raar_25"`` -> ``("raar", 25)``, ``"linear"`` -> ``("linear",
    None)``; a ``ValueError`` for a name that is neither a reconstructor nor a budgeted one with a budget."""
    name = str(name)
    if name in RECONSTRUCTORS:
        return name, None
    head, _, tail = name.rpartition("_")
    if head in RECONSTRUCTORS and RECONSTRUCTORS[head].budgeted and tail.isdigit() and int(tail) >= 1:
        return head, int(tail)
    raise ValueError(f"unknown reconstructor {name!r}")


def check_names(names, kind: str | None = None, key: str = "study.reconstructors", allowed=None,
                with_budget: bool | None = False) -> None:
    """Refuse, in one line naming ``key``, a repeated or unknown name, or one the ``kind`` mask has not.

    Parameters
    ----------
    allowed : sequence of str, optional
        The reconstructors this caller runs (default: all).
    with_budget : bool or None
        ``False``: plain names (``raar``); ``True``: budgeted ones carry their budget (``raar_25``,
        ``gs_unwrap_200``) and the others none; ``None``: either.
    """
    names = [str(n) for n in names]
    if not names or len(set(names)) != len(names):
        raise ValueError(f"{key}: needs distinct reconstructors")
    allowed = list(RECONSTRUCTORS) if allowed is None else list(allowed)
    for n in names:
        try:
            base, budget = parse(n)
        except ValueError:
            base, budget = None, None
        budgeted = base is not None and RECONSTRUCTORS[base].budgeted
        ok = base in allowed and (with_budget is None or (budget is not None) == (with_budget and budgeted))
        if not ok:
            choices = [f"{a}_<budget>" if with_budget and RECONSTRUCTORS[a].budgeted else a for a in allowed]
            raise ValueError(f"{key}: unknown {n!r}; choose from {choices}")
        r = RECONSTRUCTORS[base]
        if kind is not None and not r.supports(kind):
            raise ValueError(f"{key}: the {base!r} reconstructor needs a {' or '.join(r.masks)} mask, "
                             f"not system.mask.kind={kind!r}")


@dataclass
class Reconstruction:
    """What one reconstructor returned for a batch of images.

    Attributes
    ----------
    name : str
    budgets : tuple of int, optional
        The budgets of the leading axis (None: not budgeted, a leading axis of length 1).
    phase : ndarray, shape (n_budgets, ..., P, P), optional
        Pupil phase [rad], zero outside the pupil (the native output of the phase reconstructors).
    coefficients : ndarray, shape (n_budgets, ..., K), optional
        Modal coefficients [rad rms] (the native output of the modal ones).
    cost : ndarray, shape (n_budgets, ...), optional
        Iteration-equivalents spent (budgeted reconstructors), the certificate's included.
    certificate : Certificate, optional
        Per budget and frame (budgeted reconstructors: :mod:`pipeline.reconstruct.solvers.certificate`).
    """

    name: str
    budgets: tuple | None
    phase: np.ndarray | None = None
    coefficients: np.ndarray | None = None
    cost: np.ndarray | None = None
    certificate: Certificate | None = None

    def index(self, budget: int | None) -> int:
        """The leading-axis index of ``budget`` (None: the only one)."""
        if self.budgets is None or budget is None:
            return 0
        if int(budget) not in self.budgets:
            raise ValueError(f"budget: {self.name} ran at {list(self.budgets)}, not {budget}")
        return self.budgets.index(int(budget))

    def pupil(self, basis, budget: int | None = None) -> np.ndarray:
        """The pupil phase at ``budget`` (synthesised from ``basis`` for a modal reconstructor)."""
        i = self.index(budget)
        return self.phase[i] if self.phase is not None else basis.synthesize(self.coefficients[i])

    def modal(self, basis, budget: int | None = None) -> np.ndarray:
        """The modal coefficients at ``budget`` (projected on ``basis`` for a phase reconstructor)."""
        i = self.index(budget)
        return self.coefficients[i] if self.coefficients is not None else basis.project(self.phase[i])


def reconstruct(system, names, measurement: Measurement, budgets=None,
                modulated_images=None) -> dict[str, Reconstruction]:
    """Run each of ``names`` on a measurement's frames.

    Parameters
    ----------
    system : pipeline.system.System
        Its model, GS, solvers, linear / modulated / analytic reconstructors and basis.
    names : sequence of str
        Reconstructors (:data:`RECONSTRUCTORS`), plain or with a budget (``raar_25``).
    measurement : Measurement
        Detector frames (..., N, N) on the model's grid (the measuring simulator's), their unit and flux
        (:mod:`pipeline.reconstruct.measurement`); the linear reconstructors read only the frames.
    budgets : int or sequence of int, optional
        The budgets a plain budgeted name runs at (GS iterations / iteration-equivalents), from one run;
        a name with its own budget runs at that one (names of one reconstructor with several budgets share
        one run).
    modulated_images : ndarray, optional
        The modulated sensor's frames of the same phases (``modulated`` only).

    Returns
    -------
    dict
        ``{name: Reconstruction}`` in the order of ``names``.
    """
    measurement = as_measurement(measurement)
    gs_runs: dict = {}     # budgets -> GS's wrapped phases: gs and gs_unwrap of one call read one run
    plain = None if budgets is None else sorted({int(b) for b in np.atleast_1d(budgets)})
    parsed = [(str(n),) + parse(n) for n in names]
    wanted: dict = {}
    for _, base, b in parsed:
        if RECONSTRUCTORS[base].budgeted:
            if b is None and plain is None:
                raise ValueError(f"budgets: the {base!r} reconstructor needs a budget")
            wanted.setdefault(base, set()).update(plain if b is None else [b])
    runs = {base: _run(system, base, measurement, sorted(wanted.get(base, ())) or None, modulated_images, gs_runs)
            for base in dict.fromkeys(base for _, base, _ in parsed)}
    out = {}
    for name, base, b in parsed:
        r = runs[base]
        if b is None:
            out[name] = r if plain is None or r.budgets is None or list(r.budgets) == plain else _at(r, plain, name)
        else:
            out[name] = _at(r, [b], name)
    return out


def _at(r: Reconstruction, budgets, name: str) -> Reconstruction:
    """``r`` restricted to ``budgets`` (a view when they are all of them)."""
    if list(r.budgets) == list(budgets):
        return Reconstruction(name, r.budgets, r.phase, r.coefficients, r.cost, r.certificate)
    idx = [r.budgets.index(b) for b in budgets]
    pick = (lambda a: None if a is None else a[idx])
    cert = None if r.certificate is None else r.certificate.take(idx)
    return Reconstruction(name, tuple(budgets), pick(r.phase), pick(r.coefficients), pick(r.cost), cert)


def _gs_wrapped(system, measurement, budgets, gs_runs: dict):
    key = tuple(budgets)
    if key not in gs_runs:
        gs_runs[key] = system.gs.reconstruct(measurement.for_gs(system.gs.energy), record_at=list(budgets),
                                             detector_support=measurement.support)
    return gs_runs[key]


def _certified(system, base, measurement, budgets, phase) -> Reconstruction:
    """GS's (wrapped or unwrapped) phases with their certificate, the cost a run of each budget spent."""
    lead = measurement.lead
    cert = certify_gs(system.gs, phase, measurement)
    cost = np.broadcast_to(np.array([gs_run_cost(b) + CERTIFICATE_COST for b in budgets]).reshape(
        (-1,) + (1,) * len(lead)), (len(budgets),) + lead)
    return Reconstruction(base, tuple(budgets), phase=phase, cost=cost, certificate=cert)


def _run(system, base, measurement, budgets, modulated_images, gs_runs) -> Reconstruction:
    lead = (1,)
    images = measurement.frames
    if base == "linear":
        return Reconstruction(base, None, coefficients=system.linear.reconstruct(images)[None])
    if base == "modulated":
        if modulated_images is None:
            raise ValueError("modulated_images: the 'modulated' reconstructor needs the modulated sensor's frames")
        return Reconstruction(base, None, coefficients=system.modulated_linear.reconstruct(modulated_images)[None])
    if base == "analytic":
        return Reconstruction(base, None, phase=system.analytic.reconstruct(images).reshape(lead + images.shape[:-2]
                                                                                           + system.pupil.shape))
    b = tuple(budgets)
    if base == "gs":
        return _certified(system, base, measurement, b, _gs_wrapped(system, measurement, b, gs_runs))
    if base == "gs_unwrap":
        wrapped = _gs_wrapped(system, measurement, b, gs_runs)
        unwrapped = fill_unlit(unwrap_phase(wrapped, system.pupil, system.unwrap), system.gs.inside)
        return _certified(system, base, measurement, b, unwrapped)
    sol = system.solver(base).solve(measurement, list(b))
    return Reconstruction(base, b, phase=sol.phase, cost=sol.cost, certificate=sol.certificate)


__all__ = ["RECONSTRUCTORS", "Reconstruction", "Reconstructor", "SOLVER_NAMES", "check_names", "parse",
           "reconstruct"]
