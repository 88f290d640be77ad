"""``python -m pipeline`` in a fork of a process that has already imported it, for runs that end before any work.

A refused run (bad config, bad store, bad recording) costs its interpreter's
start and imports, about 2 s of CPU, and little else; the suite has some
eighty of them. Here one server process (``python -m tests.cli_fork``,
started on first use) imports :mod:`pipeline.cli` and the campaign engine
once, and each run is a fresh process forked from it that executes
``pipeline/__main__.py`` as ``python -m pipeline`` would: the same ``sys.argv``, environment and working
directory, stdin from ``/dev/null``, its own stdout and stderr, the exit
status of its ``SystemExit`` (1 and the traceback for an exception) and the
interpreter's exit handlers run before it ends. What it does not repeat is
the interpreter's start and the imports. Campaigns that do work (a
LocalCluster, a store) run through a real ``python -m pipeline``
(:func:`tests.campaign.conftest.run_cli`), and
``tests/campaign/test_bad_input.py`` checks that a forked refusal prints
exactly what the real command prints.

The protocol is one JSON line per request on the server's stdin
(``{"id", "argv", "cwd", "env", "out", "err"}``) and one per event on its
stdout (``{"id", "pid"}`` once forked, ``{"id", "status"}`` once ended).
"""

from __future__ import annotations

import atexit
import itertools
import json
import os
import runpy
import selectors
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

# -- the server ---------------------------------------------------------------------------------


def _child(req: dict) -> None:
    """In the forked process: become ``python -m pipeline <argv>`` and exit with its status."""
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.close(null)
    for fd, path in ((1, req["out"]), (2, req["err"])):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(f, fd)
        os.close(f)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    import pipeline.cli

    sys.argv = [str(Path(pipeline.cli.__file__).with_name("__main__.py")), *req["argv"]]
    status = 0
    try:
        runpy.run_module("pipeline", run_name="__main__", alter_sys=True)
    except SystemExit as exc:   # as the interpreter turns it into a status
        if exc.code is None:
            status = 0
        elif isinstance(exc.code, int):
            status = exc.code
        else:
            print(exc.code, file=sys.stderr)
            status = 1
    except BaseException:   # noqa: BLE001 -- an uncaught exception: its traceback and status 1
        traceback.print_exc()
        status = 1
    try:
        atexit._run_exitfuncs()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


def serve() -> None:
    """Fork one child per request line on stdin; report each child's pid and exit status on stdout."""
    # What every child inherits: the CLI, and what a run imports before it can refuse a value or a store.
    import pipeline.campaign.engine  # noqa: F401
    import pipeline.campaign.executor  # noqa: F401
    import pipeline.campaign.lock  # noqa: F401
    import pipeline.cli  # noqa: F401

    def say(obj):
        os.write(1, (json.dumps(obj) + "\n").encode())

    sel = selectors.DefaultSelector()
    sel.register(0, selectors.EVENT_READ)
    running, pending, open_ = {}, b"", True
    while open_ or running:
        if open_ and sel.select(timeout=0.02):
            chunk = os.read(0, 1 << 20)
            open_ = bool(chunk)
            pending += chunk
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                req = json.loads(line)
                pid = os.fork()
                if pid == 0:
                    _child(req)
                running[pid] = req["id"]
                say({"id": req["id"], "pid": pid})
        elif not open_:
            time.sleep(0.02)
        while running:
            pid, wstatus = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            say({"id": running.pop(pid), "status": os.waitstatus_to_exitcode(wstatus)})


# -- the client ---------------------------------------------------------------------------------


class _Server:
    """The running server, its reader thread and the replies it has sent, by request id."""

    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, "-m", "tests.cli_fork"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, cwd=Path(__file__).resolve().parents[1])
        self.ids, self.lock, self.replies, self.events = itertools.count(), threading.Lock(), {}, {}
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self.lock:
                self.replies.setdefault(msg["id"], {}).update(msg)
                event = self.events.get(msg["id"])
            if event is not None:
                event.set()

    def run(self, req: dict, timeout: float) -> int:
        event = threading.Event()
        with self.lock:
            req["id"] = next(self.ids)
            self.events[req["id"]] = event
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            self.proc.stdin.flush()
        deadline = time.monotonic() + timeout   # for the run as a whole, its pid's message included
        while True:
            if not event.wait(max(0.0, deadline - time.monotonic())):
                pid = self.replies.get(req["id"], {}).get("pid")
                if pid is not None:
                    os.kill(pid, signal.SIGKILL)
                raise subprocess.TimeoutExpired(["python", "-m", "pipeline", *req["argv"]], timeout)
            with self.lock:
                reply = self.replies[req["id"]]
                if "status" in reply:
                    del self.replies[req["id"]], self.events[req["id"]]
                    return reply["status"]
                event.clear()


_SERVER: _Server | None = None
_START = threading.Lock()


def run_cli_forked(*args, cwd=None, env=None, timeout=120) -> subprocess.CompletedProcess:
    """Run ``python -m pipeline *args`` forked from a process that imported it; a CompletedProcess.

    For runs that are refused before any work: a run that starts a
    LocalCluster belongs in :func:`tests.campaign.conftest.run_cli`.
    """
    global _SERVER
    with _START:
        if _SERVER is None or _SERVER.proc.poll() is not None:
            _SERVER = _Server()
    with tempfile.TemporaryDirectory() as tmp:
        out, err = os.path.join(tmp, "stdout"), os.path.join(tmp, "stderr")
        for path in (out, err):   # there even if the child dies before it opens them
            Path(path).touch()
        status = _SERVER.run({"argv": [str(a) for a in args], "cwd": str(cwd or Path.cwd()),
                              "env": dict(os.environ if env is None else env), "out": out, "err": err}, timeout)
        stdout, stderr = Path(out).read_text(), Path(err).read_text()
    return subprocess.CompletedProcess(["python", "-m", "pipeline", *args], status, stdout, stderr)


if __name__ == "__main__":
    serve()
