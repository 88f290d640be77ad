"""Bench replay through the campaign engine at smoke scale: the DataTree contract, summary, figures, resume."""

import json
import shutil

import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.campaign import store
from tests.bench.conftest import copy_recording, tiny_recording  # noqa: F401  (shared fixtures)
from tests.campaign.conftest import run_cli, run_counting_writes

SMOKE = ("study=bench_replay", "scale=smoke", "progress=false")


@pytest.fixture(scope="module")
def default_run(smoke_campaign):
    """No study.recording: a recording is synthesised into the results folder and replayed (the bench replay
    of the shared smoke campaign, read only)."""
    return smoke_campaign.root / "bench_replay"


def test_store_is_a_datatree_with_the_contract(default_run):
    tree = xr.open_datatree(str(default_run / "data.zarr"), engine="zarr", consolidated=store.CONSOLIDATED)
    assert set(tree.children) == {"calibration", "z19", "turbulence_dr0_4", "turbulence_dr0_16"}
    c = tree["calibration"].dataset
    assert c["pupil"].dims == ("y", "x") and c["face_tilts"].dims == ("face", "axis")
    assert list(c["face"].values) == ["+x+y", "-x+y", "-x-y", "+x-y"] and c["face_tilts"].attrs["units"] == "px"
    for v in ("pupil_diameter", "reference_residual_before", "reference_residual_after"):
        assert c[v].dims == () and np.isfinite(float(c[v])), v
    assert 0 < float(c["reference_residual_after"]) <= float(c["reference_residual_before"])
    z = tree["z19"].dataset
    assert z["measured_gs"].dims == ("amplitude",) and z["measured_linear"].dims == ("amplitude",)
    assert z["measured_gs"].attrs["units"] == "rad"
    p = tree["turbulence_dr0_4"].dataset
    assert p["phase_gs"].dims == ("frame", "y", "x") and p["phase_linear"].dims == ("frame", "y", "x")
    assert p.sizes["y"] == p.sizes["x"] == 24                      # P = the manifest's diameter_px
    for v in ("error_gs", "error_linear", "error_gs_interior", "image_residual"):
        assert p[v].dims == ("frame",) and np.all(np.isfinite(p[v].values)), v
    assert np.all(tree["turbulence_dr0_16"].dataset["error_fgs"].values > 0)      # the focal-camera set
    for node in tree.children.values():
        assert np.all(node.dataset["done"].values == 1)
    assert tree.attrs["study"] == "bench_replay" and tree.attrs["config_hash"]


def test_the_solvers_replay_beside_gs(default_run):
    """study.solvers (default raar, ml): each solver's phase, errors per budget (study.record_at), costs
    and certificates sit beside GS's, on the same frames; no solver spends more than its budget; the report shows
    them in a table."""
    from pipeline.figures.bench_replay import solvers_table

    p = xr.open_zarr(str(default_run / "data.zarr"), group="turbulence_dr0_4", consolidated=store.CONSOLIDATED).load()
    for sv in ("gs", "raar", "ml"):
        assert p[f"certificate_{sv}"].dims == p[f"stagnated_{sv}"].dims == ("frame",)
        assert np.all(p[f"certificate_{sv}"].values > 0) and p[f"stagnated_{sv}"].dtype == bool
    for sv in ("raar", "ml"):
        assert p[f"phase_{sv}"].dims == p["phase_gs"].dims
        assert p[f"error_{sv}_iter"].dims == ("frame", "iteration")
        assert np.all(np.isfinite(p[f"error_{sv}"].values))
        assert bool((p[f"cost_{sv}"] <= p["iteration"]).all())
        # at the largest budget each solver fits the measured frames better than its single-iteration start
        e = p[f"error_{sv}_iter"].median("frame")
        assert float(e.isel(iteration=-1)) < float(e.isel(iteration=0))
    s = json.loads((default_run / "summary.json").read_text())
    t = solvers_table(s)
    assert [r[1] for r in t["rows"] if r[0] == "turbulence_dr0_4"] == ["gs", "ml", "raar"]
    c = s["sets"]["turbulence_dr0_4"]
    for sv in ("gs", "raar", "ml"):
        assert 0 <= c[f"missed_{sv}"] <= c["n_frames"] and 0 <= c[f"stagnated_{sv}"] <= c["n_frames"]


def test_physics_at_smoke_scale(default_run):
    s = json.loads((default_run / "summary.json").read_text())
    t4 = s["sets"]["turbulence_dr0_4"]
    assert t4["error_gs"] < t4["error_linear"]
    z = xr.open_zarr(str(default_run / "data.zarr"), group="z19", consolidated=store.CONSOLIDATED).load()
    a, gs, lin = z["amplitude"].values, z["measured_gs"].values, z["measured_linear"].values
    assert np.all(np.sign(gs[a != 0]) == np.sign(a[a != 0]))       # Z19 comes back with its sign
    assert np.all(np.abs(gs - a)[np.abs(a) >= 1] < np.abs(lin - a)[np.abs(a) >= 1])   # and GS saturates later
    assert s["calibration"]["reference_residual_after"] <= s["calibration"]["reference_residual_before"]
    assert set(s["calibration"]["face_tilts"]) == {"+x+y", "-x+y", "-x-y", "+x-y"}


def test_figures_and_summary_from_the_store(default_run, smoke_copy):
    stems = ("bench_reference", "bench_pupil", "bench_linearity", "bench_turbulence_dr0_4",
             "bench_turbulence_dr0_4_iterations", "bench_turbulence_dr0_4_linear_vs_gs")
    for stem in stems:
        for ext in ("png", "pdf"):
            assert (default_run / "figures" / f"{stem}.{ext}").stat().st_size > 1000, stem
    out = smoke_copy("bench_replay")
    before = (out / "summary.json").read_text()
    (out / "summary.json").unlink()
    shutil.rmtree(out / "figures")
    res = run_cli(*SMOKE, f"results_dir={out}", "figures_only=true")
    assert res.returncode == 0, res.stderr[-2000:]
    assert (out / "summary.json").read_text() == before
    for stem in stems:
        assert (out / "figures" / f"{stem}.png").stat().st_size > 1000, stem


def test_resume_recomputes_only_what_is_missing(default_run, tmp_path, make_cfg):
    out = tmp_path / "copy"
    shutil.copytree(default_run, out)
    cfg = make_cfg(*SMOKE, f"results_dir={out}", f"cache_dir={tmp_path / 'cache'}", "executor.n_workers=1")
    group = zarr.open_group(str(out / "data.zarr"), mode="r+")
    before = group["turbulence_dr0_4"]["phase_gs"][...]
    group["turbulence_dr0_4"]["done"][1] = 0
    group["turbulence_dr0_4"]["phase_gs"][1] = np.nan
    written = run_counting_writes(cfg)
    # The calibration and fit come back from the cache; only the missing frame's batch is recomputed.
    assert [r["group"] for r in written] == ["turbulence_dr0_4"] and written[0]["frame"] == slice(0, 2)
    np.testing.assert_array_equal(group["turbulence_dr0_4"]["phase_gs"][...], before)


@pytest.fixture(scope="module")
def given_run(tiny_recording, tmp_path_factory):   # noqa: F811
    """A given recording replayed with a fit stopped at its first evaluation (``study.fit_max_nfev=1``)."""
    out = tmp_path_factory.mktemp("given")
    res = run_cli(*SMOKE, f"study.recording={tiny_recording}", "study.fit_max_nfev=1", f"results_dir={out}")
    assert res.returncode == 0, res.stderr[-2000:]
    return out


def test_a_given_recording_is_replayed(given_run):
    assert not (given_run / "recording").exists()
    s = json.loads((given_run / "summary.json").read_text())
    assert set(s["sets"]) == {"z19", "turbulence_dr0_4", "turbulence_dr0_16"}


def test_another_recording_is_refused_on_an_existing_store(default_run, tiny_recording, tmp_path):  # noqa: F811
    """The store is tied to the recording's content, not only to the config."""
    out = tmp_path / "copy"
    shutil.copytree(default_run, out)
    rec = out / "recording"
    data = (rec / "reference.fits").read_bytes()
    shutil.rmtree(rec)
    shutil.copytree(tiny_recording, rec)
    (rec / "synthesis.yaml").write_text((default_run / "recording" / "synthesis.yaml").read_text())
    res = run_cli(*SMOKE, f"results_dir={out}")
    assert res.returncode != 0 and "different configuration" in res.stderr, res.stderr[-2000:]
    assert data


def _frames_edit(rec, edit):
    from astropy.io import fits

    f = rec / "pupil_calibration.fits"
    cube = fits.getdata(f).astype(np.float64)
    dark = fits.getdata(rec / "dark.fits").astype(np.float64)
    edit(cube, dark)
    fits.PrimaryHDU(cube.astype(np.float32)).writeto(f, overwrite=True)


@pytest.mark.parametrize("name, edit, needle", [
    ("no-pupil", lambda c, d: c.__setitem__(1, d + np.random.default_rng(1).normal(0, 2, d.shape)),
     "calibration.pupil_frames[1] (-x+y): no illuminated pupil image"),
    ("two-pupils", lambda c, d: c.__setitem__(2, c[2] + c[0] - d),
     "calibration.pupil_frames[2] (-x-y): two pupil images are lit"),
    ("cut-by-the-edge", lambda c, d: c.__setitem__(3, np.roll(c[3], 12, axis=1)),
     "calibration.pupil_frames[3] (+x-y): the pupil image (centre"),
])
def test_a_recording_that_is_not_one_pupil_per_frame_is_refused_before_anything_is_written(
        copy_recording, tmp_path, name, edit, needle):  # noqa: F811
    rec = copy_recording(name)
    _frames_edit(rec, edit)
    out = tmp_path / "out"
    res = run_cli(*SMOKE, f"study.recording={rec}", f"results_dir={out}")
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and needle in lines[0], res.stderr[-2000:]
    assert not out.exists() or not any(out.iterdir())


def test_a_fit_stopped_at_its_limit_is_flagged_and_never_kept_when_worse(given_run):
    tmp_path = given_run
    c = xr.open_zarr(str(tmp_path / "data.zarr"), group="calibration", consolidated=store.CONSOLIDATED).load()
    assert int(c["fit_limit_reached"]) == 1 and int(c["fit_evaluations"]) == 1
    residuals = [float(c[f"reference_residual_{k}"]) for k in ("nominal", "before", "fitted")]
    assert float(c["reference_residual_after"]) == min(residuals)
    s = json.loads((tmp_path / "summary.json").read_text())["calibration"]
    assert s["fit_limit_reached"] is True and s["model_kept"] in ("nominal", "calibrated", "fitted")
    assert s["n_modes_supported"] == 30                         # system.n_modes of the smoke system
    log = (tmp_path / "run.log").read_text()
    assert "fit stopped at its evaluation limit (1 evaluations, study.fit_max_nfev)" in log


@pytest.mark.parametrize("override, needle", [
    ("study.solvers=[gs]", "unknown 'gs'"),          # GS is replayed always: not a solver beside it
    ("study.solvers=[raar,raar]", "needs distinct"),
    ("study.solvers=[hio]", "unknown 'hio'"),
])
def test_a_bad_solver_list_is_refused_naming_the_key(make_cfg, override, needle):
    from studies.bench_replay import _validate_keys

    cfg = make_cfg("study=bench_replay", "scale=smoke", override)
    with pytest.raises(ValueError) as err:
        _validate_keys(cfg)
    assert str(err.value).startswith("study.solvers: ") and needle in str(err.value)


@pytest.fixture(scope="module")
def other_masks(tmp_path_factory):
    """Smoke replays of synthesised recordings of the 3-sided pyramid and the Zernike WFS (format version 2)."""
    root = tmp_path_factory.mktemp("masks")
    runs = {}
    for kind, extra in (("pyramid3", ["study.synthetic.detector_px=80"]),
                        ("zernike", ["study.synthetic.screen_rms=[0.1]", "study.synthetic.z_amplitudes=[-0.1,0,0.1]"])):
        out = root / kind
        r = run_cli(*SMOKE, f"system.mask.kind={kind}", "study.solvers=[raar]", *extra, f"results_dir={out}",
                    timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        runs[kind] = out
    return runs


def test_a_zernike_recording_replays_with_its_dot_and_the_analytic_formula(other_masks):
    out = other_masks["zernike"]
    assert "bench-recording/2" in (out / "recording" / "recording.yaml").read_text()
    tree = xr.open_datatree(str(out / "data.zarr"), engine="zarr", consolidated=store.CONSOLIDATED)
    c = tree["calibration"].dataset
    assert "face" not in c.dims and c["dot_offset"].dims == ("axis",) and c["dot_diameter"].attrs["units"] == "lambda/D"
    assert c["pupil_variance"].dims == ("y", "x")
    s = json.loads((out / "summary.json").read_text())
    assert s["sensor"] == "zernike"
    cal = s["calibration"]
    assert cal["reference_residual_after"] < cal["reference_residual_before"] < cal["reference_residual_nominal"]
    rms = s["sets"]["turbulence_rms_0p1"]
    for key in ("error_gs", "error_linear", "error_analytic", "error_raar", "clipped_analytic"):
        assert key in rms, key
    assert "analytic" in s["sets"]["z19"]["linear_range"]


def test_a_pyramid3_recording_replays_face_by_face(other_masks):
    out = other_masks["pyramid3"]
    tree = xr.open_datatree(str(out / "data.zarr"), engine="zarr", consolidated=store.CONSOLIDATED)
    c = tree["calibration"].dataset
    assert list(c["face"].values) == ["90", "210", "330"] and c["face_tilts"].shape == (3, 2)
    s = json.loads((out / "summary.json").read_text())
    assert s["sensor"] == "pyramid3" and set(s["calibration"]["face_tilts"]) == {"90", "210", "330"}
    assert s["calibration"]["reference_residual_after"] <= s["calibration"]["reference_residual_before"]
    assert s["sets"]["turbulence_dr0_4"]["error_gs"] < s["sets"]["turbulence_dr0_4"]["error_linear"]


def test_the_paper_claims_are_judged_on_a_pyramid_only(other_masks):
    from pipeline.claims import NOT_RUN, judge
    from pipeline.claims.bench_replay import CLAIMS

    for kind in ("zernike", "pyramid3"):
        s = json.loads((other_masks[kind] / "summary.json").read_text())
        rows = judge(CLAIMS, s)
        assert all(r.verdict == NOT_RUN and kind in r.ours for r in rows)
