"""Real faults against the engine: SIGKILL at random moments, a crash inside a batch's write, Ctrl-C.

Every outcome is compared with one uninterrupted run of the same campaign:
the data must be identical bit for bit, every case done, and no chunk of a
case that was already done when the run died may be written again.
Set ``FAULT_SEED`` to replay the kill moments of a failed run (the seed is
printed, and pytest shows it with the failure).
"""

import os
import signal
import time

import numpy as np
import pytest
import zarr

from pipeline.campaign import engine, store
from tests.campaign.conftest import (LONG, alive, children, chunk_files, reproducible_arrays, rewritten_done_chunks,
                                     run_cli, start_cli)

pytestmark = pytest.mark.slow


def _same(ref: dict, path, what: str) -> None:
    got = reproducible_arrays(path)
    assert set(got) == set(ref), what
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{what}: {k}")
    assert np.all(got["done"] == 1), what


def test_one_local_worker_gives_the_same_data(long_reference, tmp_path):
    res = run_cli(*LONG, f"results_dir={tmp_path}", "progress=false", "executor.n_workers=1")
    assert res.returncode == 0, res.stderr[-2000:]
    _same(long_reference.arrays, tmp_path, "1 worker vs 2")


def test_sigkill_at_random_moments_then_rerun(long_reference, tmp_path):
    seed = int(os.environ.get("FAULT_SEED", time.time_ns() % 2**31))
    moments = np.sort(np.random.default_rng(seed).uniform(1.0, 0.9 * long_reference.wall, size=3))
    print(f"FAULT_SEED={seed}: SIGKILL after {np.round(moments, 2).tolist()} s of a {long_reference.wall:.1f} s run")
    outcomes = []
    for k, moment in enumerate(moments):
        out = tmp_path / f"kill{k}"
        args = (*LONG, f"results_dir={out}", "progress=false")
        proc = start_cli(*args)
        time.sleep(moment)
        workers = children(proc.pid)
        proc.kill()
        proc.communicate()
        deadline = time.monotonic() + 30
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(alive(w) for w in workers), f"kill {k}: the killed run's workers outlived it"

        path = out / "data.zarr"
        if path.exists():
            before, done_before = chunk_files(path), store.done_mask(path)
        else:
            before, done_before = {}, None
        res = run_cli(*args)
        assert res.returncode == 0, f"kill {k} at {moment:.2f} s, seed {seed}: {res.stderr[-2000:]}"
        if (out / "run.lock").exists() or "stale lock" in res.stdout:
            assert "stale lock" in res.stdout
        assert not (out / "run.lock").exists()
        if done_before is not None:
            left = int((~done_before).sum())
            assert f"{left} batches left" in res.stdout, (k, moment, seed)
            rewritten, checked = rewritten_done_chunks(path, before, done_before)
            assert rewritten == 0, f"kill {k}: {rewritten} of {checked} chunks of done cases rewritten (seed {seed})"
            outcomes.append((round(float(moment), 2), int(done_before.sum()), left, checked, rewritten))
        else:
            outcomes.append((round(float(moment), 2), "no store yet"))
        _same(long_reference.arrays, out, f"kill {k} at {moment:.2f} s (seed {seed})")
    print("moment s, cases done at the kill, batches the rerun computed, done chunks checked, rewritten:", outcomes)


def test_crash_inside_a_batch_write_leaves_it_not_done(tmp_path, make_cfg, monkeypatch):
    """An exception between a batch's arrays (a full disk, say) marks nothing of it done."""
    args = ("study=convergence", "scale=smoke", "progress=false", "executor.n_workers=1",
            f"cache_dir={tmp_path / 'cache'}")
    ref = tmp_path / "ref"
    engine.run(make_cfg(*args, f"results_dir={ref}"))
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
        engine.run(cfg)
    monkeypatch.undo()
    assert writes[:2] and store.DONE not in writes, writes
    done = store.done_mask(crashed / "data.zarr")
    region = calls[2]
    assert not done[region["D_over_r0"], region["screen"]].any()
    assert done.sum() == 2
    errors = zarr.open_group(str(crashed / "data.zarr"), mode="r")["error_gs"][...]
    assert np.all(np.isfinite(errors[done])), "a case marked done holds unwritten values"
    assert not (crashed / "run.lock").exists()
    engine.run(cfg)
    _same(reproducible_arrays(ref), crashed, "rerun after the crash")


def test_ctrl_c_stops_within_seconds_and_resumes(long_reference, tmp_path):
    args = (*LONG, f"results_dir={tmp_path}", "progress=false")
    proc = start_cli(*args)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        path = tmp_path / "data.zarr"
        if path.exists() and 0 < store.done_mask(path).sum():
            break
        time.sleep(0.2)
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
    _same(long_reference.arrays, tmp_path, "Ctrl-C and rerun")
    print(f"Ctrl-C: stopped in {stopped:.1f} s with {int(done.sum())} of {done.size} cases stored")
