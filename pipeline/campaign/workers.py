"""How worker processes start: the dask configuration they get from us, and what they import first.

dask's nanny starts each worker with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``), so that freed memory goes back to
the operating system. Setting any such variable fixes glibc's mmap threshold
at 128 KiB: every array above it (our images and fields are MBs) is then a
fresh mapping, zero-filled page by page when first touched and unmapped when
freed, on every temporary of every propagation. Measured on the bench fit
(the same inputs, one process, 2-core AMD EPYC): 28.0 s with the variable,
15.6 s without. Our workers leave glibc's adaptive threshold alone, as a
plain Python process has it.

Local workers start from a forkserver (``executor.start_method=forkserver``,
the default where the platform has it): one fresh interpreter, started with
the environment the nanny gives its workers, imports :data:`PRELOAD` once and
forks every worker from there. A spawned worker imports the same modules on
its first task, each worker on its own (HCIpy alone brings matplotlib, astropy
and scipy.signal): 4.7-5.4 s for two workers side by side on a 2-core AMD
EPYC. The forkserver only imports before it forks (no computation; numpy's
BLAS single-threaded by the nanny's variables, as in a spawned worker).
"""

from __future__ import annotations

import multiprocessing
import os
import shlex
import signal
import threading
from contextlib import contextmanager

#: ``dask.config.set`` mapping of our workers (``None`` unsets a variable the nanny would set).
WORKER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}

#: What a worker needs for any study's tasks: the studies (the core with them), the engine's task
#: functions, HCIpy (phase screens, Zernike modes). Imported once, in the forkserver.
PRELOAD = ("hcipy", "studies", "pipeline.campaign.engine")

#: ``executor.start_method`` values: how local worker processes start.
START_METHODS = ("forkserver", "spawn")


@contextmanager
def ignoring_sigint():
    """Within the block, processes started inherit an ignored SIGINT (main thread only: elsewhere a no-op).

    Ctrl-C reaches the terminal's whole process group; the driver stops the
    cluster, so its workers (spawned, or forked from a forkserver started here)
    must not stop on their own.
    """
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def start_method(requested: str) -> str:
    """The start method local workers get: ``requested``, or ``spawn`` where forkserver does not exist (Windows)."""
    if requested == "forkserver" and "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    return requested


def use_start_method(method: str) -> None:
    """Start this process's local workers with ``method`` (:data:`START_METHODS`) from now on.

    Set for the whole process, not for one block: a worker that the nanny
    restarts later (after a crash) starts the same way. With ``forkserver``,
    the server (started by :func:`start_forkserver` or by the first worker)
    imports :data:`PRELOAD` besides dask's own list; a server already running
    keeps what it imported.
    """
    import dask.config
    from distributed.utils import get_mp_context

    dask.config.set({"distributed.worker.multiprocessing-method": method})
    ctx = get_mp_context()   # its first call sets dask's preload list, which ours then replaces
    if method == "forkserver":
        ctx.set_forkserver_preload(["distributed", *PRELOAD])


def _spawn_environ() -> dict:
    """The variables the nanny sets before it starts a worker (:data:`WORKER_CONFIG` applied), as it sets them.

    The nanny's rule: a variable already in the environment keeps its value;
    ``None`` unsets a default; ``PYTHONHASHSEED`` is fixed (6640) where it is
    unset or 0, so that every worker hashes alike.
    """
    import dask.config

    with dask.config.set(WORKER_CONFIG):
        cfg = dict(dask.config.get("distributed.nanny.pre-spawn-environ"))
    env = {k: os.environ.get(k, str(v)) for k, v in cfg.items() if v is not None}
    if env.get("PYTHONHASHSEED") in (None, "0"):
        env["PYTHONHASHSEED"] = "6640"
    return env


def start_forkserver() -> None:
    """Start this process's forkserver now: it imports :data:`PRELOAD` while the driver goes on.

    The command line calls it once the config is known to need local workers,
    so that the server's imports (~4 s on one core) overlap the driver's own
    and its validation instead of following them. The server starts with the
    environment a spawned worker would get (:func:`_spawn_environ`): a worker's
    allocator and thread pools are set when its process image starts, and a
    forked worker's image is the server's.
    """
    import atexit
    from multiprocessing import forkserver

    if start_method("forkserver") != "forkserver":
        return
    use_start_method("forkserver")
    env = _spawn_environ()
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with ignoring_sigint():   # its workers ignore SIGINT from birth, as spawned ones do
            forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    # A run refused after this point would leave the server importing for seconds (it sees its
    # driver gone only once its imports are done): it ends with the driver.
    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if pid:
        atexit.register(_end, pid)


def _end(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGTERM)
        os.waitpid(pid, 0)
    except OSError:   # already gone, or not our child
        pass


def config_export() -> str:
    """A shell line that hands :data:`WORKER_CONFIG` to a worker started in a batch job.

    dask reads ``DASK_INTERNAL_INHERIT_CONFIG`` (its serialised configuration)
    when it is imported; a plain ``DASK_...`` variable could not unset the key
    (it is lower-cased, and the nanny's key is upper-case).
    """
    import dask.config

    nested: dict = {}
    for key, value in WORKER_CONFIG.items():
        node = nested
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return f"export DASK_INTERNAL_INHERIT_CONFIG={shlex.quote(dask.config.serialize(nested))}"


__all__ = ["PRELOAD", "START_METHODS", "WORKER_CONFIG", "config_export", "ignoring_sigint", "start_forkserver",
           "start_method", "use_start_method"]
