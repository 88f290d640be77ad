"""Frozen-flow closed loop at smoke scale: the contract, the loops' physics, determinism, bad input."""

import json

import numpy as np
import pytest
import xarray as xr
import yaml

from pipeline.campaign import store
from studies.closed_loop_dynamic import STUDY
from tests.campaign.conftest import run_cli
from tests.cli_fork import run_cli_forked

CASE = ("controller", "iterations_per_frame", "d_over_r0")


def _run(out, *overrides):
    res = run_cli("study=closed_loop_dynamic", "scale=smoke", f"results_dir={out}", "progress=false", *overrides)
    assert res.returncode == 0, res.stderr[-2000:]
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    return ds, json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def smoke(smoke_campaign):
    """The study of the shared smoke campaign (read only): its folder, store and summary."""
    out = smoke_campaign.root / "closed_loop_dynamic"
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    return out, ds, json.loads((out / "summary.json").read_text())


def test_dataset_and_summary_contract(smoke, redraw):
    _, ds, s = smoke
    assert ds["residual_rms"].dims == CASE + ("step",) and ds["strehl"].dims == CASE + ("step",)
    assert list(ds["controller"].values) == ["linear", "gs"]
    assert list(ds["iterations_per_frame"].values) == [1, 5] and list(ds["d_over_r0"].values) == [4.0, 8.0]
    assert ds.sizes["step"] == 13 and np.all(ds["done"].values == 1)
    assert ds["long_exposure_strehl"].dims == CASE and ds["reconstruction_seconds"].dims == CASE[:2]
    rows = s["rows"]
    assert len(rows) == 2 * (1 + 2)          # linear once per D/r0, GS per iterations per frame
    for r in rows:
        assert {"controller", "iterations_per_frame", "d_over_r0", "long_exposure_strehl", "residual_rms",
                "reconstruction_seconds", "fitting_rms"} <= set(r)
        assert 0 < r["long_exposure_strehl"] <= 1 and r["reconstruction_seconds"] > 0
    assert set(s["fewest_iterations_per_frame"]) == {"4", "8"}
    assert set(s["sustainable_frame_rate_hz"]) == {"linear", "gs_1", "gs_5"}
    assert s["delay_frames"] == 1 and s["frame_rate_hz"] == 1000.0 and s["wind_speed_m_s"] == 10.0
    out = redraw("closed_loop_dynamic")
    for f in ("residual", "strehl", "psfs"):
        assert (out / "figures" / f"closed_loop_dynamic_{f}.png").exists()


def test_loops_physics(smoke):
    _, ds, s = smoke
    r = ds["residual_rms"]
    # every loop starts on the same open-loop frame of its D/r0, the one stored
    for d in ds["d_over_r0"].values:
        first = r.sel(d_over_r0=d, step=0).values
        np.testing.assert_allclose(first, float(ds["open_loop_rms"].sel(d_over_r0=d, step=0)), rtol=1e-6)
    # the linear loop spends no GS iteration: one loop, stored at every iterations_per_frame
    lin = r.sel(controller="linear")
    np.testing.assert_array_equal(lin.isel(iterations_per_frame=0).values, lin.isel(iterations_per_frame=1).values)
    # bootstrap (3 frames at 25 iterations), then the iterations per frame
    its = ds["gs_iterations"].sel(controller="gs", d_over_r0=4.0)
    assert list(its.sel(iterations_per_frame=5).values) == [0, 25, 25, 25] + [5] * 9
    assert list(its.sel(iterations_per_frame=1).values) == [0, 25, 25, 25] + [1] * 9
    # the loops correct: after settling, every residual is far below the open loop and above the DM's floor
    settled = r.isel(step=slice(7, None))
    open_ = ds["open_loop_rms"].isel(step=slice(7, None))
    assert np.all(settled < 0.5 * open_) and np.all(settled > 0.95 * ds["fitting_rms"].isel(step=slice(7, None)))
    # the screen moves: consecutive open-loop frames differ
    assert np.ptp(ds["open_loop_rms"].values, axis=-1).min() > 0


def test_the_same_config_gives_the_same_numbers_whatever_the_batches(smoke, tmp_path):
    _, ds, _ = smoke
    other, _ = _run(tmp_path, "study.batch_size=1", "executor.n_workers=1")
    for v in ("residual_rms", "strehl", "long_exposure_strehl", "psf_long", "fitting_rms", "saturated_actuators"):
        np.testing.assert_array_equal(other[v].values, ds[v].values, err_msg=v)


def test_delay_and_wind_change_the_loop(smoke, tmp_path):
    _, ds, _ = smoke
    d2, s2 = _run(tmp_path / "delay", "study.loop.delay=2", "study.controllers=[gs]",
                  "study.gs.iterations_per_frame=[5]")
    assert s2["delay_frames"] == 2
    a = ds["residual_rms"].sel(controller="gs", iterations_per_frame=5)
    b = d2["residual_rms"].sel(controller="gs", iterations_per_frame=5)
    # the same first frame; with two frames of delay the mirror is still flat at frame 1 (the open loop),
    # where one frame of delay has already corrected
    np.testing.assert_array_equal(a.isel(step=0).values, b.isel(step=0).values)
    np.testing.assert_allclose(b.isel(step=1).values, d2["open_loop_rms"].isel(step=1).values, rtol=1e-6)
    assert np.all(a.isel(step=1).values < 0.8 * b.isel(step=1).values)


def test_bad_config_on_the_command_line_is_one_line_and_writes_nothing(tmp_path):
    res = run_cli_forked("study=closed_loop_dynamic", "scale=smoke", f"results_dir={tmp_path / 'x'}",
                         "study.loop.delay=3")
    assert res.returncode == 2, res.stderr[-500:]
    assert res.stderr.strip().splitlines()[-1].startswith("error: study.loop.delay:")
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


@pytest.mark.parametrize("override, key", [
    ("study.loop.wind_speed=1e6", "study.loop.wind_speed"),
    ("study.loop.frame_rate=0", "study.loop.frame_rate"),
    ("study.controller.clip_integrator=true", "study.controller.clip_integrator"),
    ("study.gs.iterations_per_frame=[0,5]", "study.gs.iterations_per_frame"),
    ("study.gs.warm_start=hot", "study.gs.warm_start"),
    ("study.settle_steps=12", "study.settle_steps"),
    ("study.telescope.diameter=0", "study.telescope.diameter"),
    ("study.dm.stroke=-1", "study.dm.stroke"),
    ("study.controllers=[gs,fgs]", "study.controllers"),
    ("study.controller.unwrap=fast", "study.controller.unwrap"),
    ("study.controller.linear_energy=0", "study.controller.linear_energy"),
    ("study.controller.linear_energy=1.5", "study.controller.linear_energy"),
])
def test_bad_config_is_refused_naming_the_key(make_cfg, override, key):
    cfg = make_cfg("study=closed_loop_dynamic", "scale=smoke", override)
    with pytest.raises(ValueError) as err:
        STUDY.validate(cfg)
    assert str(err.value).startswith(f"{key}:") and "\n" not in str(err.value)


def test_the_frame_at_memory_speed_moves_the_loops_within_its_tolerances(smoke, tmp_path):
    """The paper's frame (wls, every pixel in float64) against the default one (wls_fast, the restricted float32
    command matrix): the same loops to the unwrapping's and the command matrix's stated accuracy."""
    _, ds, _ = smoke
    d2, _ = _run(tmp_path, "study.controller.unwrap=null", "study.controller.linear_energy=null")
    controller = yaml.safe_load(ds.attrs["config"])["study"]["controller"]
    assert controller["unwrap"] == "wls_fast" and controller["linear_energy"] == 1e-6
    for c, rtol in (("gs", 1e-6), ("linear", 1e-3)):
        a, b = ds["residual_rms"].sel(controller=c).values, d2["residual_rms"].sel(controller=c).values
        np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * np.abs(b).max())
    # the restricted command matrix is a reconstructor of its own: its loop is not the full matrix's
    assert not np.array_equal(ds["residual_rms"].sel(controller="linear").values,
                              d2["residual_rms"].sel(controller="linear").values)


def test_a_solver_runs_as_a_controller_at_gs_budgets(smoke, tmp_path):
    """raar beside GS at the same schedule, in iteration-equivalents: GS's loop unchanged, raar's stored and
    summarised under its own name."""
    _, ds, _ = smoke
    d2, s2 = _run(tmp_path, "study.controllers=[gs,raar]", "study.gs.iterations_per_frame=[5]")
    np.testing.assert_array_equal(d2["residual_rms"].sel(controller="gs").values,
                                  ds["residual_rms"].sel(controller="gs", iterations_per_frame=[5]).values)
    its = d2["gs_iterations"].sel(controller="raar", iterations_per_frame=5, d_over_r0=4.0)
    assert list(its.values) == [0, 25, 25, 25] + [5] * 9          # the same bootstrap and budget as GS's
    r = d2["residual_rms"].sel(controller="raar").isel(step=slice(7, None))
    assert np.all(r < 0.5 * d2["open_loop_rms"].isel(step=slice(7, None)))
    assert {"gs_5", "raar_5"} <= set(s2["sustainable_frame_rate_hz"])
    assert set(s2["fewest_per_frame_by_solver"]["raar"]) == {"4", "8"}
    assert [row["controller"] for row in s2["rows"]].count("raar") == 2


def test_the_detector_warm_start_is_gs_alone(make_cfg):
    cfg = make_cfg("study=closed_loop_dynamic", "scale=smoke", "study.controllers=[gs,raar]",
                   "study.gs.warm_start=detector")
    with pytest.raises(ValueError, match=r"^study\.gs\.warm_start: 'detector' is GS's alone"):
        STUDY.validate(cfg)
    cfg = make_cfg("study=closed_loop_dynamic", "scale=smoke", "study.controllers=[ml,linear]")
    STUDY.validate(cfg)
