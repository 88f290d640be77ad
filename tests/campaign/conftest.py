import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra

from pipeline.config import register
from studies import REGISTRY
from studies import run as run_study


@pytest.fixture
def make_cfg():
    """Compose the app's config as the CLI would, with overrides."""
    register(REGISTRY.values())

    def _make(*overrides):
        GlobalHydra.instance().clear()
        with initialize_config_module(config_module="conf", version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))

    yield _make
    GlobalHydra.instance().clear()


def run_counting_writes(cfg) -> list:
    """``run_study(cfg)`` in this process; returns the regions it wrote (batches recomputed)."""
    from pipeline.campaign import engine, store

    written, original = [], store.write_region

    def spy(path, region, *args, **kw):
        written.append(dict(region))
        return original(path, region, *args, **kw)

    store.write_region = spy
    try:
        run_study(cfg)
    finally:
        store.write_region = original
    return written


def run_cli(*args, cwd=None, timeout=300):
    """Run ``python -m pipeline`` in a subprocess; returns the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True,
                          cwd=cwd or Path.cwd(), timeout=timeout)


# A smoke campaign long enough to interrupt (96 one-case batches, ~10 s of compute on 2 cores).
LONG = ("study=convergence", "scale=smoke", "study.n_screens=48", "study.record_at=[1,2,5,10,20,50,100]")


def _as_from_a_terminal():
    # A shell that starts a job in the background without job control (CI scripts, nohup ... &) hands it
    # SIGINT ignored, and Python then keeps it ignored: restore the default, as a terminal's job has it.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_cli(*args, **popen):
    """``python -m pipeline`` in the background, in its own session (so a signal reaches it alone), with
    SIGINT at its default whatever this process inherited."""
    return subprocess.Popen([sys.executable, "-m", "pipeline", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_as_from_a_terminal, **popen)


def reproducible_arrays(path) -> dict:
    """Every data variable of a store that a rerun must reproduce bit for bit (all but timings), and ``done``."""
    import xarray as xr

    from pipeline.campaign import store
    from studies import REGISTRY

    ds = xr.open_zarr(str(path / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    study = REGISTRY[ds.attrs["study"]]
    timings = {k for k, v in study.layout(_stored_config(ds)).get("", None).variables.items()
               if not v.reproducible} if study.groups is None else set()
    return {k: ds[k].values for k in ds.data_vars if k not in timings}


def assert_same_data(ref: dict, path, what: str) -> None:
    """The store at ``path`` holds ``ref``'s reproducible arrays bit for bit, every case done."""
    import numpy as np

    got = reproducible_arrays(path)
    assert set(got) == set(ref), what
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{what}: {k}")
    assert np.all(got["done"] == 1), what


def _stored_config(ds):
    from omegaconf import OmegaConf

    return OmegaConf.create(ds.attrs["config"])


def chunk_files(path) -> dict:
    """``{chunk file: (inode, mtime_ns)}`` of every array in a store; zarr replaces a chunk it rewrites."""
    out = {}
    for f in Path(path).rglob("*"):
        if f.is_file() and not f.name.startswith("."):
            st = f.stat()
            out[f] = (st.st_ino, st.st_mtime_ns)
    return out


def rewritten_done_chunks(path, before: dict, done_before) -> tuple[int, int]:
    """``(chunks of done cases rewritten, chunks of done cases checked)`` since the snapshot ``before``.

    A chunk belongs to done cases when every case its region covers was done
    at the snapshot (case dims a variable lacks cover all their cases).
    """
    import zarr

    root = zarr.open_group(str(path), mode="r")
    case_dims = list(root["done"].attrs["_ARRAY_DIMENSIONS"])
    checked = rewritten = 0
    for name, arr in root.arrays():
        dims = list(arr.attrs["_ARRAY_DIMENSIONS"])
        if not set(dims) & set(case_dims):
            continue
        for f, stat in before.items():
            if f.parent.name != name or f.parent.parent != Path(path):
                continue
            idx = [int(i) for i in f.name.split(".")]
            sel = tuple(slice(idx[dims.index(d)] * arr.chunks[dims.index(d)],
                              (idx[dims.index(d)] + 1) * arr.chunks[dims.index(d)]) if d in dims else slice(None)
                        for d in case_dims)
            if not done_before[sel].all():
                continue
            checked += 1
            st = f.stat() if f.exists() else None
            rewritten += st is None or (st.st_ino, st.st_mtime_ns) != stat
    return rewritten, checked


def children(pid: int) -> list[int]:
    """The live descendants of ``pid`` (Linux /proc): its children and theirs, e.g. workers forked by a forkserver."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids = [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
        for c in kids:
            out += [c, *children(c)]
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.fixture(scope="session")
def long_reference(tmp_path_factory):
    """One uninterrupted run of :data:`LONG` through the CLI, 2 local workers: data and wall time."""
    from types import SimpleNamespace

    from tests.conftest import built_once

    out, res = built_once(tmp_path_factory, "long-ref", (*LONG, "progress=false", "executor.n_workers=2"), 300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stdout + res.stderr and not res.stderr.strip(), res.stderr[-2000:]
    return SimpleNamespace(path=out, arrays=reproducible_arrays(out), wall=res.wall)


PROGRESS = re.compile(r"(\d+)/(\d+) batches")


def run_until(args, when_done: int, action):
    """Run the CLI, call ``action(proc)`` once ``when_done`` batches are stored; returns ``(rc, stdout, stderr, at)``.

    ``at`` is ``(batches stored, batches in all)`` when the action ran (None if never). Progress is
    read from the log lines a run prints when not on a terminal (asked for at every batch).
    """
    proc = start_cli(*args, "progress_interval=0")
    lines, err = queue.Queue(), []
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout], daemon=True).start()
    threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True).start()
    out, at = [], None
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            line = lines.get(timeout=0.1)
        except queue.Empty:
            continue
        out.append(line)
        m = PROGRESS.search(line)
        if at is None and m and int(m.group(1)) >= when_done:
            at = (int(m.group(1)), int(m.group(2)))
            action(proc)
    proc.wait(timeout=120)
    time.sleep(0.3)
    while not lines.empty():
        out.append(lines.get())
    return proc.returncode, "".join(out), "".join(err), at


SLURM_SCRIPT = Path(__file__).resolve().parents[2] / ".ci" / "slurm"


def _slurm_idle() -> bool:
    """True when ``sinfo`` (with this process's SLURM_CONF, if any) answers with an idle node."""
    if shutil.which("sinfo") is None:
        return False
    try:
        res = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return res.returncode == 0 and "idle" in res.stdout.split()


@pytest.fixture(scope="session")
def slurm():
    """A running one-node Slurm: the one ``SLURM_CONF`` names (``.ci/run`` starts it), else one this fixture
    starts as root with ``.ci/slurm`` (Debian's slurm-wlm installed) and stops at the end; else a skip with
    the reason. Its tests are all in ``test_slurm.py``, a file xdist runs on one worker (``--dist loadfile``):
    one Slurm, and a queue no other test submits to."""
    if os.environ.get("SLURM_CONF") and _slurm_idle():
        yield os.environ["SLURM_CONF"]
        return
    daemons = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])   # not on a user's PATH
    if shutil.which("slurmctld", path=daemons) is None or shutil.which("munged", path=daemons) is None:
        pytest.skip("Slurm is not installed (Debian: .ci/slurm install, as root); .ci/run installs and starts it")
    if os.geteuid() != 0:
        pytest.skip("starting slurmctld and slurmd needs root (.ci/run does, as root)")
    folder = tempfile.mkdtemp(prefix="gs-npwfs-slurm-")   # munged wants a socket folder all can traverse
    res = subprocess.run([str(SLURM_SCRIPT), "start", folder], capture_output=True, text=True, timeout=120)
    if res.returncode != 0:
        subprocess.run([str(SLURM_SCRIPT), "stop", folder], capture_output=True, timeout=60)
        pytest.fail(f"Slurm is installed but did not start: {(res.stderr or res.stdout).strip()[-500:]}")
    previous = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = f"{folder}/slurm.conf"
    try:
        yield os.environ["SLURM_CONF"]
    finally:
        subprocess.run([str(SLURM_SCRIPT), "stop", folder], capture_output=True, timeout=60)
        if previous is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = previous
        shutil.rmtree(folder, ignore_errors=True)


def squeue(ids=None) -> dict:
    """``{job id: (name, state)}`` of the queued or running SLURM jobs (only ``ids``, if given)."""
    res = subprocess.run(["squeue", "-h", "-o", "%i|%j|%T"], capture_output=True, text=True, timeout=30)
    out = {}
    for line in res.stdout.splitlines():
        jid, name, state = line.strip().split("|")
        if ids is None or jid in ids:
            out[jid] = (name, state)
    return out


def wait_until_gone(ids, timeout: float) -> float | None:
    """Seconds until none of ``ids`` is queued or running any more (None: still there after ``timeout``)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if not squeue(set(ids)):
            return time.monotonic() - t0
        time.sleep(0.5)
    return None
