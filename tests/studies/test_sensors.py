"""Sensors study at smoke scale: the dataset and summary contracts, the report's section, the other studies' masks."""

import json

import numpy as np
import pytest
import xarray as xr

from pipeline.campaign import store
from pipeline.figures.common import threshold_range
from pipeline.figures.sensors import report_table
from pipeline.summaries.sensors import _mean_by_level


@pytest.fixture(scope="module")
def sensors_run(smoke_campaign):
    """The sensors study of the shared smoke campaign (read only)."""
    return smoke_campaign.root / "sensors"


def test_dataset_contract(sensors_run):
    ds = xr.open_zarr(str(sensors_run / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    assert ds["error"].dims == ("mask", "reconstructor", "amplitude", "screen")
    assert ds["measured_z19"].dims == ("mask", "reconstructor", "amplitude")
    assert ds["noise_variance"].dims == ("mask", "reconstructor", "photons")
    assert list(ds["mask"].values) == ["pyramid", "pyramid3", "zernike"]
    assert list(ds["reconstructor"].values) == ["linear", "analytic", "gs", "gs_unwrap"]
    for var in ("error", "error_interior", "measured_z19", "noise_variance"):
        v = ds[var]
        # the analytic reconstructor is the ZWFS's only: NaN for the pyramids, finite for the ZWFS
        assert np.all(np.isnan(v.sel(mask=["pyramid", "pyramid3"], reconstructor="analytic").values)), var
        assert np.all(np.isfinite(v.sel(mask="zernike").values)), var
        assert np.all(np.isfinite(v.sel(reconstructor=["linear", "gs", "gs_unwrap"]).values)), var
    low, high = ds["noise_variance"].sel(photons=1e4).values, ds["noise_variance"].sel(photons=1e6).values
    assert np.all((low > 30 * high) | np.isnan(low))          # variance ~ 1 / photons: 100x in theory
    # The Cramér-Rao bound (float32 in the store): 1 / photons, and the linear reconstructor (unbiased at the flat
    # wavefront) near it on every mask (1.2-1.3x measured; the smoke run's 3 draws spread the ratio by ~15 %).
    assert ds["crb"].dims == ("mask", "photons") and ds["noise_over_crb"].dims == ds["noise_variance"].dims
    np.testing.assert_allclose(ds["crb"].sel(photons=1e4), 100 * ds["crb"].sel(photons=1e6), rtol=1e-6)
    lin = ds["noise_over_crb"].sel(reconstructor="linear").values
    assert np.all(lin > 0.6) and np.all(lin < 2.5), lin
    # Z19 at 0.5 rad: every reconstructor of every mask measures it with the right sign, within 40 %
    z = ds["measured_z19"].sel(amplitude=0.5)
    assert np.all((np.abs(z - 0.5) < 0.2) | np.isnan(z)), z.values


def test_summary_and_report_table(sensors_run):
    s = json.loads((sensors_run / "summary.json").read_text())
    for key in ("range", "range_interior", "gs_gain", "z19_linear_range", "noise_variance"):
        assert set(s[key]) == {"pyramid", "pyramid3", "zernike"}, key
    assert "analytic" not in s["range"]["pyramid"] and "analytic" in s["range"]["zernike"]
    assert set(s["noise_variance"]["zernike"]["gs"]) == {"10000", "1e+06"}
    assert set(s["noise_over_crb"]["zernike"]) == {"linear", "analytic", "gs", "gs_unwrap"}
    assert s["paper"]["pyramid_range_ratio_gs25_vs_linear"] == 3
    ds = xr.open_zarr(str(sensors_run / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    levels, mean = _mean_by_level(ds["error"].sel(mask="zernike", reconstructor="gs_unwrap"))
    assert list(levels) == [0.5, 1.0]                        # |amplitude|, both signs of 1.0 pooled
    assert s["range"]["zernike"]["gs_unwrap"] == threshold_range(levels, mean, 0.10)
    table = report_table(s)
    assert len(table["rows"]) == 3 + 3 + 4 and "No verdicts" in table["note"]


def test_report_has_a_beyond_the_paper_section_without_verdicts(smoke_copy):
    from pipeline.report.render import build

    html, md = build(smoke_copy("sensors").parent)      # a results folder with this study alone
    text = md.read_text()
    assert "## sensors — beyond the paper" in text
    assert "Beyond the paper: GS across the Fourier-filtering family" in text and "No verdicts" in text
    section = text.split("## sensors — beyond the paper")[1].split("\n## ")[0]
    assert "| zernike | analytic |" in section and "✘" not in section and "✔" not in section


def test_figures_only_rebuilds_the_same_summary(redraw):
    out = redraw("sensors")
    assert {p.name for p in (out / "figures").glob("*.png")} >= {
        "sensors_range.png", "sensors_error.png", "sensors_z19.png"}


def test_other_studies_take_each_mask_with_its_reconstructors(make_cfg):
    from studies import dynamic_range, linearity, photon_noise

    for study in (linearity, dynamic_range, photon_noise):
        names = list(study.coords(make_cfg(f"study={study.STUDY.name}", "scale=smoke"))["reconstructor"])
        assert "analytic" not in names and "modulated" in names        # the paper's set, unchanged
        z = list(study.coords(make_cfg(f"study={study.STUDY.name}", "scale=smoke",
                                       "system.mask.kind=zernike"))["reconstructor"])
        assert "analytic" in z and "modulated" not in z
        p3 = list(study.coords(make_cfg(f"study={study.STUDY.name}", "scale=smoke",
                                        "system.mask.kind=pyramid3"))["reconstructor"])
        assert p3 == names


def test_a_multirun_over_masks_is_collected(tmp_path):
    """``-m system.mask.kind=pyramid,zernike`` on linearity: two jobs, each with its mask's reconstructors,
    collected into one sweep whose reconstructor axis is their union (NaN where a mask has none)."""
    from tests.campaign.conftest import run_cli

    res = run_cli("-m", "study=linearity", "scale=smoke", "system.mask.kind=pyramid,zernike", "progress=false",
                  f"results_dir={tmp_path}", timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    res = run_cli("collect", f"results_dir={tmp_path / 'multirun'}")
    assert res.returncode == 0, res.stderr[-2000:]
    ds = xr.open_zarr(str(tmp_path / "multirun" / "sweep.zarr"), consolidated=True).load()
    assert list(ds["system.mask.kind"].values) == ["pyramid", "zernike"]
    m = ds["measured"]
    assert set(ds["reconstructor"].values) == {"linear", "modulated", "analytic", "gs", "gs_unwrap"}
    assert np.all(np.isnan(m.sel({"system.mask.kind": "zernike", "reconstructor": "modulated"})))
    assert np.all(np.isnan(m.sel({"system.mask.kind": "pyramid", "reconstructor": "analytic"})))
    assert np.all(np.isfinite(m.sel({"system.mask.kind": "zernike", "reconstructor": "analytic"})))
    # the two masks' measurements differ: each job ran its own sensor
    lin = m.sel(reconstructor="linear")
    assert not np.allclose(lin.sel({"system.mask.kind": "pyramid"}), lin.sel({"system.mask.kind": "zernike"}))
