"""Phase-retrieval solvers behind one interface, by name: the paper's GS and three beyond it.

``SOLVERS[name](gs, unwrap=..., basis=..., **options)`` builds one over a
:class:`~pipeline.reconstruct.gs.GerchbergSaxton` on the reconstruction model;
``solver.solve(measurement, budgets)`` takes a
:class:`~pipeline.reconstruct.measurement.Measurement` (frames, unit, flux,
support, read noise, the model's floor) and returns the pupil phase at each
budget, the cost spent, in iteration-equivalents (4 FFTs of the model's
length = 1 GS iteration, counted exactly), and a certificate of each frame
(:mod:`~pipeline.reconstruct.solvers.certificate`), so solvers are compared
at equal cost, never at equal iteration counts, and a frame that failed says
so. Every solver works with every mask (they see the sensor only through its
model), but ``raar`` and ``certified`` refuse a mask whose inverse would be
floored (:data:`~pipeline.optics.sensor.MASK_FLOOR`: no projection there).

=========  ==========================================  =========================  ==========
name       method                                       variable                   unwrapped
=========  ==========================================  =========================  ==========
gs         the paper's GS                               wrapped pupil phase        yes
gs_qn      GS, then L-BFGS on the amplitude cost        pupil-pixel phase          yes
raar       RAAR (Luke 2005), pupil amplitude + modulus  detector field             yes
ml         Poisson MAP, von Kármán prior, L-BFGS        modal coefficients         no
certified  RAAR restarted where its certificate flags   detector field, then the   yes
           it, then L-BFGS on the Poisson likelihood    modes or pupil pixels
=========  ==========================================  =========================  ==========
"""

from __future__ import annotations

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.measurement import Measurement
from pipeline.reconstruct.solvers.certified import Certified
from pipeline.reconstruct.solvers.costs import FFTS_PER_EQUIVALENT, Solution, check_budgets
from pipeline.reconstruct.solvers.certificate import Certificate
from pipeline.reconstruct.solvers.gs import GS
from pipeline.reconstruct.solvers.gs_qn import GSQuasiNewton
from pipeline.reconstruct.solvers.ml import PoissonML
from pipeline.reconstruct.solvers.raar import RAAR
from pipeline.reconstruct.solvers.solver import Solver

#: name -> solver class (the factory, as :data:`pipeline.optics.mask.MASKS` is for masks).
SOLVERS = {cls.name: cls for cls in (GS, GSQuasiNewton, RAAR, PoissonML, Certified)}


def check_solver(name: str, key: str = "solver") -> None:
    """Refuse an unknown solver name in one line naming ``key``."""
    if name not in SOLVERS:
        raise ValueError(f"{key}: unknown solver {name!r}; choose from {sorted(SOLVERS)}")


def check_options(name: str, options: dict | None = None) -> None:
    """Refuse an unknown option of the solver ``name``, or an impossible value, in one line naming
    ``solver.<name>.<option>``: the solver is built on a tiny model (8 px, a pyramid) with them."""
    check_solver(name)
    model = FourierFilterModel(circular_pupil(8), FocalMask.pyramid(1.2), 4, fft_backend="scipy")
    SOLVERS[name](GerchbergSaxton(model), basis=ZernikeBasis(3, 8, pupil=model.pupil), **dict(options or {}))


def build_solver(name: str, gs, unwrap: str = "wls", basis=None, options: dict | None = None) -> Solver:
    """The solver ``name`` over ``gs`` (see :class:`Solver`); ``options`` override its defaults."""
    check_solver(name)
    return SOLVERS[name](gs, unwrap=unwrap, basis=basis, **dict(options or {}))


__all__ = ["Certificate", "FFTS_PER_EQUIVALENT", "Measurement", "SOLVERS", "Solution", "Solver", "build_solver",
           "check_budgets", "check_options", "check_solver"]
