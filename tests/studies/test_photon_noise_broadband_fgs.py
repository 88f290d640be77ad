"""Photon noise, broadband and f-GS studies at smoke scale: contracts and the physics they must show."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from tests.cli_fork import run_cli_forked


def _run(smoke, study):
    """The study's store and summary in the shared smoke campaign (``study=all scale=smoke``)."""
    out = smoke.root / study
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    return ds, json.loads((out / "summary.json").read_text())


def test_photon_noise(smoke_campaign, redraw):
    ds, s = _run(smoke_campaign, "photon_noise")
    assert ds["noise_variance"].dims == ("case", "photons", "reconstructor", "mode")
    assert ds["noise_error"].dims == ("case", "photons", "reconstructor")
    assert ds["bias_error"].dims == ("case", "reconstructor")
    assert list(ds["case"].values) == ["flat", "turbulent"]
    ne = ds["noise_error"]
    assert np.all(np.isfinite(ne.values)) and np.all(ne.values > 0)
    # Photon noise falls with flux for every reconstructor (1e3 -> 1e6 photons: ~30x less in rms).
    assert np.all(ne.sel(photons=1e6).values < ne.sel(photons=1e3).values / 5)
    # The noise-free flat wavefront costs the linear reconstructors nothing; the screen costs the nPWFS one.
    assert float(ds["bias_error"].sel(case="flat", reconstructor="linear")) < 1e-6
    assert float(ds["bias_error"].sel(case="turbulent", reconstructor="linear")) > 0.01
    assert set(s["ordering"]["flat"]) == {"high_flux", "low_flux"} and "paper" in s
    # The Cramér-Rao bound: as 1 / photons without read noise, and the linear reconstructor (unbiased at a
    # flat wavefront) above it and near it (1.2-1.3x on pyramids; the smoke run's 6 draws spread its
    # summed variance by about sqrt(2/6) / sqrt(modes) ~ 10 %).
    assert ds["crb"].dims == ("case", "photons", "mode")
    crb = ds["crb"].sum("mode")
    np.testing.assert_allclose(crb.sel(photons=1e3), 1e3 * crb.sel(photons=1e6), rtol=1e-6)
    lin = ds["noise_over_crb"].sel(case="flat", reconstructor="linear").values
    assert np.all(lin > 0.7) and np.all(lin < 2.0), lin
    assert s["noise_over_crb"]["flat"]["linear"]["1e+06"] == pytest.approx(lin[-1], abs=1e-3)
    redraw("photon_noise")


def test_broadband(smoke_campaign, redraw):
    ds, s = _run(smoke_campaign, "broadband")
    assert ds["measured"].dims == ("band", "n_iter", "amplitude")
    assert ds["error"].dims == ("band", "screen", "iteration")
    assert list(ds["band"].values) == ["mono", "broad"]
    assert np.all(np.isfinite(ds["measured"].values)) and np.all(np.isfinite(ds["error"].values))
    assert s["z19_max_abs_diff_25"] is not None and s["z19_max_abs_diff_25"] < 0.2   # a small effect
    assert set(s["plateau_error"]) == {"mono", "broad"} and "paper" in s
    redraw("broadband")


def test_fgs(smoke_campaign, redraw):
    ds, s = _run(smoke_campaign, "fgs")
    assert ds["error"].dims == ("D_over_r0", "screen", "method", "iteration")
    assert list(ds["method"].values) == ["gs", "fgs"]
    assert ds["phase"].dims == ("D_over_r0", "method", "iteration", "y", "x")
    # f-GS after one iteration beats GS after one iteration (paper: ~3x).
    assert s["first_iteration_ratio"]["32"] > 1.2
    redraw("fgs")


@pytest.mark.parametrize("study", ["photon_noise", "broadband", "fgs", "linearity", "dynamic_range"])
def test_unknown_key_is_refused(tmp_path, study):
    res = run_cli_forked(f"study={study}", "scale=smoke", f"results_dir={tmp_path}", "study.nonesuch=1")
    assert res.returncode != 0 and "nonesuch" in res.stderr
    assert not (tmp_path / "data.zarr").exists()
