"""One GS iteration on every installed FFT library, fused (numba) and NumPy kernels, per mask, against the FFT floor.

    python benchmarks/gs_iteration.py [--pupil 106] [--repeats 9] [--iterations 20]

Prints, per FFT length (``fft_size`` fast and exact) and library, the median
ms of one iteration (one frame, one thread, complex64) with each kernel
implementation, the fused-over-NumPy ratio, the ratio to the FFT floor (four
2-D FFTs of the fastest library at that length: ``floor_ratio`` of the
timing study) and the speed-up over the paper's NumPy GS (complex128,
angle/exp). Then, per mask (the 4-sided pyramid by its two 1-D filters, the
same by 2-D transforms, the 3-sided pyramid, which is not separable, the
Zernike dot with the area rim by matrix Fourier transforms of its disk
(:mod:`pipeline.optics.dot_filter`: the detector the whole FFT length, the dot
1.06 lambda/D sampled 16 times per lambda/D) and the same dot on the FFT's
grid), the fused iteration's ms and its ratio to four 2-D FFTs of the same
library. Every
configuration runs interleaved with the others in one process
(:func:`pipeline.timers.time_calls`), so the ratios hold on a noisy machine;
the absolute times are this machine's.
"""

from __future__ import annotations

import argparse
import os

# One thread for the matrix products as for the FFTs (the dot's low-pass is BLAS), as a campaign's workers run.
for _k in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_k, "1")

import numpy as np  # noqa: E402

from pipeline.fft import available_backends, fft_length
from pipeline import kernels
from pipeline.optics.mask import ZernikeDot
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.timers import FFT_LIBRARIES, naive_gs, time_calls, time_fft_table, timing_model

MASK = {"kind": "pyramid", "separation": 1.2}
#: name -> (mask, separable, structured): the propagation each mask takes by default, and beside it the pyramid's
#: 2-D path and the area-rim dot on the FFT's grid (structured=False).
MASKS = {"pyramid": (MASK, True, True), "pyramid 2-D": (MASK, False, True),
         "pyramid3": ({"kind": "pyramid3", "separation": 1.2}, True, True),
         "zernike MFT": ("area dot", True, True), "zernike FFT": ("area dot", True, False)}


def _model(p: int, mask, policy: str, backend: str, structured: bool) -> FourierFilterModel:
    if mask != "area dot":
        return timing_model(p, 4.0, mask, policy, 1, backend=backend)
    return FourierFilterModel(circular_pupil(p), ZernikeDot(np.pi / 2, 1.06, "area"), n_fft=fft_length(p, 4.0, policy),
                              fft_backend=backend, structured=structured)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--iterations", type=int, default=20)
    a = ap.parse_args()
    p, k = a.pupil, a.iterations
    lengths = {policy: fft_length(p, 4.0, policy) for policy in ("fast", "exact")}
    phase = np.random.default_rng(1).normal(size=(p, p)) * 0.3
    runs = {}
    for policy, n in lengths.items():
        for backend in available_backends():
            model = timing_model(p, 4.0, MASK, policy, 1, backend=backend)
            image = model.image(phase)
            for name in kernels.available():
                gs = GerchbergSaxton(model, kernels=name)
                runs[(policy, backend, name)] = lambda g=gs, im=image: g.reconstruct(im, n_iter=k)
            for label, (mask, separable, structured) in MASKS.items():
                if label == "pyramid":
                    continue                           # the kernels' runs above: the default path
                other = _model(p, mask, policy, backend, structured)
                gs = GerchbergSaxton(other, separable=separable)
                runs[(policy, backend, label)] = lambda g=gs, im=other.image(phase): g.reconstruct(im, n_iter=k)
    exact = timing_model(p, 4.0, MASK, "exact", 1, np.complex128)
    image0 = exact.image(phase)
    runs["naive"] = lambda: naive_gs(image0, exact.pupil, exact.mask_field, k)
    ms = time_calls(runs, a.repeats, per_call=k)
    sizes = sorted(set(lengths.values()))
    fft = time_fft_table(sizes, ["complex64"], (1,), repeats=3 * a.repeats, calls=5)
    print(f"pupil {p} px, {k} iterations per call, {a.repeats} interleaved rounds; naive NumPy GS "
          f"{ms['naive']:.2f} ms per iteration (n_fft={lengths['exact']}, complex128)")
    for policy, n in lengths.items():
        per_lib = {lib: fft[sizes.index(n), i, 0, 0] for i, lib in enumerate(FFT_LIBRARIES)}
        best = min(v for v in per_lib.values() if np.isfinite(v))
        print(f"\nfft_size={policy} (n_fft={n}): one FFT "
              + ", ".join(f"{lib} {v:.3f}" for lib, v in per_lib.items() if np.isfinite(v))
              + f" ms; floor (4 FFTs of the fastest) {4 * best:.2f} ms")
        print(f"{'library':>8} " + " ".join(f"{name + ' ms':>10}" for name in kernels.available())
              + f" {'numba/numpy':>11} {'floor_ratio':>11} {'vs naive':>9}")
        for backend in available_backends():
            t = {name: ms[(policy, backend, name)] for name in kernels.available()}
            fused = t[kernels.available()[0]]
            ratio = f"{t['numba'] / t['numpy']:11.2f}" if "numba" in t else f"{'-':>11}"
            print(f"{backend:>8} " + " ".join(f"{v:10.3f}" for v in t.values())
                  + f" {ratio} {fused / (4 * best):11.2f} {ms['naive'] / fused:9.1f}")
        print(f"{'library':>8} " + " ".join(f"{label + ' ms':>15} {'/ 4 FFTs':>8}" for label in MASKS))
        for backend in available_backends():
            own = 4 * per_lib[FFT_LIBRARIES[FFT_LIBRARIES.index(backend)]]
            cells = []
            for label in MASKS:
                t = ms[(policy, backend, kernels.available()[0] if label == "pyramid" else label)]
                cells.append(f"{t:15.3f} {t / own:8.2f}")
            print(f"{backend:>8} " + " ".join(cells))


if __name__ == "__main__":
    main()
