"""``executor=distributed`` against a real ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1.

A worker killed mid-run costs nothing but time: the scheduler reruns its
batches elsewhere and the data equal a local run's bit for bit. Losing the
scheduler ends the run with one line; rerunning against a new scheduler
resumes from the store.
"""

import json
import subprocess
import sys
import time

import pytest

from pipeline.campaign import store
from tests.campaign.conftest import LONG, assert_same_data, run_cli, run_until

pytestmark = pytest.mark.slow

class DaskCluster:
    """A scheduler and ``n`` single-threaded workers (no nanny: killing one loses it), as subprocesses."""

    def __init__(self, folder, n_workers: int):
        folder.mkdir(parents=True, exist_ok=True)
        sfile = folder / "scheduler.json"
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                           "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file",
                                           str(sfile)], **quiet)
        deadline = time.monotonic() + 60
        while not sfile.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(sfile.read_text())["address"]
        self.workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                          "--nthreads", "1", "--no-nanny", "--no-dashboard", "--death-timeout", "30"],
                                         **quiet) for _ in range(n_workers)]
        from dask.distributed import Client

        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(n_workers, timeout=60)

    def stop(self):
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.kill()
            p.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    made = []

    def start(n_workers=2, name="dask"):
        made.append(DaskCluster(tmp_path / name, n_workers))
        return made[-1]

    yield start
    for c in made:
        c.stop()


def test_a_worker_killed_mid_run_changes_nothing(long_reference, dask_cluster, tmp_path):
    dask = dask_cluster(2)
    victim = dask.workers[0]
    args = (*LONG, f"results_dir={tmp_path / 'run'}", "executor=distributed", f"executor.address={dask.address}")
    rc, out, err, at = run_until(args, 8, lambda proc: victim.kill())
    assert rc == 0, err[-3000:]
    assert at is not None and at[0] < at[1], f"the worker was not killed mid-run ({at})"
    assert victim.wait(timeout=10) is not None
    assert "Traceback" not in out + err, err[-3000:]
    assert_same_data(long_reference.arrays, tmp_path / "run", "distributed with a killed worker vs local")
    print(f"worker killed after {at[0]} of {at[1]} batches; the run completed on the other")


def test_losing_the_scheduler_ends_in_one_line_and_the_rerun_resumes(long_reference, dask_cluster, tmp_path):
    first = dask_cluster(2, "first")
    out_dir = tmp_path / "run"
    base = (*LONG, f"results_dir={out_dir}", "executor=distributed")
    t0 = []
    rc, out, err, at = run_until((*base, f"executor.address={first.address}"), 8,
                                 lambda proc: (first.scheduler.kill(), t0.append(time.monotonic())))
    ended = time.monotonic() - t0[0]
    assert rc == 2, (rc, err[-3000:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "lost the dask scheduler" in lines[0] and "rerun" in lines[0], err[-3000:]
    assert "Traceback" not in out
    assert ended < 30, f"{ended:.1f} s to notice the scheduler was gone"
    done = store.done_mask(out_dir / "data.zarr")
    assert 0 < done.sum() < done.size
    assert not (out_dir / "run.lock").exists()
    first.stop()

    second = dask_cluster(2, "second")
    res = run_cli(*base, f"executor.address={second.address}", "progress=false")
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"{int((~done).sum())} batches left" in res.stdout
    assert_same_data(long_reference.arrays, out_dir, "scheduler lost, resumed on another")
    print(f"scheduler killed after {at[0]} of {at[1]} batches; run ended {ended:.1f} s later; "
          f"the rerun computed {int((~done).sum())}")
