"""One run per results folder: a lock file naming its holder.

``<results_dir>/run.lock`` holds the pid, host and start time of the run
that owns the folder. It is created atomically with its content (a hard link
of a fully written temporary file), so no reader ever sees an empty lock. A
lock whose process is gone (same host, pid not running) is stale: the next
run takes it over with a warning. A lock from another host cannot be checked
and is always honoured.
"""

from __future__ import annotations

import json
import logging
import os
import socket
from pathlib import Path

from pipeline.campaign.stamps import now

log = logging.getLogger(__name__)

LOCK = "run.lock"


class LockedError(RuntimeError):
    """The results folder belongs to another live run; the message is one line."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's process: alive
        return True
    return True


def _read(path: Path) -> dict | None:
    try:
        holder = json.loads(path.read_text())
        return holder if isinstance(holder, dict) else None
    except (OSError, ValueError):
        return None


class ResultsLock:
    """Hold ``folder/run.lock`` for the duration of a ``with`` block.

    Parameters
    ----------
    folder : pathlib.Path
        The results folder (it must exist).
    """

    def __init__(self, folder: Path):
        self.path = Path(folder) / LOCK
        self.me = {"pid": os.getpid(), "host": socket.gethostname(), "started": now()}

    def _try_create(self) -> bool:
        tmp = self.path.with_name(f".{LOCK}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self.me) + "\n")
        try:
            os.link(tmp, self.path)        # atomic, and fails if the lock exists
            return True
        except FileExistsError:
            return False
        finally:
            tmp.unlink(missing_ok=True)

    def acquire(self) -> None:
        """Take the lock, or raise :class:`LockedError` naming the live holder."""
        for _ in range(3):
            if self._try_create():
                return
            holder = _read(self.path)
            if holder is None:
                # Unreadable: half-deleted by another run, or not ours to judge.
                raise LockedError(f"results_dir: {self.path.parent} is locked by {self.path} (unreadable); "
                                  "delete it if no run uses this folder")
            pid, host = int(holder.get("pid", -1)), str(holder.get("host", "?"))
            if host == self.me["host"] and not _alive(pid):
                log.warning("results_dir: taking over the stale lock of pid %d on %s (started %s), "
                            "a run that did not finish", pid, host, holder.get("started", "?"))
                self.path.unlink(missing_ok=True)
                continue
            raise LockedError(f"results_dir: {self.path.parent} is in use by pid {pid} on host {host} "
                              f"(since {holder.get('started', '?')}; lock {self.path})")
        raise LockedError(f"results_dir: could not take {self.path}: other runs keep taking it")

    def release(self) -> None:
        """Remove the lock if it is still this process's."""
        holder = _read(self.path)
        if holder is not None and holder.get("pid") == self.me["pid"] and holder.get("host") == self.me["host"]:
            self.path.unlink(missing_ok=True)

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()
        return False
