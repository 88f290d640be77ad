"""Dynamic-range study at smoke scale: dataset and summary contracts."""

import json

import numpy as np
import xarray as xr

from pipeline.campaign import store
from studies import run as run_study


def test_dynamic_range_smoke(smoke_campaign, redraw):
    """On the dynamic-range study of the shared smoke campaign (``study=all scale=smoke``)."""
    out = smoke_campaign.root / "dynamic_range"
    ds = xr.open_zarr(str(out / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    assert ds["error"].dims == ("input_rms", "screen", "reconstructor")
    assert ds["output_rms"].dims == ("input_rms", "screen", "reconstructor")
    assert list(ds["reconstructor"].values) == ["linear", "modulated", "gs_unwrap_25", "gs_unwrap_200"]
    np.testing.assert_allclose(ds["input_rms"].values, [0.5, 1.0, 1.5])
    e = ds["error"].values
    assert np.all(np.isfinite(e)) and np.all(e >= 0)
    s = json.loads((out / "summary.json").read_text())
    for key in ("range", "range_ratio_gs25_vs_linear", "range_ratio_gs200_vs_linear", "gs_matches_modulated_up_to"):
        assert key in s, key
    assert s["paper"] == {"range_ratio": 3, "gs_matches_modulated_up_to": {"25": 1.5, "200": 2.3}}
    # GS + unwrapping keeps the error below the nPWFS linear reconstructor's at every amplitude.
    mean = ds["error"].mean("screen")
    assert np.all(mean.sel(reconstructor="gs_unwrap_200").values < mean.sel(reconstructor="linear").values)
    assert (redraw("dynamic_range") / "figures" / "dynamic_range.png").exists()


def test_range_and_match_definitions():
    from pipeline.summaries.dynamic_range import _match, _match_from_zero, _range

    x = np.array([0.5, 1.0, 1.5, 2.0])
    assert _range(x, [0.05, 0.09, 0.2, 0.05]) == 1.0          # stays <= 10% up to 1.0
    assert _range(x, [0.2, 0.05, 0.05, 0.05]) == 0.0
    gs, mod = np.array([0.05, 0.01, 0.03, 0.5]), np.array([0.0, 0.01, 0.02, 0.1])
    assert _match(x, gs, mod) == 1.5                           # largest rms within 0.02 of modulated
    assert _match_from_zero(x, gs, mod) == 0.0                 # fails at the first level already


def test_a_chosen_order_of_reconstructors_keeps_each_ones_numbers(tmp_path, make_cfg):
    """study.reconstructors in another order: the same numbers per reconstructor (GS records its iterations
    in its own order)."""
    base = ("study=dynamic_range", "scale=smoke", "study.n_screens=1", "study.levels=[0.5,1.5]",
            "system.fft_backend=scipy")
    run_study(make_cfg(*base, f"results_dir={tmp_path / 'a'}"))
    run_study(make_cfg(*base, "study.reconstructors=[gs_unwrap_200,linear,gs_unwrap_25]",
                       f"results_dir={tmp_path / 'b'}"))
    a = xr.open_zarr(str(tmp_path / "a" / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    b = xr.open_zarr(str(tmp_path / "b" / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    assert list(b["reconstructor"].values) == ["gs_unwrap_200", "linear", "gs_unwrap_25"]
    for r in b["reconstructor"].values:
        np.testing.assert_array_equal(a["error"].sel(reconstructor=r), b["error"].sel(reconstructor=r))
    e = b["error"]
    assert not np.array_equal(e.sel(reconstructor="gs_unwrap_25"), e.sel(reconstructor="gs_unwrap_200"))
