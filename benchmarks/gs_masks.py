"""GS iteration cost per mask at one FFT length: the Zernike WFS against the 4-sided pyramid, same process.

    python benchmarks/gs_masks.py [--pupil 106] [--q 4] [--repeats 15] [--iterations 25]

Every mask runs the same GS loop (only its focal mask differs), so at one FFT
length the ZWFS's iteration (one pupil image) must cost what the pyramid's
does. Prints ms per iteration (the timing study's unit: one frame, one
thread, complex64) for each mask, interleaved over ``repeats`` rounds, and
each mask's ratio to the pyramid measured in the same rounds (these machines
are noisy: only the ratio is worth comparing between runs).
"""

from __future__ import annotations

import argparse

import numpy as np

from pipeline.fft import resolve_backend
from pipeline.optics.mask import build_mask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.timers import time_calls

SPECS = {"pyramid": {"kind": "pyramid", "separation": 1.2},
         "pyramid3": {"kind": "pyramid3", "separation": 1.2},
         "zernike": {"kind": "zernike", "theta": np.pi / 2, "dot_diameter": 1.06}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--q", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--iterations", type=int, default=25)
    a = ap.parse_args()
    pupil = circular_pupil(a.pupil)
    phase = np.random.default_rng(0).normal(size=pupil.shape) * 0.3 * pupil
    runs = {}
    for kind, spec in SPECS.items():
        model = FourierFilterModel(pupil, build_mask(spec), a.q, fft_backend="auto")
        gs, image = GerchbergSaxton(model), model.image(phase)
        runs[kind] = (lambda gs=gs, image=image: gs.reconstruct(image, n_iter=a.iterations))
    n = FourierFilterModel(pupil, build_mask(SPECS["pyramid"]), a.q).n_fft
    ms = time_calls(runs, a.repeats, per_call=a.iterations)
    print(f"GS iteration, P = {a.pupil}, n_fft = {n} ({resolve_backend('auto', n)}), complex64, 1 thread")
    for kind, t in ms.items():
        print(f"  {kind:9s} {t:7.3f} ms/iteration   ratio to pyramid {t / ms['pyramid']:.3f}")


if __name__ == "__main__":
    main()
