"""Calibration of a Zernike WFS and of a 3-sided pyramid from recordings HCIpy's optics made.

The recordings come from HCIpy (its ZernikeWavefrontSensorOptics with a finely sampled dot, widened to
hold it off the PSF; its pyramid optics with a 3-sided surface), never from the reconstruction model,
with a segmented pupil, spider vanes, an obstruction and noise. The truths the checks compare to are
what the synthesiser drew (``synthesis.yaml``), not anything the calibration computed.
"""

import numpy as np
import pytest

from pipeline.bench.procedure import calibrate_and_fit, calibrate_only
from pipeline.bench.recording import read_recording
from pipeline.bench.synthesize import BenchSpec, PupilSpec, synthesize
from pipeline.bench.zernike_calibration import calibrate_zernike, reference_residual
from pipeline.optics.mask import ZernikeDot
from pipeline.optics.sensor import FourierFilterModel, mask_inverse

BENCH = dict(pupil_px=32, oversample=2, n_modes=20, n_screens=2, d_over_r0=[4.0], focal_camera_set=0,
             z_amplitudes=[0.0], simulator="hcipy")


@pytest.fixture(scope="module")
def zwfs(tmp_path_factory):
    """An HCIpy-made ZWFS recording: dot 10 % off in size and depth, 0.25 lambda/D off the PSF."""
    out = tmp_path_factory.mktemp("z") / "zwfs"
    truth = synthesize(out, BenchSpec(**BENCH, detector_px=64, sensor="zernike", screen_rms=[0.1],
                                      pupil=PupilSpec(segments_across=3, vanes=3, obstruction=0.2)), seed=1)
    return read_recording(out), truth


@pytest.fixture(scope="module")
def pyramid3(tmp_path_factory):
    out = tmp_path_factory.mktemp("p3") / "p3"
    truth = synthesize(out, BenchSpec(**BENCH, detector_px=96, sensor="pyramid3",
                                      pupil=PupilSpec(segments_across=3)), seed=1)
    return read_recording(out), truth


def test_zwfs_pupil_is_located_on_the_clear_frame(zwfs):
    """Measured: centre within 0.03 px, diameter 0.6 % short (a 32-px pupil cut by vanes); tolerances
    0.1 px and 1.5 %."""
    rec, truth = zwfs
    cal = calibrate_zernike(rec, 128)
    assert np.allclose(cal.centres[0], truth["axis"], atol=0.1)
    assert cal.diameter == pytest.approx(truth["diameter_px"], rel=0.015)
    # The model's pupil sits where the frame shows it: its centroid matches the clear frame's.
    p = cal.structure**2 + cal.variance
    c = np.arange(cal.n_pupil) - (cal.n_pupil - 1) / 2
    centroid = [(p * c[None, :]).sum() / p.sum(), (p * c[:, None]).sum() / p.sum()]
    clear = rec.clear_pupil - rec.dark
    yy, xx = np.mgrid[:clear.shape[0], :clear.shape[1]]
    seen = [(clear * xx).sum() / clear.sum(), (clear * yy).sum() / clear.sum()]
    start = (cal.n_fft - cal.n_pupil) // 2
    placed = [seen[0] + cal.origin[0] - start - (cal.n_pupil - 1) / 2, seen[1] + cal.origin[1] - start
              - (cal.n_pupil - 1) / 2]
    assert np.allclose(centroid, placed, atol=0.05)


def test_zwfs_dot_is_fitted_to_the_reference(zwfs):
    """The dot's diameter, delay and centre from the reference frame alone. Measured (32 px, q = 4):
    diameter 1.8 % off, delay 4 %, centre 0.004 lambda/D; reference residual nominal 0.38 -> calibrated
    0.34 -> fitted 0.021. Tolerances 4 %, 8 %, 0.02 lambda/D, and the fitted residual under 0.04 and
    under a third of the nominal model's."""
    rec, truth = zwfs
    a = calibrate_and_fit(rec, 128)
    assert a["model_kept"] == 2
    assert a["dot_diameter"] == pytest.approx(truth["dot_diameter"], rel=0.04)
    assert a["dot_phase"] == pytest.approx(truth["dot_phase"], rel=0.08)
    assert np.allclose(a["dot_offset"], truth["dot_offset"], atol=0.02)
    assert a["residual_after"] < 0.04 and a["residual_after"] < a["residual_before"] < a["residual_nominal"]
    assert a["residual_after"] < a["residual_nominal"] / 3


def test_the_variance_term_is_what_the_detector_sums(zwfs):
    """A pixel an edge crosses holds |f A + c|^2 + f (1 - f) A^2: with that term the model's flat image at the
    true dot is 3x closer to the reference than the same model with amplitude sqrt(I_clear) (measured at 106
    px: 0.148 -> 0.036; here 0.024 -> 0.008 or so); tolerance: at least 1.5x closer."""
    from dataclasses import replace

    rec, truth = zwfs
    cal = calibrate_zernike(rec, 128)
    g = cal.geometry.from_vector([np.log(truth["dot_diameter"]), truth["dot_phase"], *truth["dot_offset"]])
    with_variance = reference_residual(cal, g)
    plain = reference_residual(replace(cal, structure=np.sqrt(cal.structure**2 + cal.variance), variance=None), g)
    assert with_variance < plain / 1.5


def test_pyramid3_faces_and_apex_are_fitted(pyramid3):
    """Face tilts within 0.15 px of the drawn ones (common shift removed: it is a pupil shift), the PSF's
    offset on the apex within 0.03 lambda/D, and the fit lowers the reference residual."""
    rec, truth = pyramid3
    a = calibrate_and_fit(rec, 128)
    d = np.asarray(truth["tilts_px"]) - a["tilts"]
    assert np.abs(d - d.mean(axis=0)).max() < 0.15
    assert np.allclose(a["apex_offset"], truth["psf_offset"], atol=0.03)
    assert a["residual_after"] < a["residual_before"] < a["residual_nominal"]


def test_pyramid3_layout_refusals(pyramid3, tmp_path):
    """Frames labelled in the wrong order, or a mirrored bench (images opposite to the pushes), are refused."""
    import dataclasses

    rec, _ = pyramid3
    swapped = dataclasses.replace(rec, pupil_directions=(210.0, 90.0, 330.0))
    with pytest.raises(ValueError, match="calibration.pupil_directions.*towards their pushes"):
        calibrate_only(swapped, 128)
    mirrored = dataclasses.replace(rec, pupil_directions=(270.0, 30.0, 150.0))
    with pytest.raises(ValueError, match="calibration.pupil_directions.*opposite"):
        calibrate_only(mirrored, 128)


def test_a_dot_larger_than_the_field_is_refused(zwfs):
    import dataclasses

    rec, _ = zwfs
    with pytest.raises(ValueError, match=r"^sensor.dot_diameter: .*does not fit"):
        calibrate_only(dataclasses.replace(rec, dot_diameter=40.0), 128)


def test_area_dot_has_the_dot_area_and_moves_continuously():
    """The area-sampled dot covers pi d^2 / 4 (q px per lambda/D)^2 to 0.1 %, and it grows by the rim's
    length times the step for a small change of diameter (the binary dot jumps by whole pixels or not at
    all); a small shift of its centre moves a rim's worth of area, 2 d step."""
    q = 4.0
    for d in (0.9, 1.06, 1.3):
        area = ZernikeDot(np.pi / 2, d, "area").area(128, q).sum() / q**2
        assert area == pytest.approx(np.pi * d**2 / 4, rel=1e-3)
    d, step = 1.06, 1e-3
    a = ZernikeDot(np.pi / 2, d, "area").area(128, q)
    b = ZernikeDot(np.pi / 2, d + step, "area").area(128, q)
    c = ZernikeDot(np.pi / 2, d, "area").area(128, q, offset=(step, 0.0))
    assert (b - a).sum() / q**2 == pytest.approx(np.pi * d * step / 2, rel=0.1)
    assert np.abs(c - a).sum() / q**2 == pytest.approx(2 * d * step, rel=0.15)
    binary = ZernikeDot(np.pi / 2, d).field(128, q)
    assert np.array_equal(binary, ZernikeDot(np.pi / 2, d + step).field(128, q))


def test_gs_goes_back_through_the_inverse_of_a_grey_mask():
    """A phase mask is inverted by its conjugate (the same array, bit for bit); an area-sampled dot by
    1 / m, so that its own image of a phase is a fixed point of GS's back-propagation."""
    m = FourierFilterModel(np.ones((16, 16)), ZernikeDot(np.pi / 2, 1.06), 4, dtype=np.complex128)
    assert np.array_equal(m.mask_inverse, np.conj(m.mask_field))
    grey = FourierFilterModel(np.ones((16, 16)), ZernikeDot(np.pi / 2, 1.06, "area"), 4, dtype=np.complex128)
    assert np.abs(np.abs(grey.mask_field) - 1).max() > 0.1            # not unitary on the rim
    np.testing.assert_allclose(grey.mask_field * grey.mask_inverse, 1, atol=1e-12)
    # A pixel passing almost nothing is inverted as if it passed MASK_FLOOR (0.1): a bounded gain.
    np.testing.assert_allclose(mask_inverse(np.full(4, 0.01 + 0j)), 1.0, rtol=1e-12)


def test_gs_through_the_fitted_dot_replays_hcipy_frames(zwfs):
    """GS + unwrap of HCIpy's ZWFS frames at 0.1 rad rms through the replay's model (fitted, area-sampled dot,
    q = 4) against the same pupil with the manifest's binary dot. Measured (32 px, 2 screens, 50 iterations):
    median interior eps 0.083 against 3.5; tolerances: under 0.2, and 3x better."""
    from dataclasses import replace

    from pipeline.bench.replay import BenchReplay
    from pipeline.bench.zernike_calibration import fit_dot
    from pipeline.optics.pupil import erode
    from pipeline.reconstruct.metrics import relative_error

    rec, _ = zwfs
    cal = calibrate_zernike(rec, 128)
    ms = rec.set("turbulence_rms_0p1")
    out = {}
    for name, c in (("fitted", fit_dot(cal).calibration), ("nominal", replace(cal, geometry=replace(cal.geometry,
                                                                                                    rim="binary")))):
        rp = BenchReplay(c, rec.pupil_px, 20)
        _, unwrapped = rp.reconstruct(ms.frames, record_at=[50])
        interior = erode(rp.truth_pupil, 2).astype(float)
        out[name] = float(np.median(relative_error(rp.to_truth_grid(unwrapped[0]), ms.truth, interior)))
    assert out["fitted"] < 0.2 and out["fitted"] < out["nominal"] / 3, out
