"""What one closed-loop frame costs, by part, the paper's and the loop's, as ratios to GS iterations: same process.

    python benchmarks/loop_frame_cost.py [--pupil 106] [--q 4] [--repeats 9] [--iterations 1 2 5]
                                         [--threads 1] [--energy 1e-6]

The frames are a closed loop's own: a short loop (GS, 25 iterations for 10
frames then 5, ``predicted`` warm start, gain 0.5) on frozen flow at
D/r0 = 16 and 32 (30 m/s, 8 m, 1 kHz) with SEAL's DM (24 actuators across,
484 driven), run on the model itself (only the frames' statistics matter
here, not the loop's fidelity); its last 20 wrapped GS phases and detector
frames are timed. Parts, interleaved over ``repeats`` rounds (median), each
before (the paper's pipeline as it stood) and after:

- the unwrapping: ``wls`` (conjugate gradients) / ``wls_fast`` (no solve without
  a wrapped link, the direct sparse solve otherwise), on a frame of each D/r0;
- the projection on the DM: the dense pseudo-inverse over the pupil's pixels /
  :class:`pipeline.control.projection.CommandProjector` (sparse normal equations);
- the linear controller: the zonal command matrix over every detector pixel,
  float64 / restricted to the pixels holding all but ``--energy`` of its squared
  norm, float32 (:meth:`LinearReconstructor.restricted`);
- ``raar`` (the solver that closes the loop where GS loses it) within k
  iteration-equivalents, its unwrapping ``wls`` / ``wls_fast``, projected.

Each is printed in ms and as a ratio to one GS iteration (the marginal cost,
from the longest and shortest GS runs of the same rounds), then the whole
frame (GS k iterations + unwrap + projection) over its k iterations alone,
before and after, and what the new paths move: the unwrapped phases' largest
difference to ``wls`` on all 40 frames, the projection's and the linear
commands' largest difference over their largest value.
"""

from __future__ import annotations

import argparse

import numpy as np

from pipeline.atmosphere import FrozenFlowScreen
from pipeline.control.controllers import SolverController
from pipeline.control.loop import run_loop
from pipeline.control.projection import CommandProjector
from pipeline.fft import resolve_backend
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.linear import LinearReconstructor, interaction_columns
from pipeline.reconstruct.solvers import build_solver
from pipeline.reconstruct.unwrap import unwrap_phase
from pipeline.timers import time_calls, timing_model


class DenseProjector:
    """The projection as it stood: the pseudo-inverse of the piston-removed influence functions, dense."""

    def __init__(self, dm: DeformableMirror, weights: np.ndarray, rcond: float = 1e-3):
        self.inside = weights > 0
        self._sw = np.sqrt(weights[self.inside])
        f = dm.influence_functions()[:, self.inside] * self._sw
        f -= (f * self._sw).sum(axis=1, keepdims=True) * self._sw / weights.sum()
        self.matrix = np.linalg.pinv(f.T, rcond=rcond)

    def __call__(self, phase: np.ndarray) -> np.ndarray:
        ph = np.asarray(phase, float)[..., self.inside] * self._sw
        ph -= (ph * self._sw).sum(axis=-1, keepdims=True) * self._sw / (self._sw**2).sum()
        return ph @ self.matrix.T


def loop_frames(model, gs, dm, projector, d_over_r0: float, n_steps: int = 60, keep: int = 20):
    """(wrapped GS phases, detector frames) of the last ``keep`` frames of a short GS loop on frozen flow."""
    captured = []

    class Capture(SolverController):
        def frame(self, image, n, start=None, *args, **kw):
            captured.append((self.solver.gs.reconstruct(image, n_iter=int(n), start=start), image))
            return super().frame(image, n, start, *args, **kw)

    screen = FrozenFlowScreen(model.n_pupil, d_over_r0, 1 / 3, 8.0, 30.0, 1000.0, seed=1, pupil=model.pupil)
    ctrl = Capture(build_solver("gs", gs, unwrap="wls_fast"), projector, schedule=(25,) * 10 + (5,), warm="predicted")
    run_loop(screen, dm, model, ctrl, n_steps, 0.5, lambda r: {})
    return [c[0] for c in captured[-keep:]], [c[1] for c in captured[-keep:]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pupil", type=int, default=106)
    ap.add_argument("--q", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--iterations", type=int, nargs="+", default=[1, 2, 5])
    ap.add_argument("--threads", type=int, default=1, help="FFT threads of GS")
    ap.add_argument("--energy", type=float, default=1e-6, help="share of the command matrix's norm left out")
    a = ap.parse_args()
    pupil = circular_pupil(a.pupil)
    # the campaign's model: system.fft_size=fast's padded length, fft_backend=auto
    model = timing_model(a.pupil, a.q, {"kind": "pyramid", "separation": 1.2}, "fast", threads=a.threads)
    gs = GerchbergSaxton(model)
    geometry = DMGeometry(n_across=32, pitch=1 / 24)
    dm = DeformableMirror(geometry, a.pupil, actuators_in_pupil(geometry))
    before_p, after_p = DenseProjector(dm, pupil), CommandProjector(dm, pupil)
    frames = {d: loop_frames(model, gs, dm, after_p, d) for d in (16.0, 32.0)}
    print(f"P = {a.pupil}, n_fft = {model.n_fft} ({resolve_backend('auto', model.n_fft)}), complex64, "
          f"{a.threads} thread(s), {dm.n_commands} actuators, detector {model.n_fft} x {model.n_fft}")

    # what the new paths move
    for d, (wrapped, _) in frames.items():
        diff = max(float(np.abs(unwrap_phase(w, pupil, "wls_fast") - unwrap_phase(w, pupil, "wls")).max())
                   for w in wrapped)
        unwrapped = [unwrap_phase(w, pupil, "wls") for w in wrapped]
        proj = max(float(np.abs(after_p(u) - before_p(u)).max() / np.abs(before_p(u)).max()) for u in unwrapped)
        print(f"  D/r0 {d:g}: wls_fast - wls, largest over {len(wrapped)} loop frames {diff:.2e} rad; "
              f"projection, largest difference / largest command {proj:.2e}")
    influence = dm.influence_functions()
    full = LinearReconstructor.from_matrices(model.image(np.zeros((a.pupil, a.pupil))),
                                             interaction_columns(model, influence, 0.05, "derivative"))
    fast = full.restricted(a.energy)
    images = np.stack(frames[16.0][1] + frames[32.0][1])
    c_full = full.reconstruct(images)
    print(f"  linear: {fast.pixels.size} of {model.n_fft ** 2} pixels ({fast.pixels.size / model.n_fft ** 2:.1%}) "
          f"at energy {a.energy:g}; largest difference / largest command "
          f"{np.abs(fast.reconstruct(images) - c_full).max() / np.abs(c_full).max():.2e}")

    wrapped = {d: f[0][-1] for d, f in frames.items()}
    image = frames[16.0][1][-1]
    phase = {d: unwrap_phase(w, pupil, "wls") for d, w in wrapped.items()}
    runs = {f"GS {n} it.": (lambda n=n: gs.reconstruct(image, n_iter=n)) for n in a.iterations}
    for d in wrapped:
        runs[f"unwrap wls, D/r0 {d:g}"] = lambda d=d: unwrap_phase(wrapped[d], pupil, "wls")
        runs[f"unwrap wls_fast, D/r0 {d:g}"] = lambda d=d: unwrap_phase(wrapped[d], pupil, "wls_fast")
    runs["projection, dense"] = lambda: before_p(phase[16.0])
    runs["projection, sparse"] = lambda: after_p(phase[16.0])
    runs["linear, all pixels f64"] = lambda: full.reconstruct(image)
    runs["linear, restricted f32"] = lambda: fast.reconstruct(image)
    raar = {when: SolverController(build_solver("raar", gs, unwrap=u), p) for when, u, p in
            (("before", "wls", before_p), ("after", "wls_fast", after_p))}
    for n in a.iterations:
        for when, ctrl in raar.items():
            runs[f"raar {n} eq. frame, {when}"] = lambda n=n, c=ctrl: c.frame(frames[32.0][1][-1], n)
    ms = time_calls(runs, a.repeats)
    lo, hi = min(a.iterations), max(a.iterations)
    one = (ms[f"GS {hi} it."] - ms[f"GS {lo} it."]) / (hi - lo) if hi > lo else ms[f"GS {lo} it."] / lo
    print(f"  one GS iteration (marginal): {one:.2f} ms")
    for key, t in ms.items():
        print(f"  {key:30s} {t:8.3f} ms   ratio to one GS iteration {t / one:7.3f}")
    lin = ms["linear, all pixels f64"] / ms["linear, restricted f32"]
    print(f"  linear controller: {lin:.1f}x faster restricted")
    for d in wrapped:
        for n in a.iterations:
            gs_n = ms[f"GS {n} it."]
            before = gs_n + ms[f"unwrap wls, D/r0 {d:g}"] + ms["projection, dense"]
            after = gs_n + ms[f"unwrap wls_fast, D/r0 {d:g}"] + ms["projection, sparse"]
            print(f"  D/r0 {d:g}, GS {n} it. + unwrap + projection: before {before:7.2f} ms ({before / gs_n:5.2f}x its "
                  f"GS), after {after:7.2f} ms ({after / gs_n:5.2f}x its GS, {1e3 / after:6.1f} Hz)")
    for n in a.iterations:
        b, f = (ms[f"raar {n} eq. frame, {w}"] for w in ("before", "after"))
        print(f"  D/r0 32, raar {n} eq. + projection: before {b:7.2f} ms ({b / ms[f'GS {n} it.']:5.2f}x GS {n} it.), "
              f"after {f:7.2f} ms ({f / ms[f'GS {n} it.']:5.2f}x)")


if __name__ == "__main__":
    main()
