"""How the cost grows with the pupil and the modes: one GS iteration, the interaction matrix, the linear frame.

    python benchmarks/scaling.py [--pupils 53 106 212] [--modes 500 2000 5000] [--measure-modes 8]
                                 [--repeats 5] [--memory-gib 24]

Measures, on this machine, one thread, complex64, the fastest FFT length (``fft_size=fast``) and the default
library, at each pupil size P (pixels across; the detector N = 4P rounded up to a fast length, the simulator
4x finer, as SEAL's system):

- one GS iteration of the nominal pyramid (its separable propagation), the expected law ``N^2 log N``;
- one simulator image, the interaction matrix's unit (a push-pull column is two of them): the build is
  ``2 K`` images, the law ``K (4N)^2 log(4N)``;
- the pseudo-inverse's Gram product at ``--measure-modes`` modes (the law ``N^2 K^2``, fitted there, extrapolated);
- the linear controller's frame, the command matrix (K, N^2) times the frame, float32 at up to 500 modes
  (the law ``K N^2``).

Each measured point is printed beside the fitted law's value at it (the law's constant from the SEAL point,
P = 106, the baseline of the same process), then the table at ``--modes``: build time on one core, the
matrices' memory (the interaction and command matrices, float32 each, ``2 K N^2 x 4`` bytes) and whether it
fits ``--memory-gib`` with the driver's and a worker's share (half of it for the matrices). Times are this
machine's; the ratios between points are what carries over.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):   # one core: before NumPy loads BLAS
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from pipeline.fft import fft_length  # noqa: E402
from pipeline.optics.mask import FocalMask  # noqa: E402
from pipeline.optics.pupil import circular_pupil  # noqa: E402
from pipeline.optics.pwfs import BinnedSensor, PyramidModel  # noqa: E402
from pipeline.reconstruct.gs import GerchbergSaxton  # noqa: E402
from pipeline.timers import time_calls  # noqa: E402

BASE = 106          # SEAL's pupil: every law's constant is fitted here


def _models(p: int):
    n = fft_length(p, 4.0, "fast")
    mask = FocalMask.pyramid(1.2)
    model = PyramidModel(circular_pupil(p), mask, n_fft=n)
    fine = PyramidModel(circular_pupil(4 * p), mask, n_fft=4 * n)
    return model, BinnedSensor(fine, 4)


def _best_ms(f, repeats: int) -> float:
    f()
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return 1e3 * float(np.median(out))


def measure(pupils, measure_modes: int, repeats: int) -> dict:
    """Per pupil: ``n_fft``, GS ms per iteration, simulator ms per image, Gram ms at ``measure_modes``, linear
    frame ms at ``min(500, ...)`` modes (and the mode count it used)."""
    rng = np.random.default_rng(0)
    out = {}
    for p in pupils:
        model, sim = _models(p)
        n = model.n_fft
        image = model.image(rng.normal(size=(p, p)) * 0.3)
        gs = GerchbergSaxton(model)
        iteration = time_calls({"gs": lambda: gs.reconstruct(image, n_iter=5)}, repeats, per_call=5)["gs"]
        phase = rng.normal(size=(4 * p, 4 * p)) * 0.3
        sim_ms = _best_ms(lambda: sim.image(phase), max(2, repeats // 2))
        columns = rng.normal(size=(n * n, measure_modes)).astype(np.float32)
        gram_ms = _best_ms(lambda: columns.T @ columns, max(2, repeats // 2))
        k_lin = 500 if n * n * 500 * 4 < 2 * 2**30 else 100
        command = rng.normal(size=(k_lin, n * n)).astype(np.float32)
        frame = rng.normal(size=n * n).astype(np.float32)
        linear_ms = _best_ms(lambda: command @ frame, repeats)
        del columns, command
        out[p] = {"n": n, "gs_ms": iteration, "image_ms": sim_ms, "gram_ms": gram_ms, "linear_ms": linear_ms,
                  "linear_modes": k_lin}
    return out


def laws(points: dict, measure_modes: int) -> dict:
    """The expected laws' constants, fitted at the SEAL point (or the middle pupil)."""
    base = BASE if BASE in points else sorted(points)[len(points) // 2]
    b = points[base]
    n, fine = b["n"], 4 * b["n"]
    return {"base": base,
            "gs": b["gs_ms"] / (n * n * np.log2(n)),
            "image": b["image_ms"] / (fine * fine * np.log2(fine)),
            "gram": b["gram_ms"] / (n * n * measure_modes ** 2),
            "linear": b["linear_ms"] / (n * n * b["linear_modes"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupils", type=int, nargs="+", default=[53, 106, 212])
    ap.add_argument("--modes", type=int, nargs="+", default=[500, 2000, 5000])
    ap.add_argument("--measure-modes", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--memory-gib", type=float, default=24.0)
    a = ap.parse_args()
    pts = measure(a.pupils, a.measure_modes, a.repeats)
    c = laws(pts, a.measure_modes)
    print(f"measured (one thread, complex64; laws fitted at P = {c['base']}): measured / law")
    print(f"{'P':>5} {'N':>5} {'GS it. ms':>16} {'sim. image ms':>18} {'Gram ms @' + str(a.measure_modes):>18} "
          f"{'linear frame ms':>22}")
    for p, v in pts.items():
        n, fine = v["n"], 4 * v["n"]
        law = (c["gs"] * n * n * np.log2(n), c["image"] * fine * fine * np.log2(fine),
               c["gram"] * n * n * a.measure_modes ** 2, c["linear"] * n * n * v["linear_modes"])
        got = (v["gs_ms"], v["image_ms"], v["gram_ms"], v["linear_ms"])
        cells = " ".join(f"{g:9.3f} / {w:<8.3f}" for g, w in zip(got, law))
        print(f"{p:5d} {n:5d} {cells}  ({v['linear_modes']} modes)")
    print(f"\nat K modes (laws; one core; matrices: interaction + command, float32; fits: their size <= half of "
          f"{a.memory_gib:g} GiB)")
    print(f"{'P':>5} {'K':>6} {'GS it. ms':>10} {'IM build min':>13} {'pinv min':>9} {'linear ms':>10} "
          f"{'matrices GiB':>13} {'fits':>5}")
    for p, v in pts.items():
        n, fine = v["n"], 4 * v["n"]
        for k in a.modes:
            build = 2 * k * c["image"] * fine * fine * np.log2(fine) / 6e4
            pinv = c["gram"] * n * n * k * k / 6e4
            linear = c["linear"] * n * n * k
            gib = 2 * k * n * n * 4 / 2**30
            print(f"{p:5d} {k:6d} {v['gs_ms']:10.3f} {build:13.1f} {pinv:9.1f} {linear:10.2f} {gib:13.2f} "
                  f"{'yes' if gib <= a.memory_gib / 2 else 'no':>5}")


if __name__ == "__main__":
    main()
