"""Calibration and fit on synthetic benches: geometry recovered, orientation from the labels, sign of Z19.

Recordings are made by this package's 2x-finer binned simulator or by HCIpy's
pyramid optics (MFT, apex between focal pixels), with segment gaps, +-1.5 %
face slopes, a PSF ~0.1 lambda/D off the apex, a non-integer pupil diameter,
a detector smaller than the FFT grid, noise and a dark; never by the model.
"""

import numpy as np
import pytest
import yaml

from pipeline.bench.calibration import calibrate
from pipeline.bench.fit import fit
from pipeline.bench.recording import MANIFEST, read_recording
from pipeline.bench.replay import BenchReplay
from pipeline.bench.synthesize import BenchSpec, synthesize
from pipeline.reconstruct.linear import LinearReconstructor, push_pull_columns
from pipeline.reconstruct.metrics import relative_error

P = 48
SPEC = dict(pupil_px=P, detector_px=116, oversample=2, n_modes=30, n_screens=3, z_amplitudes=[-0.5, 0.5],
            d_over_r0=[4.0], focal_camera_set=0.0)
BENCHES = [("ours", "normal"), ("ours", "mirrored"), ("hcipy", "normal"), ("hcipy", "mirrored")]


@pytest.fixture(scope="module")
def benches(tmp_path_factory):
    out = {}
    for k, (sim, orient) in enumerate(BENCHES):
        path = tmp_path_factory.mktemp("bench") / f"{sim}_{orient}"
        truth = synthesize(path, BenchSpec(simulator=sim, orientation=orient, **SPEC), seed=10 + k)
        rec = read_recording(path)
        cal = calibrate(rec, 4 * P)
        out[(sim, orient)] = (path, rec, truth, cal, fit(cal, rec, max_nfev=60))
    return out


def _replay(cal, rec):
    rp = BenchReplay(cal, rec.pupil_px, SPEC["n_modes"])
    linear = LinearReconstructor.from_matrices(cal.reference, push_pull_columns(rp.sensor(), rp.basis.modes, 0.01))
    return rp, linear


@pytest.mark.parametrize("bench", BENCHES, ids=lambda b: "-".join(b))
def test_calibration_recovers_the_geometry(benches, bench):
    _, _, truth, cal, _ = benches[bench]
    np.testing.assert_allclose(cal.centres, truth["pupil_centres"], atol=0.2)
    t, ours = np.asarray(truth["tilts_px"]), cal.geometry.tilts_px
    # The common displacement of the four faces is a pupil shift: compare the tilts about their mean.
    np.testing.assert_allclose(ours - ours.mean(0), t - t.mean(0), atol=0.2)
    assert abs(cal.diameter / truth["diameter_px"] - 1) < 0.005
    assert cal.diameter != pytest.approx(P, abs=0.05)           # measured, not the nominal value


def test_the_fits_threads_change_no_number(benches):
    """The coarse search and the Jacobian's columns on two threads: the same fit, bit for bit."""
    _, rec, _, cal, one = benches[("hcipy", "normal")]
    two = fit(cal, rec, max_nfev=60, threads=2)
    np.testing.assert_array_equal(two.calibration.geometry.vector(), one.calibration.geometry.vector())
    assert (two.n_evaluations, two.reference_after, two.kept) == (one.n_evaluations, one.reference_after, one.kept)
    np.testing.assert_array_equal(two.pupil_after, one.pupil_after)
    with pytest.raises(ValueError, match=r"^threads\b"):
        fit(cal, rec, threads=0)


@pytest.mark.parametrize("bench", BENCHES, ids=lambda b: "-".join(b))
def test_fit_lowers_the_reference_residual_and_finds_the_psf(benches, bench):
    _, _, truth, cal, res = benches[bench]
    assert res.reference_after < res.reference_before
    np.testing.assert_allclose(res.calibration.geometry.apex_offset, truth["psf_offset"], atol=0.04)


@pytest.mark.parametrize("bench", BENCHES, ids=lambda b: "-".join(b))
def test_z19_has_the_right_sign(benches, bench):
    _, rec, _, _, res = benches[bench]
    rp, linear = _replay(res.calibration, rec)
    z = rec.set("z19")
    _, unwrapped = rp.reconstruct(z.frames, record_at=[50])
    gs = rp.project(unwrapped[0])[:, z.noll - 2]
    lin = linear.reconstruct(rp.cal.subtract_dark(z.frames))[:, z.noll - 2]
    np.testing.assert_allclose(gs, z.amplitudes, rtol=0.15)
    assert np.all(np.sign(lin) == np.sign(z.amplitudes)) and np.all(np.abs(lin) > 0.2)


def test_labels_decide_the_face_mapping(benches, tmp_path):
    """The same frames with the labels of the other orientation give another, wrong model:
    the mapping comes from pupil_quadrants, not from an assumed orientation."""
    path, rec, _, _, res = benches[("ours", "mirrored")]
    m = yaml.safe_load((path / MANIFEST).read_text())
    m["calibration"]["pupil_quadrants"] = [m["calibration"]["pupil_quadrants"][i] for i in (2, 3, 0, 1)]
    import shutil
    wrong = tmp_path / "relabelled"
    shutil.copytree(path, wrong)
    (wrong / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))
    rec_w = read_recording(wrong)
    cal_w = calibrate(rec_w, 4 * P)
    np.testing.assert_allclose(cal_w.geometry.tilts_px, -res.calibration.geometry.tilts_px, atol=1.5)
    s, s_w = rec.set("turbulence_dr0_4"), rec_w.set("turbulence_dr0_4")
    errors = []
    for cal, r, st in ((res.calibration, rec, s), (cal_w, rec_w, s_w)):
        rp, _ = _replay(cal, r)
        _, u = rp.reconstruct(st.frames, record_at=[50])
        errors.append(np.median(relative_error(rp.to_truth_grid(u[0]), st.truth, rp.truth_disk)))
    assert errors[0] < 0.3 < 1.0 < errors[1], errors


def test_gs_beats_linear_on_an_hcipy_bench(benches):
    """The issue's check on a bench simulated by HCIpy (not by our model): D/r0 = 4."""
    _, rec, _, _, res = benches[("hcipy", "normal")]
    rp, linear = _replay(res.calibration, rec)
    s = rec.set("turbulence_dr0_4")
    _, u = rp.reconstruct(s.frames, record_at=[100])
    e_gs = relative_error(rp.to_truth_grid(u[0]), s.truth, rp.truth_disk)
    e_lin = relative_error(rp.basis_out.synthesize(linear.reconstruct(rp.cal.subtract_dark(s.frames))), s.truth,
                           rp.truth_disk)
    assert np.median(e_gs) < 0.3 and np.median(e_gs) < 0.7 * np.median(e_lin), (e_gs, e_lin)
