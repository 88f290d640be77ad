"""Executor checks made from the config alone, and the peak-memory measurement."""

import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from pipeline.campaign import slurm
from pipeline.campaign.executor import _own_peak_rss_mib, check, reset_own_peak_rss
from pipeline.config import ExecutorConfig


def _ex(**kw):
    return OmegaConf.merge(OmegaConf.structured(ExecutorConfig), kw)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "tls://node-3.cluster:8786", "tcp://[::1]:8786"])
def test_scheduler_addresses_are_accepted(address):
    check(_ex(name="distributed", address=address))


@pytest.mark.parametrize("kw, key", [(dict(name="distributed", address="node-3:8786"), "executor.address"),
                                     (dict(name="distributed", address="tcp://node-3"), "executor.address"),
                                     (dict(n_workers=0), "executor.n_workers"),
                                     (dict(memory_limit="4 gigs"), "executor.memory_limit"),
                                     (dict(start_method="fork"), "executor.start_method"),
                                     (dict(connect_timeout=0), "executor.connect_timeout")])
def test_impossible_executors_name_their_key(kw, key):
    with pytest.raises(ValueError, match=rf"^{key}:"):
        check(_ex(**kw))


def _slurm(**kw):
    return _ex(**{"name": "slurm", **kw})


@pytest.mark.parametrize("kw, key", [(dict(jobs=0), "executor.jobs"), (dict(cores=0), "executor.cores"),
                                     (dict(processes=2), "executor.processes"),
                                     (dict(memory="lots"), "executor.memory"), (dict(memory="0"), "executor.memory"),
                                     (dict(walltime="2h"), "executor.walltime"),
                                     (dict(walltime="1:2:3:4"), "executor.walltime"),
                                     (dict(death_timeout=0), "executor.death_timeout"),
                                     (dict(job_extra_directives=["qos=debug"]), "executor.job_extra_directives"),
                                     (dict(python="/no/such/python"), "executor.python")])
def test_impossible_slurm_executors_name_their_key(kw, key):
    with pytest.raises(ValueError, match=rf"^{key}:"):
        check(_slurm(**kw))


@pytest.mark.parametrize("walltime", ["30", "30:00", "04:00:00", "2-00", "2-12:00", "1-00:00:00"])
def test_slurm_time_formats_pass_the_config_check(walltime):
    slurm.check_config(_slurm(walltime=walltime, processes=2, cores=4, job_extra_directives=["--qos=debug"]))


def test_slurm_without_sbatch_on_path_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(ValueError, match=r"^executor.name: slurm needs Slurm's sbatch on PATH"):
        check(_slurm())


def test_memory_limits_dask_understands_pass():
    for limit in ("auto", "4GiB", "3.5 GB", "0"):
        check(_ex(memory_limit=limit))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM and clear_refs are Linux's")
def test_peak_rss_counts_this_process_since_its_reset():
    big = np.ones(64 * 2**20 // 8)          # 64 MiB, touched
    grown = _own_peak_rss_mib()
    del big
    reset_own_peak_rss()
    assert _own_peak_rss_mib() < grown - 32, "the reset did not restart the peak"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/environ is Linux's")
@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_local_workers_start_without_dasks_malloc_trim_threshold(monkeypatch, method):
    """The nanny's MALLOC_TRIM_THRESHOLD_ fixes glibc's mmap threshold (every MB array a fresh mapping):
    a local cluster's workers start without it, forked or spawned. A forked worker's malloc is its
    forkserver's, so the environment that counts is the one its process image was started with."""
    from pipeline.campaign.executor import close, connect

    def _exec_environ():
        """The environment the worker's process image was started with (what glibc read)."""
        with open("/proc/self/environ", "rb") as f:
            return dict(kv.decode().split("=", 1) for kv in f.read().split(b"\0") if b"=" in kv)

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    client, cluster = connect(_ex(n_workers=1, start_method=method))
    try:
        seen = client.run(lambda: __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_"))
        at_exec = client.run(lambda: _exec_environ().get("MALLOC_TRIM_THRESHOLD_"))
        threads = client.run(lambda: _exec_environ().get("OMP_NUM_THREADS"))
    finally:
        close(client, cluster)
    assert list(seen.values()) == [None] and list(at_exec.values()) == [None]
    assert list(threads.values()) == ["1"]      # the nanny's other variables are kept, from the start


def test_forked_workers_have_the_core_imported_before_their_first_task():
    """executor.start_method=forkserver: workers fork from a server that imported PRELOAD; spawned ones have not."""
    from pipeline.campaign.executor import close, connect
    from pipeline.campaign.workers import PRELOAD

    seen = {}
    for method in ("forkserver", "spawn"):
        client, cluster = connect(_ex(n_workers=1, start_method=method))
        try:
            seen[method] = list(client.run(lambda: sorted(m for m in PRELOAD if m in sys.modules)).values())
        finally:
            close(client, cluster)
    assert seen == {"forkserver": [sorted(PRELOAD)], "spawn": [[]]}


_START_ENV = """
import json, sys
from omegaconf import OmegaConf
from pipeline.campaign.executor import close, connect
from pipeline.campaign.workers import start_forkserver
from pipeline.config import ExecutorConfig

def exec_environ():
    with open("/proc/self/environ", "rb") as f:
        return dict(kv.decode().split("=", 1) for kv in f.read().split(b"\\0") if b"=" in kv)

method = sys.argv[1]
if method == "forkserver":
    start_forkserver()   # as the command line does, before the driver's imports and its cluster
    # a process forked from the server before any plugin could change it: how it meets a Ctrl-C
    import multiprocessing, signal
    with multiprocessing.get_context("forkserver").Pool(1) as pool:
        handler = pool.apply(signal.getsignal, (signal.SIGINT,))
    sigint = "ignored" if handler == signal.SIG_IGN else repr(handler)
else:
    sigint = "ignored"   # spawned while connect ignores it (executor.connect)
ex = OmegaConf.merge(OmegaConf.structured(ExecutorConfig), {"n_workers": 1, "start_method": method})
client, cluster = connect(ex)
try:
    env = list(client.run(exec_environ).values())[0]
finally:
    close(client, cluster)
print(json.dumps({**env, "SIGINT at birth": sigint}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/self/environ is Linux's")
def test_a_forkserver_started_early_gives_workers_a_spawned_workers_start_environment():
    """The command line starts the forkserver before the nanny poisons its own environment: the server
    must start with what the nanny gives a spawned worker (thread pools, hash seed, no malloc trim), and its
    processes ignore SIGINT from birth, as spawned workers do."""
    import json
    import subprocess

    env = {k: v for k, v in __import__("os").environ.items()
           if k not in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                        "PYTHONHASHSEED")}
    seen = {}
    for method in ("spawn", "forkserver"):
        res = subprocess.run([sys.executable, "-c", _START_ENV, method], capture_output=True, text=True, env=env,
                             cwd=Path(__file__).resolve().parents[2], timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]
        seen[method] = json.loads(res.stdout.strip().splitlines()[-1])
    keys = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "PYTHONHASHSEED",
            "SIGINT at birth")
    assert [seen["spawn"].get(k) for k in keys] == [None, "1", "1", "1", "6640", "ignored"]
    assert [seen["forkserver"].get(k) for k in keys] == [seen["spawn"].get(k) for k in keys]


def test_a_batch_jobs_export_line_unsets_the_variable_in_its_workers_dask(tmp_path):
    """What a Slurm job script runs before its worker: dask then has no MALLOC_TRIM_THRESHOLD_ to set."""
    import subprocess

    from pipeline.campaign.workers import config_export

    script = tmp_path / "job.sh"
    script.write_text(f"{config_export()}\n{sys.executable} -c 'import dask, distributed; "
                      f"print(dask.config.get(\"distributed.nanny.pre-spawn-environ\"))'\n")
    out = subprocess.run(["bash", str(script)], capture_output=True, text=True, check=True).stdout
    assert "'MALLOC_TRIM_THRESHOLD_': None" in out and "'OMP_NUM_THREADS': 1" in out


_SYNC_CANCEL_RACE = """
import os, signal, sys, threading
from distributed.utils import LoopRunner, sync
from pipeline.campaign.executor import drop_sync_cancel_race

if sys.argv[1] == "filtered":
    drop_sync_cancel_race()
runner = LoopRunner(asynchronous=False)
runner.start()
main, caught = threading.main_thread(), threading.Event()

def waiting():   # the main thread blocked inside sync()'s wait
    frame = sys._current_frames().get(main.ident)
    return frame is not None and frame.f_code.co_name == "wait" and frame.f_code.co_filename.endswith("threading.py")

def interrupt_before_the_coroutine_starts():
    # Runs on the loop before sync()'s coroutine (queued after it): the Ctrl-C finds that coroutine unstarted.
    while not waiting():
        threading.Event().wait(0.01)
    os.kill(os.getpid(), signal.SIGINT)
    caught.wait(60)   # sync() queues its cancel() behind the coroutine before this returns

async def never_ending():
    import asyncio
    await asyncio.sleep(3600)

runner.loop.add_callback(interrupt_before_the_coroutine_starts)
try:
    sync(runner.loop, never_ending)
except KeyboardInterrupt:
    caught.set()
threading.Event().wait(0.5)   # let the loop run the coroutine's first step, then cancel()
print("interrupted", flush=True)
runner.stop()
"""


def test_a_ctrl_c_before_syncs_coroutine_starts_logs_nothing_with_the_filter():
    """distributed's ``sync`` interrupted before its coroutine began logs a ``NameError`` traceback from its
    ``cancel()`` (an upstream race, seen once in the Ctrl-C fault test): ``connect`` installs the filter that
    drops exactly that record, so an interrupted run says its one line only."""
    import subprocess

    def run(mode):
        res = subprocess.run([sys.executable, "-c", _SYNC_CANCEL_RACE, mode], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parents[2], timeout=120)
        assert res.stdout.strip() == "interrupted", (res.stdout + res.stderr)[-2000:]
        return res.stderr

    unfiltered = run("unfiltered")
    if "NameError" not in unfiltered:
        pytest.skip("this distributed's sync() no longer raises NameError when interrupted early: filter unneeded")
    assert "in cancel" in unfiltered and "tornado.application" in unfiltered, unfiltered[-2000:]
    assert run("filtered").strip() == ""


def test_the_sync_cancel_filter_keeps_every_other_record():
    import logging

    from pipeline.campaign.executor import SyncCancelRace, drop_sync_cancel_race

    def record(exc):
        try:
            raise exc
        except Exception:   # noqa: BLE001
            return logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "callback failed", None,
                                     sys.exc_info())

    keep = SyncCancelRace()
    assert keep.filter(record(NameError("name 'future' is not defined")))   # raised here, not in distributed
    assert keep.filter(record(RuntimeError("boom")))
    assert keep.filter(logging.LogRecord("tornado.application", logging.ERROR, __file__, 1, "no exc", None, None))
    drop_sync_cancel_race()
    drop_sync_cancel_race()
    assert sum(isinstance(f, SyncCancelRace) for f in logging.getLogger("tornado.application").filters) == 1
