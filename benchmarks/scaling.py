"""How the cost grows with the pupil and the modes: one GS iteration, the interaction matrix, the linear frame.

    python benchmarks/scaling.py [--pupils 53 106 212] [--modes 500 2000 5000] [--measure-modes 8]
                                 [--repeats 5] [--memory-gib 24]

Measures, on this machine, one thread, complex64, the fastest FFT length (``fft_size=fast``) and the default
library, at each pupil size P (pixels across; the detector N = 4P rounded up to a fast length, the simulator
4x finer, as SEAL's system):

- one GS iteration of the nominal pyramid (its separable propagation), the expected law ``N^2 log N``;
- one simulator image, the interaction matrix's unit (a push-pull column is two of them): the build is
  ``2 K`` images, the law ``K (4N)^2 log(4N)``;
- the pseudo-inverse as the pipeline computes it (:func:`pipeline.reconstruct.linear.tall_pinv`: the float64
  Gram matrix and the product, ``2 N^2 K^2``, and an eigendecomposition, ``K^3``) at ``--measure-modes`` modes;
- the linear controller's frame, the command matrix (K, N^2) times the frame, float32 at up to 500 modes
  (the law ``K N^2``).

Each measured point is printed beside its law (the law's constant fitted over the points, least squares in log:
how far a point is from the law says how well the law holds), then the table at ``--modes`` from each pupil's own
measurements (a simulator image times ``2 K``; the pseudo-inverse's product scaled by ``K^2`` and its
eigendecomposition by ``K^3``; the frame by ``K``): the build on one core, the memory of the build (the float64
interaction matrix ``push_pull_columns`` makes and the float64 command matrix ``tall_pinv`` returns:
``16 K N^2`` bytes) and of the stored float32 pair (``8 K N^2``), whether the build fits ``--memory-gib`` with a
quarter left to the rest, and the most modes that would. Times are this machine's; the ratios between points
are what carries over.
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
from pipeline.reconstruct.linear import tall_pinv  # noqa: E402
from pipeline.timers import time_calls  # noqa: E402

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


def _point(p: int, measure_modes: int, repeats: int, rng) -> dict:
    model, sim = _models(p)
    n = model.n_fft
    image = model.image(rng.normal(size=(p, p)) * 0.3)
    gs = GerchbergSaxton(model)
    iteration = time_calls({"gs": lambda: gs.reconstruct(image, n_iter=5)}, repeats, per_call=5)["gs"]
    phase = rng.normal(size=(4 * p, 4 * p)) * 0.3
    sim_ms = _best_ms(lambda: sim.image(phase), max(2, repeats // 2))
    columns = rng.normal(size=(n * n, measure_modes)).astype(np.float32)
    pinv_ms = _best_ms(lambda: tall_pinv(columns), max(2, repeats // 2))
    k_lin = 500 if n * n * 500 * 4 < 2 * 2**30 else 100
    command = rng.normal(size=(k_lin, n * n)).astype(np.float32)
    frame = rng.normal(size=n * n).astype(np.float32)
    linear_ms = _best_ms(lambda: command @ frame, repeats)
    return {"n": n, "gs_ms": iteration, "image_ms": sim_ms, "pinv_ms": pinv_ms, "linear_ms": linear_ms,
            "linear_modes": k_lin}


def measure(pupils, measure_modes: int, repeats: int) -> dict:
    """Per pupil (:func:`_point`): ``n_fft``, GS ms per iteration, simulator ms per image, ``tall_pinv`` ms at
    ``measure_modes``, linear frame ms at ``linear_modes`` modes; and the eigendecomposition's ms at
    ``eigh_modes``."""
    rng = np.random.default_rng(0)
    out = {p: _point(p, measure_modes, repeats, rng) for p in pupils}
    k = 1000
    g = rng.normal(size=(k, k))
    g = g @ g.T
    return {"pupils": out, "eigh_ms": _best_ms(lambda: np.linalg.eigh(g), 2), "eigh_modes": k}


def _law(name: str, v: dict, measure_modes: int) -> float:
    n, fine = v["n"], 4 * v["n"]
    return {"gs_ms": n * n * np.log2(n), "image_ms": fine * fine * np.log2(fine),
            "pinv_ms": n * n * measure_modes ** 2, "linear_ms": n * n * v["linear_modes"]}[name]


def fitted(points: dict, measure_modes: int) -> dict:
    """Each quantity's law constant, least squares in log over the pupils."""
    return {q: float(np.exp(np.mean([np.log(v[q] / _law(q, v, measure_modes)) for v in points.values()])))
            for q in ("gs_ms", "image_ms", "pinv_ms", "linear_ms")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupils", type=int, nargs="+", default=[53, 106, 212])
    ap.add_argument("--modes", type=int, nargs="+", default=[500, 2000, 5000])
    ap.add_argument("--measure-modes", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--memory-gib", type=float, default=24.0)
    a = ap.parse_args()
    m = measure(a.pupils, a.measure_modes, a.repeats)
    pts, km = m["pupils"], a.measure_modes
    c = fitted(pts, km)
    print("measured (one thread, complex64 fields; laws N^2 log N, (4N)^2 log 4N, N^2 K^2, N^2 K): measured / law")
    print(f"{'P':>5} {'N':>5} {'GS it. ms':>17} {'sim. image ms':>19} {'pinv ms @' + str(km):>19} "
          f"{'linear frame ms':>19}")
    for p, v in pts.items():
        cells = " ".join(f"{v[q]:9.3f} / {c[q] * _law(q, v, km):<8.3f}" for q in c)
        print(f"{p:5d} {v['n']:5d} {cells}  ({v['linear_modes']} modes)")
    print(f"eigendecomposition of a {m['eigh_modes']}-mode Gram matrix: {m['eigh_ms']:.1f} ms (law K^3)")
    print(f"\nat K modes, from each pupil's measurements (one core; build: float64 matrices, 16 K N^2 bytes; "
          f"stored: float32, 8 K N^2; fits: the build within 3/4 of {a.memory_gib:g} GiB)")
    print(f"{'P':>5} {'K':>6} {'GS it. ms':>10} {'IM build min':>13} {'pinv min':>9} {'linear ms':>10} "
          f"{'build GiB':>10} {'stored GiB':>11} {'fits':>5} {'most K':>7}")
    budget = 0.75 * a.memory_gib * 2**30
    for p, v in pts.items():
        n2 = v["n"] ** 2
        most = int(budget // (16 * n2))
        for k in a.modes:
            build = 2 * k * v["image_ms"] / 6e4
            pinv = (v["pinv_ms"] * (k / km) ** 2 + m["eigh_ms"] * (k / m["eigh_modes"]) ** 3) / 6e4
            linear = v["linear_ms"] * k / v["linear_modes"]
            need = 16 * k * n2
            print(f"{p:5d} {k:6d} {v['gs_ms']:10.3f} {build:13.1f} {pinv:9.1f} {linear:10.2f} {need / 2**30:10.2f} "
                  f"{need / 2 / 2**30:11.2f} {'yes' if need <= budget else 'no':>5} {most:7d}")


if __name__ == "__main__":
    main()
