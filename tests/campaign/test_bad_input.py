"""Bad input through the CLI, as a new user types it: one line naming the key or file, exit 2, no files left.

The config cases run concurrently in one fixture, each a separate process
running ``pipeline/__main__.py`` forked from one that imported the package
(:func:`tests.cli_fork.run_cli_forked`: a refusal then costs what the
refusal does, not an interpreter's start); each is then its own test, and a
few are also run through a real ``python -m pipeline`` and must print the
same. Store and lock cases damage a copy of one real smoke store. Recording
defects are tested at the reader in ``tests/bench/test_recording.py`` (plus
one through the CLI).
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from pipeline.campaign import store
from tests.campaign.conftest import reproducible_arrays, run_cli
from tests.cli_fork import run_cli_forked

SMOKE = ("scale=smoke", "progress=false")

#: (id, overrides, what the one line must name); study=convergence unless a case names a study.
CONFIG_CASES = [
    ("unknown-study", ["study=nonesuch"], "study: unknown option 'nonesuch'"),
    ("unknown-scale", ["scale=huge"], "scale: unknown option 'huge'"),
    ("unknown-system", ["system=nonesuch"], "system: unknown option"),
    ("unknown-study-key", ["study.nonesuch=1"], "study.nonesuch"),
    ("unknown-top-level-key", ["nonesuch=1"], "nonesuch"),
    ("wrong-type-int", ["study.n_screens=many"], "study.n_screens"),
    ("wrong-type-float-for-int", ["system.pupil_px=1.5"], "system.pupil_px"),
    ("unparsable-override", ["study.d_over_r0=[1,"], "study.d_over_r0"),
    ("unknown-dtype", ["system.dtype=float16"], "system.dtype"),
    ("unknown-unwrap", ["system.unwrap=magic"], "system.unwrap"),
    ("unknown-pupil-edge", ["system.pupil_edge=soft"], "system.pupil_edge"),
    ("unknown-im-method", ["system.im_method=secant"], "system.im_method"),
    ("unsorted-dynamic-range-levels", ["study=dynamic_range", "study.levels=[0.5,0.1]"], "study.levels"),
    ("q-below-nyquist", ["system.q=1.5"], "system.q"),
    ("zero-photons", ["study=photon_noise", "study.photons=[0,100]"], "study.photons"),
    ("negative-photons", ["study=photon_noise", "study.photons=[-5,100]"], "study.photons"),
    ("closed-loop-zero-photons", ["study=closed_loop", "study.photons=0"], "study.photons"),
    ("closed-loop-zero-stroke", ["study=closed_loop", "study.dm.stroke=0"], "study.dm.stroke"),
    ("closed-loop-leak-one", ["study=closed_loop", "study.controller.leak=1"], "study.controller.leak"),
    ("closed-loop-im-frames-zero", ["study=closed_loop", "study.im_photons=1e6", "study.im_frames=0"],
     "study.im_frames"),
    ("closed-loop-im-photons-negative", ["study=closed_loop", "study.im_photons=-1"], "study.im_photons"),
    ("n-iter-below-1", ["study=broadband", "study.n_iter=[0,25]"], "study.n_iter"),
    ("gs-iterations-below-1", ["study=linearity", "study.gs_iterations=0"], "study.gs_iterations"),
    ("empty-amplitude-list", ["study=bench_replay", "study.synthetic.z_amplitudes=[]"], "z_amplitudes"),
    ("lambda-min-above-max", ["study=broadband", "study.wavelength_min=9e-7"], "study.wavelength"),
    ("d-over-r0-zero", ["study.d_over_r0=[0,8]"], "study.d_over_r0"),
    ("d-over-r0-negative", ["study=closed_loop", "study.d_over_r0=-4"], "study.d_over_r0"),
    ("batch-size-zero", ["study.batch_size=0"], "study.batch_size"),
    ("seed-negative", ["seed=-1"], "seed: must be an integer >= 0"),
    ("seed-negative-bench", ["study=bench_replay", "seed=-1"], "seed: must be an integer >= 0"),
    ("n-screens-zero", ["study.n_screens=0"], "study.n_screens"),
    ("n-screens-zero-dynamic-range", ["study=dynamic_range", "study.n_screens=0"], "study.n_screens"),
    ("n-workers-zero", ["executor.n_workers=0"], "executor.n_workers"),
    ("threads-zero", ["executor.threads_per_worker=0"], "executor.threads_per_worker"),
    ("start-method", ["executor.start_method=fork"], "executor.start_method"),
    ("memory-limit-garbled", ["executor.memory_limit=lots"], "executor.memory_limit"),
    ("unknown-executor", ["executor.name=pbs"], "executor.name"),
    ("slurm-jobs-zero", ["executor=slurm", "executor.jobs=0"], "executor.jobs"),
    ("slurm-walltime-garbled", ["executor=slurm", "executor.walltime=2h"], "executor.walltime"),
    ("distributed-without-address", ["executor=distributed"], "executor.address"),
    ("distributed-address-not-an-address", ["executor=distributed", "executor.address=localhost"],
     "executor.address"),
    ("distributed-unreachable", ["executor=distributed", "executor.address=tcp://127.0.0.1:1",
                                 "executor.connect_timeout=3"], "executor.address: no dask scheduler"),
    ("figures-only-without-store", ["figures_only=true"], "figures_only"),
    ("unknown-mask", ["system.mask.kind=zwfs"], "system.mask.kind: unknown mask 'zwfs'"),
    ("dot-diameter-zero", ["system.mask.kind=zernike", "system.mask.dot_diameter=0"], "system.mask.dot_diameter"),
    ("dot-wider-than-the-field", ["system.mask.kind=zernike", "system.mask.dot_diameter=30"],
     "system.mask.dot_diameter"),
    ("theta-zero", ["system.mask.kind=zernike", "system.mask.theta=0"], "system.mask.theta"),
    ("theta-a-full-wave", ["system.mask.kind=zernike", "system.mask.theta=6.3"], "system.mask.theta"),
    ("analytic-with-a-pyramid", ["study=linearity", "study.reconstructors=[linear,analytic]"],
     "study.reconstructors: the 'analytic' reconstructor needs a zernike mask"),
    ("modulated-with-a-zwfs", ["study=dynamic_range", "system.mask.kind=zernike",
                               "study.reconstructors=[linear,modulated]"],
     "study.reconstructors: the 'modulated' reconstructor needs a pyramid or pyramid3 mask"),
    ("unknown-reconstructor", ["study=photon_noise", "study.reconstructors=[linear,magic]"],
     "study.reconstructors: unknown 'magic'"),
    ("sensors-analytic-without-a-zwfs", ["study=sensors", "study.masks=[pyramid,pyramid3]",
                                         "study.reconstructors=[linear,analytic]"], "study.reconstructors"),
    ("sensors-unknown-mask", ["study=sensors", "study.masks=[pyramid,zwfs]"], "study.masks: unknown mask 'zwfs'"),
    ("sensors-zero-amplitude", ["study=sensors", "study.amplitudes=[-1,0,1]"], "study.amplitudes"),
    ("recording-that-does-not-exist", ["study=bench_replay", "study.recording=/nonexistent/rec"],
     "/nonexistent/rec"),
    ("solvers-unknown-solver", ["study=solvers", "study.solvers=[gs,hio]"],
     "study.solvers: unknown solver 'hio'"),
    ("solvers-budget-zero", ["study=solvers", "study.budgets=[0,5]"], "study.budgets: "),
    ("solvers-negative-regulariser", ["study=solvers", "+study.options.ml.regularisation=-1"],
     "study.options.ml.regularisation: "),
    ("solvers-unknown-option", ["study=solvers", "+study.options.raar.step=2"], "study.options.raar.step: unknown"),
    ("solvers-reference-not-compared", ["study=solvers", "study.solvers=[gs,raar]", "study.reference_solvers=[ml]"],
     "study.reference_solvers: needs distinct solvers of study.solvers"),
    ("solvers-reference-screens-beyond", ["study=solvers", "study.reference_screens=4"],
     "study.reference_screens: must be an integer from 1 to study.n_screens (2)"),
]


def _args(case, out):
    study = [] if any(o.startswith("study=") for o in case) else ["study=convergence"]
    return [*study, *SMOKE, *case, f"results_dir={out}"]


@pytest.fixture(scope="module")
def config_outcomes(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")

    def one(item):
        name, case, _ = item
        out = root / name / "results"
        t0 = time.monotonic()
        res = run_cli_forked(*_args(case, out))
        return name, (res, out, time.monotonic() - t0)

    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(pool.map(one, CONFIG_CASES))


#: Refused at composition, by the config's validation, and at the recording.
REAL_COMMAND = ("unparsable-override", "closed-loop-leak-one", "recording-that-does-not-exist")


def _one_line(res, needle):
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr[-3000:]
    assert lines[0].startswith("error: ") and needle in lines[0], lines[0]
    assert "Traceback" not in res.stdout


@pytest.mark.parametrize("name, case, needle", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_bad_config_is_refused_in_one_line_leaving_nothing(config_outcomes, name, case, needle):
    res, out, seconds = config_outcomes[name]
    _one_line(res, needle)
    assert not out.exists() and not out.parent.exists() or not any(out.parent.iterdir()), \
        f"left {sorted(p.name for p in out.parent.rglob('*'))}"
    assert seconds < 30, f"{seconds:.0f} s to refuse"


def test_a_forked_refusal_prints_what_the_real_command_prints(config_outcomes, tmp_path):
    """The fork path (:mod:`tests.cli_fork`) against ``python -m pipeline`` in a new interpreter: the same
    status and stderr. (stdout may differ by a library's log line at import, e.g. numexpr's thread count,
    which the fork's server printed before the run's logging was set up.)"""
    cases = {c[0]: c[1] for c in CONFIG_CASES}
    for name in REAL_COMMAND:
        out = tmp_path / name / "results"
        real, forked = run_cli(*_args(cases[name], out)), config_outcomes[name][0]
        assert (real.returncode, real.stderr) == (forked.returncode, forked.stderr), name
        assert "Traceback" not in real.stdout + forked.stdout and not out.exists(), name


# -- stores ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sound_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("sound") / "results"
    res = run_cli("study=convergence", *SMOKE, f"results_dir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    return out


@pytest.fixture
def store_copy(sound_store, tmp_path):
    out = tmp_path / "results"
    shutil.copytree(sound_store, out)
    return out


def _listing(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def _refused_untouched(out, needle, *extra):
    before = _listing(out)
    res = run_cli_forked("study=convergence", *SMOKE, f"results_dir={out}", *extra)
    _one_line(res, needle)
    assert _listing(out) == before, "a refused run changed results_dir"
    return res


def _garble(path: Path) -> None:
    path.write_bytes(b"\x00garbage" * 7)


@pytest.mark.parametrize("figures_only", [False, True], ids=["rerun", "figures-only"])
def test_garbled_chunk_is_refused_naming_it(store_copy, figures_only):
    _garble(store_copy / "data.zarr" / "error_gs" / "1.0.0")
    extra = ["figures_only=true"] if figures_only else []
    res = _refused_untouched(store_copy, "error_gs chunk 1.0.0", *extra)
    assert "repair=true" in res.stderr


@pytest.mark.parametrize("figures_only", [False, True], ids=["rerun", "figures-only"])
def test_missing_array_metadata_is_refused_naming_it(store_copy, figures_only):
    (store_copy / "data.zarr" / "error_linear" / ".zarray").unlink()
    extra = ["figures_only=true"] if figures_only else []
    res = _refused_untouched(store_copy, "error_linear", *extra)
    assert ".zarray" in res.stderr and "repair=true" in res.stderr


def test_truncated_store_without_root_metadata_is_refused(store_copy):
    (store_copy / "data.zarr" / ".zattrs").write_text('{"config": "trunc')
    res = _refused_untouched(store_copy, "not a readable results store")
    assert "delete it" in res.stderr


@pytest.mark.parametrize("damage", ["chunk", "metadata", "done"])
def test_repair_recomputes_exactly_what_was_lost(sound_store, store_copy, damage):
    z = store_copy / "data.zarr"
    if damage == "chunk":
        _garble(z / "error_gs" / "1.0.0")
    elif damage == "metadata":
        shutil.rmtree(z / "phase_gs")          # the whole variable: metadata and chunks
    else:
        _garble(z / "done" / "0.1")
    res = run_cli("study=convergence", *SMOKE, f"results_dir={store_copy}", "repair=true")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "repair:" in res.stdout and "will be recomputed" in res.stdout
    # 4 one-case batches. A chunk of error_gs or done holds one case; phase_gs has no screen dim (the
    # batch of screen 0 writes it), so losing it recomputes every screen of both levels.
    again = {"chunk": 1, "metadata": 4, "done": 1}[damage]
    assert f"resuming {z}: {again} batches left" in res.stdout
    ref, got = reproducible_arrays(sound_store), reproducible_arrays(store_copy)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    kept, sound = store.read_attrs(z), store.read_attrs(sound_store / "data.zarr")
    for key, value in sound.items():
        if key not in ("end_time", "peak_rss_mib", "runs"):
            assert kept.get(key) == value, f"repair lost the store's attribute {key}"
    # The repair is one more run of the store, recorded after the sound store's own.
    runs, before = json.loads(kept["runs"]), json.loads(sound["runs"])
    assert runs[:-1] == before and runs[-1]["batches"] == again and kept["end_time"] == runs[-1]["end"]


def test_store_of_another_configuration_is_refused_naming_the_keys_that_differ(store_copy):
    res = _refused_untouched(store_copy, "holds a different configuration", "seed=7", "study.n_screens=1")
    assert "seed: 0 there, 7 here" in res.stderr and "study.n_screens: 2 there, 1 here" in res.stderr


def test_differing_keys_walks_nested_configs():
    from pipeline.campaign.engine import differing_keys
    a = {"seed": 0, "study": {"n": 2, "levels": [1, 2], "gone": 1}, "system": {"mask": {"kind": "pyramid"}}}
    b = {"seed": 0, "study": {"n": 2, "levels": [1, 3], "new": 5}, "system": {"mask": {"kind": "zernike"}}}
    assert differing_keys(a, b) == ["study.gone: 1 there, '<absent>' here", "study.levels: [1, 2] there, [1, 3] here",
                                    "study.new: '<absent>' there, 5 here",
                                    "system.mask.kind: 'pyramid' there, 'zernike' here"]
    assert differing_keys(a, a) == []


# -- the lock ----------------------------------------------------------------------------------

def test_results_dir_held_by_a_live_run_is_refused_naming_it(store_copy):
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (store_copy / "run.lock").write_text(f'{{"pid": {holder.pid}, "host": "{socket.gethostname()}", '
                                             f'"started": "2026-01-01T00:00:00+00:00"}}\n')
        res = _refused_untouched(store_copy, f"in use by pid {holder.pid} on host {socket.gethostname()}")
        assert "run.lock" in res.stderr
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_of_a_dead_run_is_taken_over_with_a_warning(store_copy):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (store_copy / "run.lock").write_text(f'{{"pid": {dead.pid}, "host": "{socket.gethostname()}", '
                                         '"started": "2026-01-01T00:00:00+00:00"}\n')
    res = run_cli("study=convergence", *SMOKE, f"results_dir={store_copy}")
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"taking over the stale lock of pid {dead.pid}" in res.stdout
    assert not (store_copy / "run.lock").exists()


def test_hydra_full_error_shows_the_traceback(tmp_path):
    env = {**os.environ, "HYDRA_FULL_ERROR": "1"}
    res = subprocess.run([sys.executable, "-m", "pipeline", "study=convergence", *SMOKE, "executor.n_workers=0",
                          f"results_dir={tmp_path / 'r'}"], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode != 0 and "Traceback" in res.stderr and "executor.n_workers" in res.stderr
