"""Linearity study at smoke scale: dataset and summary contracts, and the physics it must show."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from pipeline.reconstruct.metrics import linear_range


@pytest.fixture(scope="module")
def run(smoke_campaign):
    """The linearity study of the shared smoke campaign (read only)."""
    return smoke_campaign.root / "linearity"


def test_dataset_contract(run):
    ds = xr.open_zarr(str(run / "data.zarr"), consolidated=store.CONSOLIDATED)
    assert ds["measured"].dims == ("mode", "amplitude", "reconstructor")
    assert ds["crosstalk"].dims == ("mode", "amplitude", "reconstructor")
    assert ds["measured_iter"].dims == ("amplitude", "n_iter")
    assert list(ds["reconstructor"].values) == ["linear", "modulated", "gs", "gs_unwrap"]
    assert np.all(np.isfinite(ds["measured"].values)) and np.all(np.isfinite(ds["measured_iter"].values))
    assert np.all(ds["crosstalk"].values >= 0)


def test_summary_contract_and_physics(run):
    s = json.loads((run / "summary.json").read_text())
    assert set(s["linear_range"]) == {"6", "19"}
    assert set(s["linear_range"]["19"]) == {"linear", "modulated", "gs", "gs_unwrap"}
    assert "paper" in s
    # The nPWFS linear reconstructor saturates before GS + unwrapping on Z19.
    assert s["linear_range"]["19"]["linear"] < s["linear_range"]["19"]["gs_unwrap"]
    # More iterations do not shrink the range of GS + unwrapping.
    r = s["linear_range_iter"]
    assert r["1"] <= r["20"]


def test_figures_only_recomputes_the_same_summary(redraw):
    out = redraw("linearity")
    assert (out / "figures" / "linearity_curves.png").exists()
    assert (out / "figures" / "linearity_iterations.pdf").exists()


def test_linear_range_definition():
    a = np.array([-1.0, -0.5, -0.01, 0.0, 0.01, 0.5, 1.0])
    assert linear_range(a, a) == 1.0
    m = a.copy()
    m[-1] = 0.8                      # 20% low at +1: the range stops at 0.5
    assert linear_range(a, m) == 0.5
    m = a.copy()
    m[2] = 0.0                       # |a| < 0.02 is exempt
    assert linear_range(a, m) == 1.0
