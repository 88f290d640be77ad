"""Real faults against the engine: SIGKILL at random moments, a crash inside a batch's write, Ctrl-C.

Every outcome is compared with one uninterrupted run of the same campaign:
the data must be identical bit for bit, every case done, and no chunk of a
case that was already done when the run died may be written again.
Set ``FAULT_SEED`` to replay the kill moments of a failed run (the seed is
printed, and pytest shows it with the failure). One worker against two is
``test_engine.py::test_resume_gives_identical_arrays``; a distributed run,
``test_distributed.py``.
"""

import os
import signal
import time

import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.campaign import engine, store
from tests.campaign.conftest import (LONG, alive, assert_same_data, children, chunk_files, reproducible_arrays,
                                     rewritten_done_chunks, run_cli, run_until, start_cli)
from studies import run as run_study

pytestmark = pytest.mark.slow


def _sigkill(args, moment=None, after_batches=None):
    """Run the CLI and SIGKILL its driver at ``moment`` s, or once ``after_batches`` are stored.

    Returns the killed driver's worker pids and what was stored when it died.
    """
    kids = []

    def kill(proc):
        kids.extend(children(proc.pid))
        proc.kill()

    if after_batches is None:
        proc = start_cli(*args)
        time.sleep(moment)
        kill(proc)
        proc.communicate()
    else:
        run_until(args, after_batches, kill)
    return kids


def test_sigkill_at_random_moments_then_rerun(long_reference, tmp_path):
    """Three kills: one at a random time of the run (start-up, matrices, batches or the figures), two
    after a random number of stored batches; each rerun must finish the same campaign."""
    seed = int(os.environ.get("FAULT_SEED", time.time_ns() % 2**31))
    rng = np.random.default_rng(seed)
    n = len(long_reference.arrays["done"].ravel())
    plan = [dict(moment=float(rng.uniform(1.0, 0.9 * long_reference.wall)))]
    plan += [dict(after_batches=int(k)) for k in np.sort(rng.integers(1, n, size=2))]
    print(f"FAULT_SEED={seed}: SIGKILL {plan} ({long_reference.wall:.1f} s run, {n} batches)")
    outcomes = []
    for k, when in enumerate(plan):
        out = tmp_path / f"kill{k}"
        args = (*LONG, f"results_dir={out}", "progress=true")
        workers = _sigkill(args, **when)
        deadline = time.monotonic() + 30
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(alive(w) for w in workers), f"kill {k}: the killed run's workers outlived it"

        path = out / "data.zarr"
        if path.exists():
            before, done_before = chunk_files(path), store.done_mask(path)
            if not done_before.all():   # unfinished: no consolidated metadata, still readable
                assert not (path / ".zmetadata").exists()
                assert xr.open_zarr(str(path), consolidated=False)["done"].size == done_before.size
        else:
            before, done_before = {}, None
        res = run_cli(*args)
        assert res.returncode == 0, f"kill {k} {when}, seed {seed}: {res.stderr[-2000:]}"
        if (out / "run.lock").exists() or "stale lock" in res.stdout:
            assert "stale lock" in res.stdout
        assert not (out / "run.lock").exists()
        if done_before is not None:
            left = int((~done_before).sum())
            assert f"{left} batches left" in res.stdout, (k, when, seed)
            rewritten, checked = rewritten_done_chunks(path, before, done_before)
            assert rewritten == 0, f"kill {k}: {rewritten} of {checked} chunks of done cases rewritten (seed {seed})"
            outcomes.append((when, int(done_before.sum()), left, checked, rewritten))
        else:
            outcomes.append((when, "no store yet"))
        assert_same_data(long_reference.arrays, out, f"kill {k} {when} (seed {seed})")
    print("kill, cases done at the kill, batches the rerun computed, chunks of done cases checked, rewritten:",
          outcomes)


def test_crash_inside_a_batch_write_leaves_it_not_done(smoke_campaign, tmp_path, make_cfg, monkeypatch):
    """An exception between a batch's arrays (a full disk, say) marks nothing of it done; the rerun gives
    the numbers of the uninterrupted run (the shared smoke campaign's, on 2 workers: the same config)."""
    args = ("study=convergence", "scale=smoke", "progress=false", "executor.n_workers=1",
            f"cache_dir={tmp_path / 'cache'}")
    ref = smoke_campaign.root / "convergence"
    crashed = tmp_path / "crashed"
    cfg = make_cfg(*args, f"results_dir={crashed}")

    original, calls, writes = store.write_region, [], []
    setitem = zarr.Array.__setitem__

    def counting_write_region(path, region, *args, **kw):
        calls.append(dict(region))
        writes.clear()
        return original(path, region, *args, **kw)

    def failing_setitem(self, key, value):
        writes.append(self.path)
        if len(calls) == 3 and len(writes) == 3:   # the third batch: two arrays written, then the disk fills
            raise OSError("No space left on device (injected)")
        return setitem(self, key, value)

    monkeypatch.setattr(store, "write_region", counting_write_region)
    monkeypatch.setattr(zarr.Array, "__setitem__", failing_setitem)
    with pytest.raises(OSError, match="injected"):
        run_study(cfg)
    monkeypatch.undo()
    assert writes[:2] and store.DONE not in writes, writes
    done = store.done_mask(crashed / "data.zarr")
    region = calls[2]
    assert not done[region["D_over_r0"], region["screen"]].any()
    assert done.sum() == 2
    errors = zarr.open_group(str(crashed / "data.zarr"), mode="r")["error_gs"][...]
    assert np.all(np.isfinite(errors[done])), "a case marked done holds unwritten values"
    assert not (crashed / "run.lock").exists()
    run_study(cfg)
    assert_same_data(reproducible_arrays(ref), crashed, "rerun after the crash")


def test_ctrl_c_stops_within_seconds_and_resumes(long_reference, tmp_path):
    args = (*LONG, f"results_dir={tmp_path}", "progress=false")
    # One worker (not hashed: the same store) keeps the run going long after its first stored batch,
    # however fast the machine, so the signal finds it running.
    proc = start_cli(*args, "executor.n_workers=1")
    deadline = time.monotonic() + 120
    done_at_signal = None
    while time.monotonic() < deadline:
        path = tmp_path / "data.zarr"
        if path.exists() and 0 < (done_at_signal := store.done_mask(path)).sum():
            break
        time.sleep(0.05)
    assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before it could be interrupted"
    # The signal must find cases still to compute (a run past its last batch rightly ends with 0).
    assert done_at_signal is not None and done_at_signal.sum() < done_at_signal.size, "no case left to interrupt"
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)          # a terminal's Ctrl-C reaches the whole process group
    out, err = proc.communicate(timeout=60)
    stopped = time.monotonic() - t0
    assert proc.returncode == 130, err[-2000:]
    assert stopped < 10, f"took {stopped:.1f} s to stop"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "rerun" in lines[0], err[-3000:]
    assert "Traceback" not in out + err
    assert not (tmp_path / "run.lock").exists()
    done = store.done_mask(tmp_path / "data.zarr")
    assert 0 < done.sum() < done.size
    res = run_cli(*args)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"{int((~done).sum())} batches left" in res.stdout
    assert_same_data(long_reference.arrays, tmp_path, "Ctrl-C and rerun")
    print(f"Ctrl-C: stopped in {stopped:.1f} s with {int(done.sum())} of {done.size} cases stored")
