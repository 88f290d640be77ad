"""Shared fixtures: a small system for the numerical-core tests, one smoke campaign for the studies' tests.

Two heavy objects are shared. A small SEAL-like system (32-px pupil,
q = 4, separation 1.2, measurements simulated 4x finer and binned) with a
100-mode Zernike basis on both grids and a linear reconstructor whose
interaction matrix is measured on the simulator (as a bench measures its
own); building it costs about 2 s, once per session. And ``study=all
scale=smoke`` run once through the CLI (:func:`smoke_campaign`, about a
minute on 2 cores): the tests that only read a study's smoke store, summary
or figures read it there, and a test that writes (``figures_only``, a
report, a damaged copy) works on a copy (:func:`smoke_copy`).

The suite runs on pytest-xdist's workers, a test file to a worker
(``addopts``); :func:`built_once` makes a session's CLI run once for all of
them, the first worker to need it running it while the others wait.
"""

import fcntl
import json
import os
import shutil
import time
from types import SimpleNamespace

import numpy as np
import pytest

P_SMALL = 32          # reconstruction-model pupil, pixels across
OVERSAMPLE = 4        # the simulator's pupil is 4x finer (the paper's factor)
N_MODES = 100         # Zernike modes Noll 2-101


@pytest.fixture(scope="session")
def seal32():
    """Model, binned simulator, bases on both grids and the simulator's linear reconstructor.

    Attributes: ``model`` (PyramidModel, P = 32), ``sim`` (BinnedSensor over a
    128-px pupil), ``coarse`` / ``fine`` (ZernikeBasis on 32 / 128 px),
    ``linear`` (LinearReconstructor built on ``sim`` with the fine modes),
    ``pupil`` (the model's binary pupil).
    """
    from pipeline.basis.zernike import ZernikeBasis
    from pipeline.optics.pwfs import seal_like_models
    from pipeline.reconstruct.linear import LinearReconstructor

    model, sim = seal_like_models(P_SMALL, oversample=OVERSAMPLE)
    coarse = ZernikeBasis(N_MODES, P_SMALL)
    fine = ZernikeBasis(N_MODES, P_SMALL * OVERSAMPLE)
    linear = LinearReconstructor(sim, fine.modes)
    return SimpleNamespace(model=model, sim=sim, coarse=coarse, fine=fine, linear=linear,
                           pupil=model.pupil, P=P_SMALL, oversample=OVERSAMPLE)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: a worker per CPU this process may use, at most 4 (the largest test file, the Slurm one,
    takes about a fifth of the suite: more workers cannot shorten it further)."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()   # not on macOS
    return max(1, min(4, cpus or 1))


def built_once(tmp_path_factory, name: str, args: tuple, timeout: float):
    """``python -m pipeline *args`` with ``results_dir`` a folder ``name`` shared by this run's xdist workers,
    run by the first that asks; returns ``(folder, outcome)``, outcome holding the run's ``returncode``,
    ``stdout``, ``stderr`` and ``wall`` (s), the same for every worker (each asserts on it).
    """
    from tests.campaign.conftest import run_cli

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base   # xdist: <run>/popen-gwN
    folder, record = shared / name, shared / f"{name}.json"
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)   # released when the file closes, by the builder's exit too
        if not record.exists():
            t0 = time.monotonic()
            res = run_cli(*args, f"results_dir={folder}", timeout=timeout)
            record.write_text(json.dumps(dict(returncode=res.returncode, stdout=res.stdout, stderr=res.stderr,
                                              wall=time.monotonic() - t0)))
    return folder, SimpleNamespace(**json.loads(record.read_text()))


@pytest.fixture(scope="session")
def smoke_campaign(tmp_path_factory):
    """``python -m pipeline study=all scale=smoke``, once per test run, on one LocalCluster of 2 workers.

    Returns its results folder: ``<root>/<study>/`` holds each study's
    ``data.zarr``, ``summary.json``, ``figures/`` and ``config.yaml``, and
    ``<root>/report.html`` the report. Read it only: write on a
    :func:`smoke_copy`.
    """
    root, res = built_once(tmp_path_factory, "smoke-all", ("study=all", "scale=smoke", "progress=false"), 900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert not res.stderr.strip() and "Traceback" not in res.stdout, res.stderr[-3000:]   # a clean shutdown
    return SimpleNamespace(root=root, stdout=res.stdout)


@pytest.fixture
def smoke_copy(smoke_campaign, tmp_path):
    """``smoke_copy(study)``: a copy of that study's folder of :func:`smoke_campaign`, under ``tmp_path``
    (``smoke_copy()``: the whole results folder)."""
    def _copy(study=None):
        src = smoke_campaign.root if study is None else smoke_campaign.root / study
        dst = tmp_path / "smoke" / (study or "all")
        shutil.copytree(src, dst)
        return dst

    return _copy


@pytest.fixture(scope="session")
def modal_screen():
    """The function :func:`_modal_screen` (a fixture, so test modules need not import conftest)."""
    return _modal_screen


def _modal_screen(system, d_over_r0=None, rms=None, seed=0):
    """A phase known on both grids: a von Karman screen (or random modes scaled to ``rms``)
    projected on the system's modes, synthesized on the coarse and the fine grid.

    Returns ``(coefficients, phase_coarse, phase_fine)``.
    """
    from pipeline.atmosphere import von_karman_screen

    if d_over_r0 is not None:
        c = system.coarse.project(von_karman_screen(system.P, d_over_r0, seed=seed))
    else:
        rng = np.random.default_rng(seed)
        c = rng.normal(size=len(system.coarse)) * np.arange(2, len(system.coarse) + 2) ** (-11 / 12)
    phase = system.coarse.synthesize(c)
    if rms is not None:
        w = system.pupil
        c = c * rms / np.sqrt(np.sum(phase**2 * w) / w.sum())
        phase = system.coarse.synthesize(c)
    return c, phase, system.fine.synthesize(c)
