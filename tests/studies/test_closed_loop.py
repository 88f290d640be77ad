"""Closed-loop study at smoke scale: the contract, the loop's physics, registration errors, bad input."""

import json

import numpy as np
import xarray as xr

from pipeline.campaign import store
from tests.campaign.conftest import run_cli
from tests.cli_fork import run_cli_forked


def _run(out, *overrides):
    res = run_cli("study=closed_loop", "scale=smoke", f"results_dir={out}", "progress=false", *overrides)
    assert res.returncode == 0, res.stderr[-2000:]
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    return ds, json.loads((out / "summary.json").read_text())


def test_closed_loop_contract_and_physics(smoke_campaign, redraw):
    """On the closed-loop study of the shared smoke campaign (``study=all scale=smoke``)."""
    out = smoke_campaign.root / "closed_loop"
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    s = json.loads((out / "summary.json").read_text())
    assert list(ds["controller"].values) == ["linear", "gs", "gs_warm"]
    assert ds["residual_rms"].dims == ("screen", "controller", "step")
    assert ds["strehl"].dims == ("screen", "controller", "step")
    assert ds["gs_iterations"].dims == ("controller", "step")
    assert ds["psf"].dims == ("controller", "step", "fy", "fx")
    assert ds["psf_best_flat"].dims == ("fy", "fx")
    assert ds.sizes["screen"] == 2 and ds.sizes["step"] == 7
    assert np.all(ds["done"].values == 1)
    r = ds["residual_rms"]
    assert np.all(np.isfinite(r.values)) and np.all(np.isfinite(ds["strehl"].values))
    # every controller starts from the same uncorrected screen
    assert np.ptp(r.sel(step=0).values, axis=1).max() < 1e-6
    # on a strong screen the GS loop's residual falls over the first steps, and its Strehl rises
    g = r.sel(controller="gs")
    assert np.all(g.sel(step=0).values > 2.0)
    assert np.all(np.diff(g.isel(step=slice(0, 4)).values, axis=-1) < 0)
    sr = ds["strehl"].sel(controller="gs")
    assert np.all(sr.sel(step=3).values > 3 * sr.sel(step=0).values)
    # the best flat is diffraction limited: Strehl 1 at its centre
    assert float(ds["psf_best_flat"].max()) == 1.0
    assert list(ds["gs_iterations"].sel(controller="gs").values) == [0] + [25] * 6
    assert list(ds["gs_iterations"].sel(controller="gs_warm").values) == [0, 25] + [10] * 5
    assert np.all(ds["gs_iterations"].sel(controller="linear").values == 0)
    # registration: stored, and within the bar
    reg = s["registration"]
    assert abs(reg["pitch_error"]) < 0.02 and reg["offset_error_pitch"] < 0.2
    c = s["controllers"]
    assert set(c) == {"linear", "gs", "gs_warm"}
    for v in c.values():
        assert {"residual_rms_3", "strehl_3", "residual_rms_last", "strehl_last", "gs_iterations_to_target",
                "seconds_per_step"} <= set(v)
    assert isinstance(s["linear_diverges"], bool)
    assert c["gs"]["residual_rms_3"] < c["gs"]["residual_rms_0"] / 2
    assert (redraw("closed_loop") / "figures" / "closed_loop_psfs.png").exists()


def test_injected_registration_error_is_stored_and_the_loop_runs(tmp_path):
    ds, s = _run(tmp_path, "study.controllers=[gs]", "study.registration.error_shift=[0.4,0.0]",
                 "study.registration.error_rotation=1.0")
    assert 0.3 < s["registration"]["offset_error_pitch"] < 0.5
    assert s["registration"]["max_position_error_pitch"] > 0.4
    d = ds["dm_registered"] - ds["dm_true"]
    assert abs(float(d.sel(dm_param="rotation")) - 1.0) < 0.1
    r = ds["residual_rms"].sel(controller="gs")
    assert np.all(np.isfinite(r.values)) and np.all(r.isel(step=-1).values < r.sel(step=0).values)


def test_bad_closed_loop_config_is_one_line_naming_the_key(tmp_path):
    res = run_cli_forked("study=closed_loop", "scale=smoke", f"results_dir={tmp_path / 'x'}",
                         "study.controllers=[gs,foo]")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith("error: study.controllers:")
    assert not (tmp_path / "x" / "data.zarr").exists()
    res = run_cli_forked("study=closed_loop", "scale=smoke", f"results_dir={tmp_path / 'y'}", "study.report_step=99")
    assert res.returncode == 2 and "study.report_step" in res.stderr


def test_stroke_clips_the_stored_commands_and_a_noisy_matrix_changes_the_linear_loop(smoke_campaign, tmp_path):
    # The unlimited, noise-free loops: those of the shared smoke campaign (a controller's numbers do not
    # depend on which others run beside it: its case seeds and the shared screens are the same).
    clean = xr.open_zarr(str(smoke_campaign.root / "closed_loop" / "data.zarr"),
                         consolidated=store.CONSOLIDATED).sel(controller=["linear", "gs"]).load()
    ds, s = _run(tmp_path / "stroke", "study.controllers=[linear,gs]", "study.dm.stroke=0.3",
                 "study.im_photons=1e5", "study.im_frames=2")
    cmd = ds["commands"]
    assert cmd.dims == ("screen", "controller", "step", "actuator")
    driven = np.isfinite(cmd.isel(screen=0, controller=0, step=0).values)
    assert driven.sum() == int(ds["n_controlled"]) and np.all(cmd.values[..., ~driven] != cmd.values[..., ~driven])
    assert np.nanmax(np.abs(cmd.values)) <= 0.3 + 1e-6
    sat = ds["saturated_actuators"]
    assert sat.sel(step=0).max() == 0 and int(sat.isel(step=-1).max()) > 0
    # the saturated actuators counted are those at the limit in the stored commands
    at_limit = (np.abs(cmd.values) >= 0.3 * (1 - 1e-6)).sum(axis=-1)
    np.testing.assert_array_equal(sat.values, at_limit)
    # a 0.3 rad stroke cannot correct a D/r0 = 8 screen: the GS loop ends well above the unlimited one
    g, g0 = ds["residual_rms"].sel(controller="gs"), clean["residual_rms"].sel(controller="gs")
    assert np.all(g.isel(step=-1).values > 2 * g0.isel(step=-1).values)
    # without saturation the stored commands of the unlimited mirror run past 0.3 rad
    assert np.nanmax(np.abs(clean["commands"].values)) > 0.3 and int(clean["saturated_actuators"].max()) == 0
    # the noisy matrix (1e5 photons, 2 frames) moves the linear loop, not the GS one's first frame
    assert not np.array_equal(ds["residual_rms"].sel(controller="linear").values,
                              clean["residual_rms"].sel(controller="linear").values)
    assert s["calibration"] == {"dm_stroke_rad": 0.3, "im_photons": 1e5, "im_frames": 2, "leak": 0.0,
                                "clip_integrator": False}
    c = s["controllers"]["gs"]
    assert len(c["saturated_actuators"]) == ds.sizes["step"] and c["saturated_actuators_max"] > 0
    assert "linear_steps_to_divergence" in s and "linear_best_step" in s


def test_solvers_close_the_static_loop_as_gs_does(smoke_campaign, tmp_path):
    """raar at gs's budget per frame and raar_warm at gs_warm's schedule; gs's loop is the shared campaign's."""
    clean = xr.open_zarr(str(smoke_campaign.root / "closed_loop" / "data.zarr"),
                         consolidated=store.CONSOLIDATED).sel(controller=["gs"]).load()
    ds, s = _run(tmp_path, "study.controllers=[gs,raar,raar_warm]")
    np.testing.assert_array_equal(ds["residual_rms"].sel(controller=["gs"]).values, clean["residual_rms"].values)
    assert list(ds["gs_iterations"].sel(controller="raar").values) == [0] + [25] * 6
    assert list(ds["gs_iterations"].sel(controller="raar_warm").values) == [0, 25] + [10] * 5
    for c in ("raar", "raar_warm"):
        r = ds["residual_rms"].sel(controller=c)
        assert np.all(r.isel(step=-1).values < 0.5 * r.sel(step=0).values), c
        assert s["controllers"][c]["gs_iterations_total"] == int(ds["gs_iterations"].sel(controller=c).sum())
    res = run_cli_forked("study=closed_loop", "scale=smoke", f"results_dir={tmp_path / 'x'}",
                         "study.controllers=[raar_warm]", "study.warm_start=detector")
    assert res.returncode == 2 and res.stderr.strip().splitlines()[-1].startswith("error: study.warm_start:")
