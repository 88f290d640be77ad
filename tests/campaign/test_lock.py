"""The results folder's lock: one live holder, named when refused; a dead holder's lock is taken over."""

import json
import os
import socket
import subprocess
import sys

import pytest

from pipeline.campaign.lock import LOCK, LockedError, ResultsLock


def _holder(folder, pid, host=None):
    (folder / LOCK).write_text(json.dumps({"pid": pid, "host": host or socket.gethostname(),
                                           "started": "2026-01-01T00:00:00+00:00"}))


def test_lock_names_its_holder_and_is_released(tmp_path):
    with ResultsLock(tmp_path):
        holder = json.loads((tmp_path / LOCK).read_text())
        assert holder["pid"] == os.getpid() and holder["host"] == socket.gethostname()
        with pytest.raises(LockedError, match=f"in use by pid {os.getpid()} on host {socket.gethostname()}"):
            ResultsLock(tmp_path).acquire()
    assert not (tmp_path / LOCK).exists()
    assert not list(tmp_path.iterdir()), "the lock left a temporary file"


def test_lock_of_a_dead_process_is_taken_over_with_a_warning(tmp_path, caplog):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    _holder(tmp_path, dead.pid)
    with caplog.at_level("WARNING"), ResultsLock(tmp_path):
        assert json.loads((tmp_path / LOCK).read_text())["pid"] == os.getpid()
    assert f"stale lock of pid {dead.pid}" in caplog.text


def test_lock_from_another_host_is_honoured(tmp_path):
    _holder(tmp_path, 1, host="some-other-node")
    with pytest.raises(LockedError, match="some-other-node"):
        ResultsLock(tmp_path).acquire()
    assert json.loads((tmp_path / LOCK).read_text())["host"] == "some-other-node"


def test_unreadable_lock_is_refused_not_deleted(tmp_path):
    (tmp_path / LOCK).write_text("")
    with pytest.raises(LockedError, match="unreadable"):
        ResultsLock(tmp_path).acquire()
    assert (tmp_path / LOCK).exists()


def test_release_leaves_another_holders_lock(tmp_path):
    lock = ResultsLock(tmp_path)
    lock.acquire()
    _holder(tmp_path, os.getpid() + 1)    # another run took it over meanwhile
    lock.release()
    assert (tmp_path / LOCK).exists()
