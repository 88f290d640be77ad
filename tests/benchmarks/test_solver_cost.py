"""The solver-cost benchmark runs at a tiny size and prints a ratio for every solver (it cannot rot unseen)."""

import subprocess
import sys
from pathlib import Path

from pipeline.reconstruct.solvers import SOLVERS

ROOT = Path(__file__).resolve().parents[2]


def test_solver_cost_benchmark_runs_and_prints_every_solvers_ratio():
    out = subprocess.run([sys.executable, "benchmarks/solver_cost.py", "--pupil", "12", "--repeats", "1", "--low", "4",
                          "--high", "8"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line.split() for line in out.stdout.splitlines() if line.split()
            and line.split()[0] in SOLVERS}
    assert set(rows) == set(SOLVERS), out.stdout
    for name, cells in rows.items():
        float(cells[-1])               # the ratio to GS's marginal iteration, a number
