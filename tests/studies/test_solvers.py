"""Solvers study at smoke scale: the dataset and summary contracts, the report's section, the figures."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from pipeline.figures.solvers import report_table


@pytest.fixture(scope="module")
def solvers_run(smoke_campaign):
    """The solvers study of the shared smoke campaign (read only)."""
    return smoke_campaign.root / "solvers"


def test_dataset_contract(solvers_run):
    ds = xr.open_zarr(str(solvers_run / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    d = ("mask", "solver", "budget", "amplitude", "screen")
    # Each mask at its own amplitudes (the smoke config's: the pyramid at 0.5, the ZWFS at 0.2 rad rms), NaN at
    # the other's.
    assert list(ds["amplitude"].values) == [0.2, 0.5]
    own = {"pyramid": 0.5, "zernike": 0.2}
    # GS, the reference (study.reference_solvers), runs every budget on the first study.reference_screens (the
    # smoke config's 1 of 2) and all but the largest on the others; the others all but the largest (NaN there).
    for var in ("error", "error_interior", "image_residual", "cost", "certificate", "stagnated"):
        assert ds[var].dims == d, var
        for mask, a in own.items():
            case = ds[var].sel(mask=mask, amplitude=a)
            assert np.all(np.isfinite(case.sel(budget=2).values)), var
            assert np.all(np.isfinite(case.sel(solver="gs", budget=6, screen=0).values)), var
            if var != "stagnated":
                assert np.all(np.isnan(case.drop_sel(solver="gs").sel(budget=6).values)), var
                assert np.all(np.isnan(case.sel(solver="gs", budget=6, screen=1).values)), var
                assert np.all(np.isnan(ds[var].sel(mask=mask).drop_sel(amplitude=a).values)), var
    assert ds["stagnated"].dtype == bool
    # the verdict is the score against its limit, frame by frame
    from pipeline.reconstruct.solvers.certificate import SCORE_LIMIT
    np.testing.assert_array_equal(ds["stagnated"].values, ds["certificate"].values > SCORE_LIMIT)
    assert ds["seconds"].dims == ("mask", "solver", "amplitude", "screen")
    assert ds["noise_variance"].dims == ds["bias"].dims == ("mask", "solver", "photons")
    assert ds["noise_variance_linear"].dims == ("mask", "photons")
    assert ds["crb"].dims == ds["noise_over_crb_linear"].dims == ("mask", "photons")
    assert ds["noise_over_crb"].dims == ("mask", "solver", "photons")
    assert np.all(np.isfinite(ds["crb"].values)) and np.all(ds["crb"].values > 0)
    np.testing.assert_allclose(ds["noise_over_crb"], ds["noise_variance"] / ds["crb"], rtol=1e-6)   # float32
    assert list(ds["solver"].values) == ["gs", "gs_qn", "raar", "ml", "certified"]
    assert list(ds["budget"].values) == [2, 6]
    assert ds["cost"].attrs["units"] == "iteration-equivalents"
    # No solver spends more than its budget; GS spends exactly its iterations.
    measured = ds["cost"].notnull()
    assert bool(((ds["cost"] <= ds["budget"]) | ~measured).all())
    assert bool(((ds["cost"].sel(solver="gs") == ds["budget"]) | ~measured.sel(solver="gs")).all())
    # More budget, a better fit to the measured image (the median over cases).
    r = ds["image_residual"].sel(solver="gs").median(("amplitude", "screen"))
    assert np.all(r.sel(budget=6) < r.sel(budget=2))


def test_summary_and_report_table(solvers_run):
    s = json.loads((solvers_run / "summary.json").read_text())
    for key in ("median_error_interior", "range_interior", "stagnation_fraction", "budget_to_match_gs",
                "noise_variance", "noise_ratio_to_linear", "noise_over_crb", "crb", "bias"):
        assert set(s[key]) == {"pyramid", "zernike"}, key
    assert set(s["range_interior"]["pyramid"]["raar"]) == {"2"} and set(s["range_interior"]["pyramid"]["gs"]) == {
        "2", "6"}                                                   # the budgets each ran
    assert s["budget_to_match_gs"]["pyramid"]["gs"] == 6           # GS reaches itself at its largest budget
    assert set(s["noise_variance"]["pyramid"]) == {"gs", "gs_qn", "raar", "ml", "certified", "linear"}
    assert 0 <= s["stagnation_fraction"]["zernike"]["ml"] <= 1
    # the verdicts count the frames that ran the budget: GS's largest on study.reference_screens = 1 of 2
    assert [s["certificate"]["pyramid"]["gs"][b]["frames"] for b in ("2", "6")] == [2, 1]
    v = s["certificate"]["pyramid"]["raar"]["2"]
    assert v["frames"] >= v["failed"] + v["solved"]
    assert 0 <= v["missed"] <= v["failed"] and 0 <= v["false_flags"] <= v["solved"] and v["flagged"] <= v["frames"]
    table, which = report_table(s)
    assert len(table["rows"]) == 2 * 6 and "No claim is judged" in table["note"]       # 5 solvers, linear
    raar = next(r for r in table["rows"] if r[:2] == ["pyramid", "raar"])
    assert table["header"][2:4] == ["median ε (interior) at 2", "median ε (interior) at 6"] and raar[3] == "—"
    assert which["title"] == "Which solver when"
    assert set(s["noise_over_crb"]["pyramid"]) == {"gs", "gs_qn", "raar", "ml", "certified", "linear"}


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


def test_which_solver_when_is_each_regimes_best(solvers_run):
    """The generated table: per mask five regimes, the recommended solver the least of the regime's measure in
    the summary (recomputed here from the summary's own blocks) at the largest budget every solver ran (2: GS
    alone runs 6), the runner-up the next."""
    from pipeline.figures.solvers import which_solver

    s = json.loads((solvers_run / "summary.json").read_text())
    t = which_solver(s)
    assert t["block"] == "which-solver" and len(t["rows"]) == 2 * 5
    rows = {(r[0], r[1].split(" (")[0]): r for r in t["rows"]}
    med = s["median_error_interior"]["pyramid"]
    small = {n: v["2"]["0.5"] for n, v in med.items()}
    best = min(small, key=small.get)
    assert rows[("pyramid", "small phase")][3] == best and rows[("pyramid", "small phase")][4] == f"{small[best]:.3g}"
    crb, bias = s["noise_over_crb"]["zernike"], s["bias"]["zernike"]
    least = min(b["10000"] for b in bias.values())
    low = {n: r["10000"] for n, r in crb.items() if bias[n]["10000"] <= 2 * least}
    assert rows[("zernike", "low flux")][3] == min(low, key=low.get)
    every = {n: c["2"]["worst"] for n, c in s["certificate"]["pyramid"].items() if c["2"]["missed"] == 0}
    assert rows[("pyramid", "every frame")][3] == (min(every, key=every.get) if every else "—")


def test_report_rewrites_a_pages_generated_block(smoke_copy, tmp_path):
    from pipeline.report.render import build

    root = smoke_copy("solvers").parent
    page = tmp_path / "page.md"
    page.write_text("# Page\n\n<!-- which-solver:begin -->\nold\n<!-- which-solver:end -->\n\nafter\n")
    build(root, docs=page)
    text = page.read_text()
    assert "old" not in text and "| mask | regime | measure | recommended |" in text and text.endswith("after\n")
    bare = tmp_path / "bare.md"
    bare.write_text("# no block\n")
    with pytest.raises(ValueError, match=r"^docs: .* has no generated-table block"):
        build(root, docs=bare)
    assert bare.read_text() == "# no block\n"
