"""What one iteration-equivalent costs in each solver, as a ratio to one GS iteration: same process.

    python benchmarks/solver_cost.py [--pupil 106] [--q 4] [--repeats 5] [--low 20] [--high 120]

An iteration-equivalent is four FFTs of the model's length; each solver is
built to spend one per GS iteration's worth of transforms, so the ratio
measures what it adds around them (elementwise steps, L-BFGS's updates, the
modal products). A 2 rad rms von Kármán screen on 150 modes is measured by
the 4x finer binned simulator; each solver runs at ``low`` and ``high``
budgets, interleaved over ``repeats`` rounds (median), and the marginal time
``(t_high - t_low) / (cost_high - cost_low)`` (the costs the solver reports)
removes what does not grow with the budget (unwrapping, the hand-off's
projection, set-up). Printed as ms and as a ratio to GS's marginal iteration
in the same rounds: only ratios compare between runs on these noisy machines.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pipeline.atmosphere import pupil_rms, von_karman_screen
from pipeline.basis.zernike import ZernikeBasis
from pipeline.fft import fft_length
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import BinnedSensor
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.solvers import SOLVERS, Measurement, build_solver


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--q", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--low", type=int, default=20)
    ap.add_argument("--high", type=int, default=120)
    a = ap.parse_args()
    p, o = a.pupil, 4
    n = fft_length(p, a.q, "fast")
    mask = FocalMask.pyramid(1.2)
    model = FourierFilterModel(circular_pupil(p), mask, n_fft=n, fft_backend="auto")
    sim = BinnedSensor(FourierFilterModel(circular_pupil(p * o), mask, n_fft=n * o, fft_backend="auto"), o)
    fine_basis = ZernikeBasis(150, p * o, pupil=sim.pupil, dtype=np.float32)
    basis = ZernikeBasis(150, p, pupil=model.pupil)
    c = fine_basis.project(von_karman_screen(p * o, 8.0, 3.125, 1, pupil=sim.pupil))
    c *= 2.0 / float(pupil_rms(basis.synthesize(c), model.pupil))
    image = sim.image(fine_basis.synthesize(c.astype(np.float32)))
    gs = GerchbergSaxton(model, pupil_amplitude=circular_pupil(p, oversample=o))
    solvers = {name: build_solver(name, gs, basis=basis) for name in SOLVERS}
    print(f"pupil {p} px, FFT {n}² on {model.fft.backend}, complex64, one thread; budgets {a.low} and "
          f"{a.high}; {a.repeats} rounds")
    samples = {name: {a.low: [], a.high: []} for name in solvers}
    spent = {}
    for r in range(a.repeats + 1):              # the first round warms up (numba's compiled loops, plans)
        for name, sv in solvers.items():
            for b in (a.low, a.high):
                t = time.perf_counter()
                sol = sv.solve(Measurement.noiseless(image), b)
                if r:
                    samples[name][b].append(time.perf_counter() - t)
                spent[name, b] = float(sol.cost[0])
    marginal = {}
    for name in solvers:
        dt = np.median(samples[name][a.high]) - np.median(samples[name][a.low])
        dc = spent[name, a.high] - spent[name, a.low]
        marginal[name] = 1e3 * dt / dc if dc > 0 else float("nan")
    print(f"{'solver':8s} {'cost low':>9s} {'cost high':>9s} {'ms / equivalent':>16s} {'ratio to GS':>12s}")
    for name in solvers:
        print(f"{name:8s} {spent[name, a.low]:9.1f} {spent[name, a.high]:9.1f} {marginal[name]:16.2f} "
              f"{marginal[name] / marginal['gs']:12.2f}")


if __name__ == "__main__":
    main()
