"""Bench replay on real pupils: vanes, a central obstruction, missing segments, uneven illumination.

Each pupil kind is synthesised with the same seed as a clear (hexagonal) recording, so the
screens, the geometry and the noise are the same and only the pupil differs; then calibrated,
fitted and replayed. Both simulators make recordings (this package's 2x binned FFT pyramid,
HCIpy's MFT pyramid), never the reconstruction model. At P = 48 the lengths of the SEAL-scale
kinds (106 px) are scaled by about one half.

What must hold, against the bench tests' accuracies: the pupil-image centres within 0.2 px and
the face tilts (about their mean) within 0.2 px of the truth, the diameter within 0.5 %; GS +
unwrap's median error at D/r0 = 4 and 8 within 1.3x of the clear recording's; the Z19 linear
range no shorter than the clear one's by more than one step of its amplitude grid (0.5 rad).
Medians are over 5 screens per D/r0.
"""

import numpy as np
import pytest

from pipeline.bench.procedure import MODELS, calibrate_and_fit, kept_model
from pipeline.bench.recording import read_recording
from pipeline.bench.replay import BenchReplay
from pipeline.bench.synthesize import BenchSpec, PupilSpec, synthesize
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.metrics import linear_range

P = 48
SPEC = dict(pupil_px=P, detector_px=116, oversample=2, n_modes=30, n_screens=5,
            z_amplitudes=[-1.5, -1.0, -0.5, 0.5, 1.0, 1.5], d_over_r0=[4.0, 8.0], focal_camera_set=0.0)
KINDS = {
    "clear": {},
    "vanes2": dict(vanes=2, vane_width_px=1.0),
    "vanes3": dict(vanes=3, vane_width_px=1.5),
    "vanes4": dict(vanes=4, vane_width_px=0.5),
    "obstruction": dict(obstruction=0.35),
    "obstruction_vanes": dict(obstruction=0.3, vanes=4, vane_width_px=1.0),
    "missing": dict(missing_segments=2),
    "gradient": dict(gradient=0.2),
    "rim": dict(rim=0.3, rim_px=1.0),
}
CASES = [("ours", k) for k in ("vanes2", "vanes4", "obstruction", "missing", "gradient")] + \
        [("hcipy", k) for k in ("vanes3", "obstruction_vanes", "missing", "rim")]
#: Relative diameter accuracy per case; 0.5 % unless said. A bright rim moves the blurred edge
#: outward (the model's clear disk has none): +0.67 % here, +0.36 % at SEAL scale.
DIAMETER = {("hcipy", "rim"): 0.01}
#: Known shortfall, kept visible: thin vanes (1 px here) across an obstructed pupil leave GS stagnant on
#: some screens (image residual 0.4-0.6 against 0.15-0.25 on the clear pupil): median eps 0.37 against 0.16
#: at D/r0 = 4 (5 screens). See the README's bench replay section for the SEAL-scale numbers.
SHORTFALL = {("hcipy", "obstruction_vanes")}


def _replay(path):
    rec = read_recording(path)
    arrays = calibrate_and_fit(rec, 4 * P, max_nfev=40, threads=2)   # bit for bit the serial fit (test_calibration)
    rp = BenchReplay(kept_model(arrays, rec, 4 * P), rec.pupil_px, SPEC["n_modes"])
    z = rec.set("z19")
    _, u = rp.reconstruct(z.frames, record_at=[50])
    out = {"arrays": arrays, "z19": linear_range(z.amplitudes, rp.project(u[0])[:, z.noll - 2]), "replay": rp,
           "recording": rec}
    for d in (4, 8):
        s = rec.set(f"turbulence_dr0_{d}")
        _, u = rp.reconstruct(s.frames, record_at=[100])
        out[d] = float(np.median(relative_error(rp.to_truth_grid(u[0]), s.truth, rp.truth_pupil)))
    return out


@pytest.fixture(scope="module")
def replays(tmp_path_factory):
    root = tmp_path_factory.mktemp("pupils")
    out = {}
    for sim, kind in [("ours", "clear"), ("hcipy", "clear")] + CASES:
        truth = synthesize(root / f"{sim}_{kind}", BenchSpec(simulator=sim, pupil=PupilSpec(**KINDS[kind]), **SPEC),
                           seed=21)
        out[(sim, kind)] = (truth, _replay(root / f"{sim}_{kind}"))
    return out


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
def test_calibration_finds_the_outer_edge(replays, case):
    truth, r = replays[case]
    a = r["arrays"]
    np.testing.assert_allclose(a["centres"], truth["pupil_centres"], atol=0.2)
    t, ours = np.asarray(truth["tilts_px"]), a["tilts_calibrated"]
    np.testing.assert_allclose(ours - ours.mean(0), t - t.mean(0), atol=0.2)
    assert abs(a["diameter_calibrated"] / truth["diameter_px"] - 1) < DIAMETER.get(case, 0.005)


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.xfail(strict=True, reason="GS stagnates"))
                                  if c in SHORTFALL else c for c in CASES], ids=lambda c: "-".join(c))
def test_replay_is_as_good_as_on_the_clear_pupil(replays, case):
    _, r = replays[case]
    _, clear = replays[(case[0], "clear")]
    for d in (4, 8):
        assert r[d] <= 1.3 * clear[d], (d, r[d], clear[d])
    assert r["z19"] >= clear["z19"] - 0.5, (r["z19"], clear["z19"])


@pytest.mark.parametrize("case", CASES, ids=lambda c: "-".join(c))
def test_the_kept_model_is_the_best_of_the_three(replays, case):
    a = replays[case][1]["arrays"]
    residuals = {"nominal": a["residual_nominal"], "calibrated": a["residual_before"], "fitted": a["residual_fitted"]}
    kept = MODELS[int(a["model_kept"])]
    assert a["residual_after"] == residuals[kept] == min(residuals.values())
    assert a["residual_after"] < a["residual_nominal"]          # calibration does better than doing nothing


@pytest.mark.parametrize("case", sorted(SHORTFALL), ids=lambda c: "-".join(c))
def test_the_modal_solver_replays_the_shortfall_case_as_well_as_the_clear_pupil(replays, case):
    """Where GS stagnates (the vaned, obstructed pupil), the Poisson MAP over modal coefficients (``ml``, a
    continuous phase: no wrapped pixels to stall on) at the same 100 iteration-equivalents replays the
    screens within 1.3x of GS's error on the clear pupil. Measured (seed 21): ml 0.087 / 0.064 at D/r0 = 4 / 8
    against GS 0.374 / 0.612 on this pupil and 0.164 / 0.374 on the clear one."""
    _, r = replays[case]
    _, clear = replays[(case[0], "clear")]
    rp, rec = r["replay"], r["recording"]
    for d in (4, 8):
        s = rec.set(f"turbulence_dr0_{d}")
        out = rp.replay_solver("ml", s.frames, [100], 100, truth=s.truth, interior=rp.truth_pupil)
        e = float(np.median(out["error_ml"]))
        assert e <= 1.3 * clear[d], (d, e, clear[d])
        assert e < r[d], (d, e, r[d])                   # and better than GS on this pupil
