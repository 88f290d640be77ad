"""Solvers study at smoke scale: the dataset and summary contracts, the report's section, the figures."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from studies.solvers import report_table


@pytest.fixture(scope="module")
def solvers_run(smoke_campaign):
    """The solvers study of the shared smoke campaign (read only)."""
    return smoke_campaign.root / "solvers"


def test_dataset_contract(solvers_run):
    ds = xr.open_zarr(str(solvers_run / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    d = ("mask", "solver", "budget", "amplitude", "screen")
    for var in ("error", "error_interior", "image_residual", "cost", "certificate", "stagnated"):
        assert ds[var].dims == d, var
        assert np.all(np.isfinite(ds[var].values)), var
    assert ds["stagnated"].dtype == bool
    # the verdict is the score against its limit, frame by frame
    from pipeline.reconstruct.solvers.certificate import SCORE_LIMIT
    np.testing.assert_array_equal(ds["stagnated"].values, ds["certificate"].values > SCORE_LIMIT)
    assert ds["seconds"].dims == ("mask", "solver", "amplitude", "screen")
    assert ds["noise_variance"].dims == ds["bias"].dims == ("mask", "solver", "photons")
    assert ds["noise_variance_linear"].dims == ("mask", "photons")
    assert list(ds["solver"].values) == ["gs", "gs_qn", "raar", "ml", "certified"]
    assert list(ds["budget"].values) == [2, 6]
    assert ds["cost"].attrs["units"] == "iteration-equivalents"
    # No solver spends more than its budget; GS spends exactly its iterations.
    assert np.all(ds["cost"] <= ds["budget"])
    assert bool((ds["cost"].sel(solver="gs") == ds["budget"]).all())
    # More budget, a better fit to the measured image, for every solver (the median over cases).
    r = ds["image_residual"].median(("amplitude", "screen"))
    assert np.all(r.sel(budget=6) < r.sel(budget=2))


def test_summary_and_report_table(solvers_run):
    s = json.loads((solvers_run / "summary.json").read_text())
    for key in ("median_error_interior", "range_interior", "stagnation_fraction", "budget_to_match_gs",
                "noise_variance", "noise_ratio_to_linear", "bias"):
        assert set(s[key]) == {"pyramid", "zernike"}, key
    assert set(s["range_interior"]["pyramid"]["raar"]) == {"2", "6"}
    assert s["budget_to_match_gs"]["pyramid"]["gs"] == 6           # GS reaches itself at its largest budget
    assert set(s["noise_variance"]["pyramid"]) == {"gs", "gs_qn", "raar", "ml", "certified", "linear"}
    assert 0 <= s["stagnation_fraction"]["zernike"]["ml"] <= 1
    v = s["certificate"]["pyramid"]["raar"]["6"]
    assert v["frames"] >= v["failed"] + v["solved"]
    assert 0 <= v["missed"] <= v["failed"] and 0 <= v["false_flags"] <= v["solved"] and v["flagged"] <= v["frames"]
    table = report_table(s)
    assert len(table["rows"]) == 2 * 5 and "No claim is judged" in table["note"]


def test_report_has_a_beyond_the_paper_section(smoke_copy):
    from pipeline.report.render import build

    html, md = build(smoke_copy("solvers").parent)
    text = md.read_text()
    assert "## solvers — beyond the paper" in text
    section = text.split("## solvers — beyond the paper")[1].split("\n## ")[0]
    assert "Beyond the paper: solvers at equal cost" in section and "| pyramid | raar |" in section
    assert "✘" not in section and "✔" not in section


def test_figures_only_rebuilds_the_figures(redraw):
    out = redraw("solvers")
    assert {p.name for p in (out / "figures").glob("*.png")} >= {
        "solvers_error.png", "solvers_range.png", "solvers_noise.png"}
