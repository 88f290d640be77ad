"""``executor=slurm`` and sweeps on SLURM (Hydra's submitit launcher), against a real Slurm.

The ``slurm`` fixture gives a one-node Slurm on 127.0.0.1 (Debian's
slurm-wlm 22.05 with munge: ``.ci/slurm``); without one these tests are
skipped with the reason. Each run is compared with one uninterrupted
``executor=local`` run of the same campaign: the data must be identical bit
for bit. The worker jobs run this interpreter (a shared file system, as on a
cluster).
"""

import json
import signal
import subprocess
import sys
import time

import pytest

from pipeline.campaign import store
from pipeline.campaign.slurm import JOB_NAME, JOBS_FILE
from tests.campaign.conftest import (LONG, assert_same_data, chunk_files, run_cli, run_until, squeue, start_cli,
                                     wait_until_gone)

pytestmark = [pytest.mark.slow, pytest.mark.slurm]

SLURM = ("executor=slurm", "executor.jobs=2", "executor.memory=2GiB", "executor.walltime=00:15:00")


def _job_ids(out_dir) -> list[str]:
    """The ids a live run lists in its jobs file."""
    return json.loads((out_dir / JOBS_FILE).read_text())["jobs"]


def _stored_ids(out_dir) -> list[str]:
    return json.loads(store.read_attrs(out_dir / "data.zarr")["slurm_job_ids"])


def test_a_cancelled_worker_job_is_replaced_and_changes_nothing(long_reference, slurm, tmp_path, monkeypatch):
    # One worker job: once it is cancelled the run can only finish on its replacement, however fast it goes.
    # A lost worker is given up after distributed.deploy.lost-worker-timeout (15 s by default, for workers
    # that reconnect): 2 s here, to keep the test short.
    monkeypatch.setenv("DASK_DISTRIBUTED__DEPLOY__LOST_WORKER_TIMEOUT", "2s")
    out_dir = tmp_path / "run"
    cancelled = []

    def cancel_one(proc):
        cancelled.append(_job_ids(out_dir)[0])
        subprocess.run(["scancel", cancelled[0]], check=True, timeout=30)

    one_job = tuple(a for a in SLURM if not a.startswith("executor.jobs=")) + ("executor.jobs=1",)
    rc, out, err, at = run_until((*LONG, *one_job, f"results_dir={out_dir}"), 8, cancel_one)
    assert rc == 0, err[-3000:]
    assert at is not None and at[0] < at[1], f"the job was not cancelled mid-run ({at})"
    assert "Traceback" not in out + err, err[-3000:]
    assert_same_data(long_reference.arrays, out_dir, "slurm with a cancelled worker job vs local")
    ids = _stored_ids(out_dir)
    assert cancelled[0] in ids and len(ids) >= 2, f"no replacement job was submitted: {ids}"
    assert "submitting a replacement" in out
    assert not squeue(set(ids)), "the run's jobs outlived it"
    assert not (out_dir / JOBS_FILE).exists()
    logs = sorted(p.name for p in (out_dir / "slurm-logs").iterdir())
    assert f"{JOB_NAME}-{ids[0]}.err" in logs, logs
    print(f"job {cancelled[0]} cancelled after {at[0]} of {at[1]} batches; jobs {ids}; identical to local")


def test_sigterm_cancels_the_jobs_and_leaves_a_resumable_store(slurm, tmp_path):
    out_dir = tmp_path / "run"
    seen = []

    def terminate(proc):
        seen.extend(_job_ids(out_dir))
        proc.send_signal(signal.SIGTERM)   # what scancel of the driver's own job, or a batch system's stop, sends

    t0 = []
    rc, out, err, at = run_until((*LONG, *SLURM, f"results_dir={out_dir}"), 4,
                                 lambda proc: (t0.append(time.monotonic()), terminate(proc)))
    stopped = time.monotonic() - t0[0]
    assert rc == 130, err[-2000:]
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "rerun" in lines[0], err[-2000:]
    assert stopped < 30, f"{stopped:.1f} s to stop"
    assert seen and not squeue(set(seen)), f"jobs left after SIGTERM: {squeue(set(seen))}"
    assert not (out_dir / JOBS_FILE).exists() and not (out_dir / "run.lock").exists()
    assert 0 < store.done_mask(out_dir / "data.zarr").sum()


def test_a_sigkilled_driver_leaves_jobs_that_end_and_a_resumable_store(long_reference, slurm, tmp_path):
    out_dir = tmp_path / "run"
    args = (*LONG, *SLURM, f"results_dir={out_dir}")
    rc, _, _, at = run_until(args, 8, lambda proc: proc.kill())
    assert rc == -9 and at is not None
    ids = _job_ids(out_dir)   # the killed driver could not remove its list
    gone = wait_until_gone(ids, 60)   # its workers lose their scheduler: they stop, and their jobs end
    assert gone is not None, f"the jobs of a SIGKILLed driver are still there after 60 s: {squeue(set(ids))}"
    done = store.done_mask(out_dir / "data.zarr")
    res = run_cli(*args, "progress=false")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{int((~done).sum())} batches left" in res.stdout
    assert "cancelling" not in res.stdout + res.stderr   # nothing left to cancel
    assert_same_data(long_reference.arrays, out_dir, "slurm, driver SIGKILLed, resumed")
    print(f"driver killed after {at[0]} of {at[1]} batches; its running jobs ended {gone:.1f} s later; "
          f"the rerun computed {int((~done).sum())}")


def test_the_next_run_cancels_the_queued_jobs_a_sigkilled_driver_left(long_reference, slurm, tmp_path):
    # Jobs still queued when their driver dies would start later, only to wait death_timeout s for it:
    # the next run in the folder cancels them before it submits its own.
    out_dir = tmp_path / "run"
    proc = start_cli(*LONG, *SLURM, f"results_dir={out_dir}", "executor.job_extra_directives=['--begin=now+3600']")
    deadline = time.monotonic() + 60
    while not (out_dir / JOBS_FILE).exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    ids = _job_ids(out_dir)
    proc.kill()
    proc.communicate(timeout=30)
    assert {s for _, s in squeue(set(ids)).values()} == {"PENDING"} and len(squeue(set(ids))) == len(ids)
    res = run_cli(*LONG, *SLURM, f"results_dir={out_dir}", "progress=false")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"cancelling {len(ids)} job(s) of an earlier run" in res.stdout + res.stderr, res.stdout[-2000:]
    assert not squeue(set(ids))
    assert_same_data(long_reference.arrays, out_dir, "slurm, driver SIGKILLed while queued, rerun")
    assert not set(ids) & set(_stored_ids(out_dir))


@pytest.mark.parametrize("override, expect", [
    ("executor.memory=100TiB", "SLURM refuses the worker job"),
    ("executor.queue=nosuchqueue", "SLURM refuses the worker job"),
])
def test_a_job_slurm_can_never_run_is_refused_in_one_line(slurm, tmp_path, override, expect):
    out_dir = tmp_path / "never" / "run"
    before = squeue()
    res = run_cli("study=convergence", "scale=smoke", *SLURM, override, f"results_dir={out_dir}")
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "executor.queue" in lines[0] and expect in lines[0], res.stderr
    assert not (tmp_path / "never").exists(), "a refused run wrote files"
    assert set(squeue()) <= set(before), "a refused run submitted jobs"


def test_no_job_starting_in_time_is_one_line_and_cancels_the_jobs(slurm, tmp_path):
    out_dir = tmp_path / "late" / "run"
    t0 = time.monotonic()
    res = run_cli("study=convergence", "scale=smoke", *SLURM, "executor.connect_timeout=4",
                  "executor.job_extra_directives=['--begin=now+3600']", f"results_dir={out_dir}")
    took = time.monotonic() - t0
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "no SLURM worker job started on the default queue within 4 s" in lines[0], res.stderr
    assert "PENDING" in lines[0] and "BeginTime" in lines[0], lines[0]
    assert not (tmp_path / "late").exists(), "a run that never connected wrote files"
    assert not {j for j, (name, _) in squeue().items() if name == JOB_NAME}, "its pending jobs were not cancelled"
    assert took < 60, f"{took:.0f} s"


SWEEP = ("-m", "study=convergence", "scale=smoke", "study.n_screens=24", "study.record_at=[1,2,5,10,20,50]",
         "seed=0,1", "hydra/launcher=submitit_slurm", "hydra.launcher.timeout_min=10", "hydra.launcher.cpus_per_task=1",
         "hydra.launcher.mem_gb=2", "executor.n_workers=1", "progress=false", "progress_interval=0")


def _job_folder(root, seed):
    return next((root / "multirun").glob(f"*seed={seed},*"))


def test_a_sweep_on_slurm_with_a_cancelled_job_reruns_only_that_job(slurm, tmp_path):
    import numpy as np

    root = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *SWEEP, f"results_dir={root}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    victim, deadline = None, time.monotonic() + 120
    while victim is None and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.3)
        try:
            done = store.done_mask(_job_folder(root, 0) / "data.zarr")
        except (StopIteration, OSError, KeyError, ValueError):
            continue
        if done.sum() >= 2:
            victim = next((j for j in squeue() if j.endswith("_0")), "")   # the array task of seed=0
            assert victim, "the seed=0 job finished before it could be cancelled"
            subprocess.run(["scancel", victim], check=True, timeout=30)
    out, _ = proc.communicate(timeout=180)
    assert victim is not None, out[-3000:]
    assert proc.returncode != 0, "the sweep's driver did not report the cancelled job"
    assert "interrupted; what was computed is stored in" in out, out[-3000:]
    wait_until_gone(set(squeue()), 120)   # the other job finishes on its own
    seed0, seed1 = _job_folder(root, 0), _job_folder(root, 1)
    assert not store.done_mask(seed0 / "data.zarr").all()
    assert store.done_mask(seed1 / "data.zarr").all()
    untouched = chunk_files(seed1 / "data.zarr")

    res = subprocess.run([sys.executable, "-m", "pipeline", *SWEEP, f"results_dir={root}"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    assert store.done_mask(seed0 / "data.zarr").all()
    after = chunk_files(seed1 / "data.zarr")
    assert {f: after.get(f) for f in untouched if f.parent.name != "done"} == \
           {f: s for f, s in untouched.items() if f.parent.name != "done"}, "the finished job's data were rewritten"
    job_logs = "".join(p.read_text() for p in (root / "multirun" / ".submitit").rglob("*_log.out"))
    assert f"resuming {seed1 / 'data.zarr'}: 0 batches left" in job_logs

    res = run_cli("collect", f"results_dir={root / 'multirun'}")
    assert res.returncode == 0, res.stderr[-2000:]
    import xarray as xr

    sweep = xr.open_zarr(str(root / "multirun" / "sweep.zarr"))
    assert list(sweep["seed"].values) == [0, 1]
    assert np.isfinite(sweep["error_gs"].values).all()
