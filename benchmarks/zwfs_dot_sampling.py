"""A Zernike WFS bench replayed through models of different dot sampling: what the calibrated dot buys at q = 4.

    python benchmarks/zwfs_dot_sampling.py [RECORDING] [--n-iter 200] [--pupil 106]

Without ``RECORDING`` an HCIpy-made ZWFS recording is synthesised (SEAL's 106-px pupil with segments,
4 vanes and a 15 % obstruction; the dot 10 % off in size and depth, up to 0.3 lambda/D off the PSF; sets of
D/r0 = 8 screens scaled to 0.05, 0.1, 0.2 and 0.5 rad rms, 3 each) into a temporary folder. Every screen
is reconstructed by GS (``--n-iter`` iterations) + unwrapping through four models of the same calibrated
pupil:

* ``nominal dot, binary q=4``: the manifest's dot (diameter and delay, on the PSF), binary;
* ``fitted, binary q=4``: the fitted dot, binary (what the pixelation alone costs);
* ``fitted, FFT q=4`` and ``q=8``: the fitted dot, area-sampled on the FFT's focal grid
  (``structured=False``);
* ``fitted q=4`` and ``q=8``: the fitted dot by matrix Fourier transforms of its finely sampled disk
  (:mod:`pipeline.optics.dot_filter`: the replay's model);

and by the linear reconstructor of the fitted q = 4 model. Printed: the reference residual of each model and
the median interior error per set. A measurement, not a timing: it runs once.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.bench.recording import read_recording
from pipeline.bench.replay import BenchReplay
from pipeline.bench.synthesize import BenchSpec, PupilSpec, synthesize
from pipeline.bench.zernike_calibration import calibrate_zernike, fit_dot, reference_residual
from pipeline.fft import fft_length
from pipeline.optics.pupil import erode
from pipeline.reconstruct.linear import LinearReconstructor, interaction_chunk
from pipeline.reconstruct.metrics import relative_error
from pipeline.system import combine_matrix_chunks


def _models(rec, pupil_px):
    out = {}
    for q in (4, 8):
        cal = calibrate_zernike(rec, fft_length(pupil_px, q, "fast"))
        fitted = fit_dot(cal).calibration
        if q == 4:
            out["nominal dot, binary q=4"] = replace(cal, geometry=replace(cal.geometry, rim="binary"))
            out["fitted, binary q=4"] = replace(fitted, geometry=replace(fitted.geometry, rim="binary"))
        out[f"fitted, FFT q={q}"] = fit_dot(replace(cal, structured=False)).calibration
        out[f"fitted q={q}"] = fitted
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?")
    ap.add_argument("--n-iter", type=int, default=200)
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--n-modes", type=int, default=200)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording
        if path is None:
            path = Path(tmp) / "zwfs"
            spec = BenchSpec(pupil_px=args.pupil, detector_px=int(round(args.pupil * 240 / 106)), sensor="zernike",
                             simulator="hcipy", n_modes=args.n_modes, n_screens=3, d_over_r0=[8.0],
                             screen_rms=[0.05, 0.1, 0.2, 0.5], focal_camera_set=0, z_amplitudes=[0.0],
                             pupil=PupilSpec(vanes=4, obstruction=0.15))
            truth = synthesize(path, spec, seed=3)
            print(f"HCIpy-made recording: dot {truth['dot_diameter']:.3f} lambda/D, {truth['dot_phase']:.3f} rad, "
                  f"offset ({truth['dot_offset'][0]:.3f}, {truth['dot_offset'][1]:.3f}) lambda/D")
        rec = read_recording(path)
        sets = [s for s in rec.sets
                if s.kind == "phase" and s.truth is not None and s.name.startswith("turbulence_rms")]
        rows = []
        linear_row = None
        for name, cal in _models(rec, rec.pupil_px).items():
            rp = BenchReplay(cal, rec.pupil_px, args.n_modes)
            interior = erode(rp.truth_pupil, 3).astype(float)
            g = cal.geometry
            errors = []
            for ms in sets:
                _, unwrapped = rp.reconstruct(ms.frames, record_at=[args.n_iter])
                errors.append(float(np.median(relative_error(rp.to_truth_grid(unwrapped[0]), ms.truth, interior))))
            rows.append((name, reference_residual(cal), f"{g.diameter:.3f} / {g.phase:.3f}", errors))
            if name == "fitted q=4":
                sensor = rp.sensor()
                m = combine_matrix_chunks([interaction_chunk(sensor, rp.basis.modes, len(rp.basis), 0, 1, 0.01,
                                                             reference=rp.cal.reference)])
                lin = LinearReconstructor.from_matrices(m["reference"], m["interaction_matrix"],
                                                        m.get("command_matrix"))
                linear_row = [float(np.median(relative_error(rp.basis_out.synthesize(
                    lin.reconstruct(rp.cal.subtract_dark(ms.frames))), ms.truth, interior))) for ms in sets]
        head = ("model                      ref. residual  dot d / phase   "
                + "  ".join(f"{s.name[15:]:>7}" for s in sets))
        print(f"median interior eps of GS-{args.n_iter} + unwrap per set (rad rms)\n{head}")
        for name, res, dot, errors in rows:
            print(f"{name:26s} {res:13.4f}  {dot:15s} " + "  ".join(f"{e:7.4f}" for e in errors))
        print(f"{'linear (fitted q=4)':26s} {'':13s}  {'':15s} " + "  ".join(f"{e:7.4f}" for e in linear_row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
