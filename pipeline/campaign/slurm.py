"""``executor=slurm``: a dask-jobqueue ``SLURMCluster`` the run starts, keeps and cancels itself.

The driver (this process) holds the dask scheduler; each SLURM job runs
``executor.processes`` dask workers. What a run adds to dask-jobqueue:

- the worker job is tried with ``sbatch --test-only`` before anything is
  submitted, so a request the cluster can never grant (memory, queue, account)
  is refused in one line naming the queue;
- no worker within ``executor.connect_timeout`` → one line with the jobs'
  ``squeue`` reason, every job cancelled;
- a job lost mid-run (``scancel``, a node failure, its walltime) is replaced,
  so the run finishes on ``executor.jobs`` jobs; dask reruns its batches;
- the job ids are kept in ``<results_dir>/slurm-jobs.json`` while the run
  lives. A driver that was SIGKILLed cannot cancel its jobs: those running
  end by themselves within seconds (their workers' connection to the
  scheduler breaks, and a worker without its scheduler stops); one still
  queued would start later and wait ``executor.death_timeout`` s for the
  driver before ending. The next run in that folder cancels whatever is left
  of them before it submits its own.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pipeline.campaign.workers import config_export

log = logging.getLogger(__name__)

#: The file, in the results folder, that lists the run's SLURM jobs while it runs.
JOBS_FILE = "slurm-jobs.json"
JOB_NAME = "gs-npwfs-worker"
_WALLTIME = re.compile(r"^(\d+-)?\d+(:\d{1,2}){0,2}$")   # Slurm's MM, MM:SS, HH:MM:SS, D-HH[:MM[:SS]]
_KEEP_EVERY_MS = 2000


class SlurmError(RuntimeError):
    """SLURM refused the run's jobs or started none in time; the message is one line naming the key."""


def check(ex) -> None:
    """Raise ``ValueError`` naming the ``executor.*`` key of an impossible SLURM executor (no job submitted)."""
    check_config(ex)
    try:
        import dask_jobqueue  # noqa: F401
    except ImportError:
        raise ValueError("executor.name: slurm needs dask-jobqueue (pip install dask-jobqueue)") from None
    for tool in ("sbatch", "squeue", "scancel"):
        if shutil.which(tool) is None:
            raise ValueError(f"executor.name: slurm needs Slurm's {tool} on PATH (run from a login node)")


def check_config(ex) -> None:
    """The checks of :func:`check` that read the config alone."""
    from dask.utils import parse_bytes

    for key in ("jobs", "cores", "processes"):
        if int(ex[key]) < 1:
            raise ValueError(f"executor.{key}: must be >= 1, got {ex[key]}")
    if int(ex.processes) > int(ex.cores):
        raise ValueError(f"executor.processes: {ex.processes} worker processes need at least as many "
                         f"executor.cores (got {ex.cores})")
    try:
        if parse_bytes(str(ex.memory)) <= 0:
            raise ValueError
    except ValueError:
        raise ValueError(f"executor.memory: {ex.memory!r} is not a size like '4GiB' (per job)") from None
    if not _WALLTIME.match(str(ex.walltime)):
        raise ValueError(f"executor.walltime: {ex.walltime!r} is not a Slurm time (HH:MM:SS or D-HH:MM:SS)")
    if not float(ex.death_timeout) > 0:   # NaN too
        raise ValueError(f"executor.death_timeout: must be > 0 s, got {ex.death_timeout}")
    bad = [d for d in ex.job_extra_directives if not str(d).startswith("-")]
    if bad:
        raise ValueError(f"executor.job_extra_directives: {bad[0]!r} is not an sbatch option (like '--qos=debug')")
    if ex.python is not None and shutil.which(str(ex.python)) is None and not Path(str(ex.python)).is_file():
        raise ValueError(f"executor.python: {ex.python!r} is not an interpreter on this machine")


def _queue(ex) -> str:
    return f"queue {ex.queue!r}" if ex.queue else "the default queue"


def _squeue(ids) -> dict:
    """``{job id: (name, state, reason)}`` of the listed jobs that Slurm still knows (queued or running)."""
    if not ids:
        return {}
    try:
        res = subprocess.run(["squeue", "-h", "-j", ",".join(sorted(ids)), "-o", "%i|%j|%T|%r"],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError) as exc:   # a slow controller: we only lose information
        log.warning("slurm: squeue did not answer (%s)", type(exc).__name__)
        return {}
    out = {}
    for line in res.stdout.splitlines():
        parts = line.strip().split("|")
        if len(parts) == 4:
            out[parts[0]] = tuple(parts[1:])
    return out


def _scancel(ids) -> None:
    if ids:
        try:
            subprocess.run(["scancel", *sorted(ids)], capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.SubprocessError) as exc:
            log.warning("slurm: scancel %s failed (%s): cancel them by hand", " ".join(sorted(ids)),
                        type(exc).__name__)


def cancel_orphans(jobs_file: Path) -> list[str]:
    """Cancel the jobs an earlier, killed driver left in ``jobs_file`` that Slurm still runs; their ids."""
    try:
        ids = set(json.loads(jobs_file.read_text())["jobs"])
    except (OSError, ValueError, KeyError, TypeError):
        return []
    alive = [i for i, (name, _, _) in _squeue(ids).items() if name == JOB_NAME]
    if alive:
        log.warning("slurm: cancelling %d job(s) of an earlier run that did not end (%s)", len(alive),
                    ", ".join(alive))
        _scancel(alive)
    jobs_file.unlink(missing_ok=True)
    return alive


class SlurmJobs:
    """The run's ``SLURMCluster`` with its jobs kept at ``executor.jobs`` and their ids recorded."""

    def __init__(self, ex, folder: Path | None):
        from dask_jobqueue import SLURMCluster

        self.ex, self.jobs = ex, int(ex.jobs)
        self.seen: set[str] = set()
        self.jobs_file = None if folder is None else Path(folder) / JOBS_FILE
        if self.jobs_file is not None:
            cancel_orphans(self.jobs_file)
        logs = ex.log_directory or (None if folder is None else str(Path(folder) / "slurm-logs"))
        self.log_dir = None if logs is None else Path(logs)
        self._made_log_dir = self.log_dir is not None and not self.log_dir.exists()
        kwargs = dict(
            job_name=JOB_NAME, cores=int(ex.cores), processes=int(ex.processes), memory=str(ex.memory),
            walltime=str(ex.walltime), queue=ex.queue, account=ex.account,
            job_extra_directives=[str(d) for d in ex.job_extra_directives],
            python=str(ex.python) if ex.python else sys.executable,
            local_directory=ex.local_directory, log_directory=None if self.log_dir is None else str(self.log_dir),
            interface=ex.interface, death_timeout=float(ex.death_timeout),
            scheduler_options={"dashboard_address": ":0"},
            job_script_prologue=[config_export()],   # the workers' dask config (pipeline.campaign.workers)
        )
        self.cluster = SLURMCluster(**kwargs)
        self.keeper = None

    def test_only(self) -> None:
        """``sbatch --test-only`` of the worker job: a request SLURM can never grant, refused before submitting."""
        with tempfile.NamedTemporaryFile("w", suffix=".sh", delete=False) as f:
            f.write(self.cluster.job_script())
        try:
            res = subprocess.run(["sbatch", "--test-only", f.name], capture_output=True, text=True, timeout=60)
        finally:
            Path(f.name).unlink(missing_ok=True)
        if res.returncode != 0:
            lines = [ln.replace("sbatch: error: ", "").strip() for ln in res.stderr.splitlines() if ln.strip()]
            why = "; ".join(dict.fromkeys(ln for ln in lines if not ln.startswith("Batch job submission")))
            raise SlurmError(f"executor.queue: SLURM refuses the worker job (cores={self.ex.cores}, "
                             f"memory={self.ex.memory}, walltime={self.ex.walltime}) on {_queue(self.ex)}: "
                             f"{why or 'sbatch failed'}")

    def start(self, timeout: float):
        """Submit the jobs and wait for a first worker; returns the connected client.

        On failure the caller closes this (:meth:`close` cancels what was submitted).
        """
        from dask.distributed import Client

        self.test_only()
        t0 = time.monotonic()
        self.cluster.scale(jobs=self.jobs)
        self._start_keeper()
        client = Client(self.cluster)
        try:
            client.wait_for_workers(1, timeout=timeout)
            self.first_worker_s = time.monotonic() - t0
            log.info("slurm: first worker %.1f s after submitting %d job(s) on %s", self.first_worker_s,
                     self.jobs, _queue(self.ex))
        except (OSError, TimeoutError):
            self._record()
            states = _squeue(self.seen)
            why = ", ".join(f"job {i} {s}" + (f": {r}" if r and r != "None" else "")
                            for i, (_, s, r) in sorted(states.items())) or "no job was accepted"
            client.close()
            raise SlurmError(f"executor.queue: no SLURM worker job started on {_queue(self.ex)} within "
                             f"{timeout:g} s ({why}); the jobs were cancelled "
                             f"(executor.connect_timeout sets the wait)") from None
        return client

    def _start_keeper(self) -> None:
        from tornado.ioloop import PeriodicCallback

        self.keeper = PeriodicCallback(self._keep, _KEEP_EVERY_MS)
        self.cluster.loop.add_callback(self.keeper.start)

    def _keep(self) -> None:
        """On the cluster's event loop: record new job ids; replace jobs that ended."""
        from distributed.core import Status

        if self.cluster.status != Status.running:
            return
        self._record()
        if len(self.cluster.workers) < self.jobs:
            log.warning("slurm: %d of %d worker jobs left; submitting a replacement", len(self.cluster.workers),
                        self.jobs)
            self.cluster.scale(jobs=self.jobs)

    def _record(self) -> None:
        ids = {str(j.job_id) for j in list(self.cluster.workers.values()) if getattr(j, "job_id", None)}
        if ids - self.seen:
            self.seen |= ids
            if self.jobs_file is not None:
                tmp = self.jobs_file.with_suffix(".tmp")
                tmp.write_text(json.dumps({"jobs": sorted(self.seen, key=int)}) + "\n")
                tmp.replace(self.jobs_file)

    def job_ids(self) -> list[str]:
        """Every SLURM job this run submitted (replacements included), in submission order."""
        self._record()
        return sorted(self.seen, key=int)

    def close(self) -> None:
        """Cancel every job of the run, stop the cluster, remove the jobs file (and an empty log folder)."""
        try:
            if self.keeper is not None:
                self.cluster.loop.add_callback(self.keeper.stop)
            self._record()
            self.cluster.close(timeout=20)
        except Exception:   # noqa: BLE001 -- scancel below is what must happen
            pass
        _scancel(self.seen)   # idempotent: a job dask-jobqueue cancelled already is simply gone
        if self.jobs_file is not None:
            self.jobs_file.unlink(missing_ok=True)
            self.jobs_file.with_suffix(".tmp").unlink(missing_ok=True)
        if self._made_log_dir:
            try:
                self.log_dir.rmdir()
            except OSError:
                pass
