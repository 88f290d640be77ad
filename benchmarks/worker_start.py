"""Cold CLI runs with local workers spawned or forked from a forkserver (``executor.start_method``).

    python benchmarks/worker_start.py [--studies fgs all] [--repeats 3] [--workers 2]

Runs ``python -m pipeline study=S scale=smoke`` for each study, fresh results
folder and cache each time, alternating ``executor.start_method=spawn`` (each
worker its own interpreter, importing HCIpy, the studies and the engine on its
first task) and ``forkserver`` (one server imports them, the workers fork from
it). Prints the median wall time of each, their ratio, and whether the two
stores hold the same numbers (``identical_stores.py``'s comparison, bit for bit).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from identical_stores import compare   # the same folder: run as a script

METHODS = ("spawn", "forkserver")


def _run(study: str, method: str, out: Path, workers: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "pipeline", f"study={study}", "scale=smoke", "progress=false",
                          f"executor.start_method={method}", f"executor.n_workers={workers}",
                          f"results_dir={out}", f"hydra.run.dir={out}/hydra"], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"{study} ({method}) failed:\n{res.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--studies", nargs="+", default=["fgs", "all"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="worker-start-"))
    try:
        for study in args.studies:
            walls = {m: [] for m in METHODS}
            for i in range(args.repeats):
                for m in (METHODS if i % 2 == 0 else METHODS[::-1]):
                    # one folder per study under each method's root: the two compare by study name
                    walls[m].append(_run(study, m, root / m if study == "all" else root / m / study, args.workers))
            med = {m: statistics.median(w) for m, w in walls.items()}
            same = compare(root / "spawn", root / "forkserver", set())
            shutil.rmtree(root / "spawn"), shutil.rmtree(root / "forkserver")
            print(f"{study}: spawn {med['spawn']:.1f} s, forkserver {med['forkserver']:.1f} s "
                  f"(x{med['spawn'] / med['forkserver']:.2f}; runs {walls}); stores identical: {same}", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
