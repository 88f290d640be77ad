"""Every benchmark runs at a tiny size and prints its numbers, so that a change that breaks one fails here.

Only that they run and print what they measure is asserted (a ratio, a table row): their numbers are the
machine's and are read at full size, by hand. A benchmark added to ``benchmarks/`` without a run here fails
:func:`test_every_benchmark_is_run_by_a_test`.
"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
NUMBER = r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?"

#: benchmark -> (tiny arguments, a line its output must hold: a regular expression)
TINY = {
    "gs_iteration": (["--pupil", "16", "--repeats", "1", "--iterations", "2"], rf"^\s+ducc0\s+{NUMBER}"),
    "gs_masks": (["--pupil", "16", "--repeats", "1", "--iterations", "2"],
                 rf"^\s+zernike\s+{NUMBER} ms/iteration\s+ratio to pyramid\s+{NUMBER}"),
    "interaction_matrix": (["--modes", "1", "--repeats", "1", "--pupil", "16"],
                           rf"^model\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}"),
    "loop_frame_cost": (["--pupil", "16", "--repeats", "1", "--iterations", "1", "2"],
                        rf"D/r0 32, raar 2 eq\. \+ projection: before\s+{NUMBER} ms"),
    "gpu_check": (["--cpu-dry-run", "--pupil-px", "16"], r'"linear_hz_cpu": '),
    "engine_overhead": (["--screens", "2", "--repeats", "1"], rf"^read the store whole: .* ratio {NUMBER}"),
    "zwfs_dot_sampling": (["--pupil", "32", "--n-iter", "5", "--n-modes", "20"],
                          rf"^fitted q=8\s+{NUMBER}"),
    "scaling": (["--pupils", "8", "16", "--modes", "10", "--measure-modes", "4", "--repeats", "1"],
                rf"^\s+16\s+10\s+{NUMBER}\s+{NUMBER}"),
    "worker_start": (["--studies", "fgs", "--repeats", "1", "--workers", "1"],
                     r"^fgs: spawn .* forkserver .*stores identical: True"),
}


def run(name: str, *args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, f"benchmarks/{name}.py", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("name", sorted(TINY))
def test_a_benchmark_runs_at_a_tiny_size_and_prints_its_numbers(name, tmp_path):
    args, expected = TINY[name]
    if name == "gpu_check":
        args = args + ["--out", tmp_path / "gpu_check.json"]
    out = run(name, *args)
    assert out.returncode == 0, out.stderr[-3000:]
    assert re.search(expected, out.stdout, re.MULTILINE), out.stdout[-3000:]


def test_identical_stores_tells_a_moved_number(smoke_copy):
    """The refactors' check: a store against a copy of itself is identical; one value moved by one ulp is found."""
    import zarr

    a = smoke_copy("fgs")
    b = a.parent / "moved" / "fgs"         # stores pair by their folder's name
    shutil.copytree(a, b)
    same = run("identical_stores", a, b)
    assert same.returncode == 0 and "identical" in same.stdout, same.stdout + same.stderr
    group = zarr.open_group(str(b / "data.zarr"), mode="r+")
    name, arr = next((k, v) for k, v in sorted(group.arrays()) if v.dtype.kind == "f" and v.ndim >= 2
                     and np.isfinite(v[...]).any())
    values = arr[...]
    flat = values.reshape(-1)
    i = int(np.flatnonzero(np.isfinite(flat))[0])
    flat[i] = np.nextafter(flat[i], np.inf)
    arr[...] = values
    moved = run("identical_stores", a, b)
    assert moved.returncode == 1 and f"/{name} (max |diff|" in moved.stdout, moved.stdout + moved.stderr


def test_compare_runs_prints_a_row_per_variable(smoke_campaign):
    out = run("compare_runs", smoke_campaign.root / "convergence", smoke_campaign.root / "convergence", "--markdown")
    assert out.returncode == 0, out.stderr[-3000:]
    assert re.search(rf"^\|.*error.*\|\s*{NUMBER}", out.stdout, re.MULTILINE), out.stdout


def test_profile_campaign_sums_samples_by_activity_and_study(tmp_path):
    raw = tmp_path / "run.raw"
    raw.write_text("\n".join([
        "main (pipeline/__main__.py:3);compute (studies/fgs.py:90);reconstruct (pipeline/reconstruct/gs.py:200) 50",
        "main (pipeline/__main__.py:3);compute (studies/fgs.py:90);unwrap_phase (pipeline/reconstruct/unwrap.py:9) 25",
        "main (pipeline/__main__.py:3);select (selectors.py:468) 1000",
    ]) + "\n")
    log = tmp_path / "run.log"
    log.write_text("[2026-12-24 10:00:00,000][pipeline][INFO] - study fgs -> /x/fgs\n"
                   "[2026-12-24 10:00:10,000][pipeline][INFO] - results in /x\n")
    out = run("profile_campaign", raw, "--rate", "25", "--log", log)
    assert out.returncode == 0, out.stderr[-3000:]
    row = next(line for line in out.stdout.splitlines() if line.startswith("fgs"))
    # 75 samples at 25 Hz: 3 CPU-seconds, two thirds GS; the waiting ones are not counted; 10 s of wall time
    assert row.split()[1:3] == ["10", "3"] and "GS / f-GS 67 %" in row and "unwrapping 33 %" in row, out.stdout


def test_every_benchmark_is_run_by_a_test():
    tests = "".join(p.read_text() for p in Path(__file__).parent.glob("test_*.py"))
    named = set(TINY) | set(re.findall(r'run\("(\w+)"', tests)) | set(re.findall(r"benchmarks/(\w+)\.py", tests))
    missing = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py") if p.stem not in named)
    assert not missing, f"benchmarks no test runs: {missing}"
