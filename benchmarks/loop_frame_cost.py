"""What one closed-loop frame's reconstruction costs, by part, at GS iterations per frame: same process.

    python benchmarks/loop_frame_cost.py [--pupil 106] [--q 4] [--repeats 9] [--iterations 1 2 5 10 25]

The frame is a closed-loop residual (a 0.7 rad rms von Kármán screen, SEAL's
DM-fitting level at D/r0 = 32) seen by the nPWFS model. Parts, timed
interleaved over ``repeats`` rounds (median, one thread, complex64): GS at each
number of iterations, the weighted least-squares unwrapping, the projection on
SEAL's 477 driven actuators, and the zonal command matrix's product (477 x the
detector's pixels, float64, the linear controller's whole frame). Each is
printed as ms and as a ratio to one GS iteration measured in the same rounds
(these machines are noisy: only ratios compare between runs), then the frame
rate the reconstruction alone sustains.
"""

from __future__ import annotations

import argparse

import numpy as np

from pipeline.atmosphere import scale_to_rms, von_karman_screen
from pipeline.control.loop import CommandProjector
from pipeline.fft import resolve_backend
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.timers import time_calls, timing_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--q", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 2, 5, 10, 25])
    a = ap.parse_args()
    pupil = circular_pupil(a.pupil)
    # the campaign's model: system.fft_size=fast's padded length, fft_backend=auto
    model = timing_model(a.pupil, a.q, {"kind": "pyramid", "separation": 1.2}, "fast")
    gs = GerchbergSaxton(model)
    residual = scale_to_rms(von_karman_screen(a.pupil, 32.0, seed=1, pupil=pupil), pupil, 0.7)
    image = model.image(residual)
    wrapped = gs.reconstruct(image, n_iter=25)
    dm = DMGeometry(n_across=32, pitch=1 / 24)
    projector = CommandProjector(DeformableMirror(dm, a.pupil, actuators_in_pupil(dm)), pupil)
    unwrapped = unwrap_phase(wrapped, pupil, "wls")
    command_matrix = np.random.default_rng(0).normal(size=(projector.matrix.shape[0], image.size))
    runs = {f"GS {n} it.": (lambda n=n: gs.reconstruct(image, n_iter=n)) for n in a.iterations}
    runs.update({"unwrap (wls)": lambda: unwrap_phase(wrapped, pupil, "wls"),
                 "projection on the DM": lambda: projector(unwrapped),
                 "linear: command matrix": lambda: command_matrix @ image.ravel()})
    ms = time_calls(runs, a.repeats)
    one = ms[f"GS {a.iterations[0]} it."] / a.iterations[0]
    print(f"P = {a.pupil}, n_fft = {model.n_fft} ({resolve_backend('auto', model.n_fft)}), complex64, 1 thread, "
          f"{projector.matrix.shape[0]} actuators, detector {image.shape[0]} x {image.shape[1]}")
    for key, t in ms.items():
        print(f"  {key:24s} {t:8.2f} ms   ratio to one GS iteration {t / one:7.2f}")
    rest = ms["unwrap (wls)"] + ms["projection on the DM"]
    for n in a.iterations:
        frame = ms[f"GS {n} it."] + rest
        print(f"  GS {n:3d} it. + unwrap + projection {frame:8.2f} ms: {1e3 / frame:7.1f} Hz")
    print(f"  linear {ms['linear: command matrix']:.2f} ms: {1e3 / ms['linear: command matrix']:.1f} Hz")


if __name__ == "__main__":
    main()
