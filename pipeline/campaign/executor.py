"""Where the dask graph runs: a LocalCluster, an existing scheduler, or SLURM jobs (:mod:`.slurm`).

:func:`check` refuses an impossible executor from the config alone, and
:func:`connect` reaches the executor (with a timeout, and at least one
worker) before the engine creates anything on disk, so a bad executor leaves
no store behind. :func:`close` shuts it down without the tracebacks
``distributed`` logs while its connections close.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import signal
import sys
import threading
import traceback
from contextlib import contextmanager
from pathlib import Path

import dask.config
from distributed import WorkerPlugin

from pipeline.campaign import slurm
from pipeline.campaign.workers import START_METHODS, WORKER_CONFIG, ignoring_sigint, start_method, use_start_method

log = logging.getLogger(__name__)

_QUIET = ("distributed", "tornado", "asyncio")


class ExecutorError(RuntimeError):
    """The executor cannot be used or was lost; the message is one line naming the key."""


class SyncCancelRace(logging.Filter):
    """Drops the error ``distributed.utils.sync`` logs when a Ctrl-C reaches it before its coroutine began.

    ``sync`` waits on the main thread and, interrupted, schedules a ``cancel()``
    on the event loop that reads the coroutine's ``future``; when the interrupt
    came before the loop had created it, that read raises ``NameError``
    (distributed 2026.11), which tornado logs as a traceback on stderr, beside
    the run's own one line. There was nothing started to cancel, and the
    driver is stopping: only that record is dropped.
    """

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if not isinstance(exc, NameError) or exc.__traceback__ is None:
            return True
        last = traceback.extract_tb(exc.__traceback__)[-1]
        return not (last.name == "cancel" and Path(last.filename).parts[-2:] == ("distributed", "utils.py"))


def drop_sync_cancel_race() -> None:
    """Install :class:`SyncCancelRace` on tornado's callback-error logger (once per process)."""
    logger = logging.getLogger("tornado.application")
    if not any(isinstance(f, SyncCancelRace) for f in logger.filters):
        logger.addFilter(SyncCancelRace())


def check(ex) -> None:
    """Raise ``ValueError`` naming the ``executor.*`` key of an impossible executor config."""
    from dask.utils import parse_bytes

    if ex.name == "distributed":
        if not ex.address:
            raise ValueError("executor.address: required with executor=distributed (tcp://HOST:PORT)")
        if "://" not in str(ex.address) or not str(ex.address).rsplit(":", 1)[-1].isdigit():
            raise ValueError(f"executor.address: {ex.address!r} is not a scheduler address (tcp://HOST:PORT)")
    elif ex.name == "local":
        for key in ("n_workers", "threads_per_worker"):
            if int(ex[key]) < 1:
                raise ValueError(f"executor.{key}: must be >= 1, got {ex[key]}")
        if ex.start_method not in START_METHODS:
            raise ValueError(f"executor.start_method: {ex.start_method!r} is not one of {', '.join(START_METHODS)}")
        limit = ex.memory_limit
        if limit is not None and str(limit) != "auto":
            try:
                parse_bytes(str(limit))
            except ValueError:
                raise ValueError(f"executor.memory_limit: {limit!r} is not 'auto' or a size like '4GiB'") from None
    elif ex.name == "slurm":
        slurm.check(ex)
    else:
        raise ValueError(f"executor.name: unknown executor {ex.name!r} (local | distributed | slurm)")
    if not float(ex.connect_timeout) > 0:   # NaN too
        raise ValueError(f"executor.connect_timeout: must be > 0 s, got {ex.connect_timeout}")


@contextmanager
def _quiet(level=logging.CRITICAL):
    """Silence distributed's own loggers (connection chatter is not the run's business)."""
    loggers = [logging.getLogger(n) for n in _QUIET]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(level)
    try:
        yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def connect(ex, folder=None):
    """``(client, cluster)`` for the executor config ``ex``; ``cluster`` is None for an existing scheduler.

    Raises :class:`ExecutorError` when the scheduler cannot be reached within
    ``executor.connect_timeout`` seconds or has no worker by then. ``folder``
    (the results folder): where ``executor=slurm`` keeps its job list and logs.
    """
    from dask.distributed import Client, LocalCluster

    drop_sync_cancel_race()
    logging.getLogger("distributed").setLevel(logging.WARNING)
    # The client logs its lost connections as tracebacks from its own background tasks; the
    # engine meets the same failure as an exception and reports it in one line.
    logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
    timeout = float(ex.connect_timeout)
    if ex.name == "slurm":
        jobs = slurm.SlurmJobs(ex, folder)
        try:
            return jobs.start(timeout), jobs
        except slurm.SlurmError as exc:
            jobs.close()
            raise ExecutorError(str(exc)) from None
        except BaseException:   # interrupted while waiting: cancel what was submitted
            jobs.close()
            raise
    if ex.name == "distributed":
        with _quiet():
            try:
                client = Client(ex.address, timeout=f"{timeout}s")
            except (OSError, TimeoutError) as exc:
                raise ExecutorError(f"executor.address: no dask scheduler answers at {ex.address} "
                                    f"within {timeout:g} s ({type(exc).__name__})") from None
            try:
                client.wait_for_workers(1, timeout=timeout)
            except (OSError, TimeoutError):
                client.close()
                raise ExecutorError(f"executor.address: the scheduler at {ex.address} has no worker "
                                    f"(waited {timeout:g} s)") from None
        try:
            client.run(reset_own_peak_rss)   # long-lived workers: count this run's peak
        except Exception:   # noqa: BLE001 -- a measurement only
            pass
        return client, None
    _warn_beyond_allocation(ex)
    use_start_method(start_method(ex.start_method))   # forkserver: the workers' imports once (pipeline.campaign.workers)
    # Workers ignore SIGINT, inherited at their start (the plugin covers workers restarted later).
    with ignoring_sigint(), dask.config.set(WORKER_CONFIG):   # WORKER_CONFIG: glibc's adaptive mmap threshold
        cluster = LocalCluster(n_workers=int(ex.n_workers), threads_per_worker=int(ex.threads_per_worker),
                               processes=True, memory_limit=ex.memory_limit, dashboard_address=":0")
    client = Client(cluster)
    client.register_plugin(IgnoreInterrupts(), name="ignore-interrupts")
    return client, cluster


def _warn_beyond_allocation(ex) -> None:
    """Inside a SLURM job (a sweep's job on SLURM), more local workers than the job's CPUs only slow it down."""
    cpus = os.environ.get("SLURM_CPUS_PER_TASK") or os.environ.get("SLURM_JOB_CPUS_PER_NODE", "").split("(")[0]
    if cpus.isdigit() and int(ex.n_workers) * int(ex.threads_per_worker) > int(cpus):
        log.warning("executor.n_workers: %d local workers x %d threads in a SLURM job of %s CPUs; set "
                    "executor.n_workers=%s (or hydra.launcher.cpus_per_task)", int(ex.n_workers),
                    int(ex.threads_per_worker), cpus, cpus)


class IgnoreInterrupts(WorkerPlugin):
    """A local worker ignores SIGINT: the driver, which gets it too, shuts the cluster down.

    It also keeps quiet about the tasks that shutdown cancels (a warning per
    running task, which is how every interrupted run ends).
    """

    def setup(self, worker):
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def one_line_failures(ex, store_path):
    """Turn the executor's own failures inside the block into :class:`ExecutorError` (one line).

    A lost scheduler cancels every future; a batch that killed its workers
    too often (out of memory, a crash in compiled code) raises ``KilledWorker``.
    Either way the batches stored so far stay, and a rerun resumes.
    """
    from concurrent.futures import CancelledError

    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    where = {"distributed": ex.address, "slurm": "the SLURM cluster"}.get(ex.name, "the local cluster")
    try:
        yield
    except KilledWorker as exc:
        raise ExecutorError(f"executor: a batch killed its workers repeatedly ({str(exc).splitlines()[0][:120]}); "
                            f"the finished batches are in {store_path}: rerun to resume") from None
    except (CancelledError, CommClosedError) as exc:
        logging.getLogger("distributed").setLevel(logging.CRITICAL)   # its reconnect tracebacks: not ours
        raise ExecutorError(f"executor: lost the dask scheduler ({where}; {type(exc).__name__}); "
                            f"the finished batches are in {store_path}: rerun to resume") from None


def close(client, cluster) -> None:
    """Close the client, then the cluster (a SLURM one cancels its jobs), quietly and with bounded waits."""
    with _quiet():
        try:
            client.close(timeout=10)
        except Exception:   # noqa: BLE001 -- a lost scheduler cannot be closed cleanly; nothing to keep
            pass
        if cluster is not None:
            try:
                cluster.close() if isinstance(cluster, slurm.SlurmJobs) else cluster.close(timeout=20)
            except Exception:   # noqa: BLE001
                pass


def provenance(cluster) -> dict:
    """What a store records of where it ran: the SLURM job ids (replacements included), if any."""
    if isinstance(cluster, slurm.SlurmJobs):
        return {"slurm_job_ids": json.dumps(cluster.job_ids())}
    return {}


def _own_peak_rss_mib() -> float:
    """This process's peak resident set size since it started (or since :func:`reset_own_peak_rss`), MiB.

    Linux: ``VmHWM``, the peak of this process image alone (``ru_maxrss`` would
    also count the RSS of the parent a worker was forked from before its exec).
    Elsewhere ``ru_maxrss`` (KiB on Linux, bytes on macOS).
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (2**20 if sys.platform == "darwin" else 2**10)


def reset_own_peak_rss() -> None:
    """Restart this process's peak-RSS count (Linux; elsewhere the count stays the process's lifetime peak)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def reset_peak_rss(client) -> None:
    """Restart the peak-RSS count of this process and of every worker (a cluster shared by several runs)."""
    reset_own_peak_rss()
    try:
        client.run(reset_own_peak_rss)
    except Exception:   # noqa: BLE001 -- a measurement, never a reason to fail a run
        pass


def peak_rss(client) -> dict:
    """Peak RSS in MiB: ``{"driver": ..., "workers": {address: ...}}`` (workers that answer)."""
    try:
        workers = client.run(_own_peak_rss_mib)
    except Exception:   # noqa: BLE001 -- a measurement, never a reason to fail a finished run
        workers = {}
    return {"driver": round(_own_peak_rss_mib(), 1), "workers": {k: round(v, 1) for k, v in sorted(workers.items())}}
