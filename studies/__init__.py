"""Study declarations over the numerical core, run by :mod:`pipeline.campaign.engine`."""

from studies.bench_replay import STUDY as _bench_replay
from studies.broadband import STUDY as _broadband
from studies.closed_loop import STUDY as _closed_loop
from studies.closed_loop_dynamic import STUDY as _closed_loop_dynamic
from studies.convergence import STUDY as _convergence
from studies.dynamic_range import STUDY as _dynamic_range
from studies.fgs import STUDY as _fgs
from studies.linearity import STUDY as _linearity
from studies.photon_noise import STUDY as _photon_noise
from studies.sensors import STUDY as _sensors
from studies.solvers import STUDY as _solvers
from studies.timing import STUDY as _timing

#: Every study, by its ``study=<name>`` on the command line, in the order ``study=all`` runs them.
REGISTRY = {s.name: s for s in (_convergence, _linearity, _dynamic_range, _photon_noise, _broadband, _fgs,
                                _closed_loop, _closed_loop_dynamic, _timing, _bench_replay, _sensors,
                                _solvers)}


def resolve(name: str):
    """The study ``study=<name>`` names; a one-line ``ValueError`` naming the key otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"study: unknown study {name!r}; choose from {sorted(REGISTRY)} or 'all'")
    return REGISTRY[name]


def run(cfg, client=None):
    """Run the campaign of the study ``cfg.study.name`` names (:func:`pipeline.campaign.engine.run`)."""
    from pipeline.campaign.engine import run as run_study

    return run_study(cfg, resolve(cfg.study.name), client=client)
