"""The campaign engine end to end on the smoke-scale convergence study (real LocalCluster, real zarr)."""

import json
import shutil
from datetime import datetime

import numpy as np
import pytest
import xarray as xr
import zarr

from pipeline.campaign import engine, store
from tests.campaign.conftest import run_cli, run_counting_writes
from tests.cli_fork import run_cli_forked
from studies import run as run_study

SMOKE = ("study=convergence", "scale=smoke", "progress=false")
DATA_VARS = ("error_gs", "error_gs_wrapped", "error_gs_interior", "error_linear", "error_linear_interior",
             "input_rms", "phase_input", "phase_linear", "phase_gs", "phase_gs_wrapped")


def _arrays(path):
    ds = xr.open_zarr(str(path / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    return {k: ds[k].values for k in DATA_VARS + ("done",)}


@pytest.fixture(scope="module")
def reference_run(smoke_campaign):
    """One uninterrupted smoke run through the CLI, 2 workers: the convergence study of the shared
    ``study=all`` smoke campaign (read only; a test that writes takes a copy)."""
    return smoke_campaign.root / "convergence"


def test_cli_end_to_end_store_contract(reference_run):
    ds = xr.open_zarr(str(reference_run / "data.zarr"), consolidated=store.CONSOLIDATED)
    assert set(ds.dims) == {"D_over_r0", "screen", "iteration", "y", "x"}
    assert list(ds["D_over_r0"].values) == [1.0, 8.0]
    assert list(ds["iteration"].values) == [1, 2, 5, 10, 20]
    assert ds["error_gs"].dims == ("D_over_r0", "screen", "iteration")
    assert ds["error_linear"].dims == ("D_over_r0", "screen")
    assert ds["input_rms"].attrs["units"] == "rad"
    for name in ("error_gs", "error_gs_wrapped", "error_linear"):
        v = ds[name].values
        assert np.all(np.isfinite(v)) and np.all((v >= 0) & (v <= 2)), name
    assert np.all(ds["done"].values == 1)
    attrs = ds.attrs
    for key in ("config", "package_version", "git_describe", "versions", "start_time", "end_time", "config_hash"):
        assert attrs.get(key), key
    versions = json.loads(attrs["versions"])
    assert {"numpy", "scipy", "hcipy", "dask", "xarray", "zarr"} <= set(versions)
    assert "d_over_r0" in attrs["config"]
    summary = json.loads((reference_run / "summary.json").read_text())
    assert set(summary["error_gs"]) == {"1", "8"}
    assert set(summary["error_gs"]["1"]) == {"1", "2", "5", "10", "20"}
    assert set(summary["error_linear"]) == {"1", "8"} and set(summary["iterations_to_plateau"]) == {"1", "8"}
    assert "paper" in summary
    for stem in ("convergence", "convergence_comparison", "convergence_phases"):
        for ext in ("png", "pdf"):
            assert (reference_run / "figures" / f"{stem}.{ext}").stat().st_size > 1000
    assert (reference_run / "config.yaml").exists()


def test_physics_at_smoke_scale(reference_run):
    """Even on the tiny system GS converges at D/r0 = 1 and beats the linear reconstructor."""
    s = json.loads((reference_run / "summary.json").read_text())
    assert s["error_gs"]["1"]["20"] < 0.1
    assert s["error_gs"]["1"]["20"] < s["error_linear"]["1"]
    assert s["error_gs"]["8"]["20"] < s["error_linear"]["8"]


def test_resume_gives_identical_arrays(reference_run, tmp_path, make_cfg):
    out = tmp_path / "resumed"
    cfg = make_cfg(*SMOKE, f"results_dir={out}", f"cache_dir={tmp_path / 'cache'}", "executor.n_workers=1")
    run_study(cfg)
    # Forget half of the cases, as an interrupted run would have left them.
    group = zarr.open_group(str(out / "data.zarr"), mode="r+")
    group["done"][1, :] = 0
    group["error_gs"][1, :, :] = np.nan
    group["error_linear"][1, :] = np.nan
    group["phase_gs"][1] = np.nan
    group.attrs["marker"] = "changed after consolidation"   # the stale .zmetadata does not know it
    computed = run_counting_writes(cfg)
    assert computed and all(r["D_over_r0"] == slice(1, 2) for r in computed), computed
    a, b = _arrays(reference_run), _arrays(out)
    for k in a:  # one worker (here) and two (reference): identical numbers
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # The resumed run consolidated again at its end: plain readers see the store as it is now.
    assert xr.open_zarr(str(out / "data.zarr")).attrs.get("marker") == "changed after consolidation"
    # Each run that computed is recorded, with its batches: the report's wall time is their sum.
    group = zarr.open_group(str(out / "data.zarr"), mode="r")
    runs = json.loads(group.attrs["runs"])
    assert len(runs) == 2 and runs[1]["batches"] == len(computed) and all(r["end"] >= r["start"] for r in runs)
    assert group.attrs["end_time"] == runs[-1]["end"]
    # A rerun with nothing left to compute changes no time (it used to re-stamp end_time).
    assert run_counting_writes(cfg) == []
    attrs = zarr.open_group(str(out / "data.zarr"), mode="r").attrs
    assert json.loads(attrs["runs"]) == runs and attrs["end_time"] == runs[-1]["end"]
    from pipeline.report import provenance
    prov = provenance.read(out)
    spans = [(datetime.fromisoformat(r["end"]) - datetime.fromisoformat(r["start"])).total_seconds() for r in runs]
    assert prov["wall_s"] == pytest.approx(sum(spans)) and prov["interrupted_runs"] == 0


def test_finished_store_opens_plainly_without_warnings(reference_run):
    """Consolidated metadata written as a completed run's last step: ``xr.open_zarr(path)`` as is."""
    import warnings

    assert (reference_run / "data.zarr" / ".zmetadata").exists()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(str(reference_run / "data.zarr"))
        assert int(ds["done"].sum()) == ds["done"].size and ds.attrs["end_time"]


def test_figures_only_recomputes_summary(reference_run, smoke_copy):
    out = smoke_copy("convergence")
    before = (out / "summary.json").read_text()
    (out / "summary.json").unlink()
    shutil.rmtree(out / "figures")
    res = run_cli(*SMOKE, f"results_dir={out}", "figures_only=true")
    assert res.returncode == 0, res.stderr[-2000:]
    assert (out / "summary.json").read_text() == before
    assert {p.name for p in (out / "figures").iterdir()} == {p.name for p in (reference_run / "figures").iterdir()}


def test_figures_only_without_store_fails_in_one_line(tmp_path):
    res = run_cli_forked(*SMOKE, f"results_dir={tmp_path / 'nothing'}", "figures_only=true")
    assert res.returncode != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "figures_only" in lines[0] and "data.zarr" in lines[0], res.stderr


@pytest.mark.parametrize("override, needle", [("study=nonesuch", "nonesuch"), ("study.nonesuch=1", "nonesuch"),
                                              ("study.n_screens=many", "n_screens"), ("system.dtype=float16", "dtype")])
def test_bad_config_fails_before_work(tmp_path, override, needle):
    out = tmp_path / "bad"
    res = run_cli_forked(*SMOKE, f"results_dir={out}", override)
    assert res.returncode != 0
    assert needle in res.stderr
    assert not (out / "data.zarr").exists()


def test_store_of_another_config_is_refused(smoke_copy, make_cfg):
    out = smoke_copy("convergence")
    cfg = make_cfg(*SMOKE, f"results_dir={out}", "seed=12345")
    with pytest.raises(engine.CampaignError, match="different configuration"):
        run_study(cfg)


def test_case_seeds_do_not_depend_on_batching():
    coords = {"a": np.arange(3), "b": np.arange(5)}
    whole = engine.case_seeds(7, "convergence", {"a": slice(0, 3), "b": slice(0, 5)}, ("a", "b"), coords)
    part = engine.case_seeds(7, "convergence", {"a": slice(2, 3), "b": slice(3, 5)}, ("a", "b"), coords)
    draw = lambda s: np.random.default_rng(s).integers(1 << 30)  # noqa: E731
    assert [draw(s) for s in part.ravel()] == [draw(s) for s in whole[2:3, 3:5].ravel()]
    assert len({draw(s) for s in whole.ravel()}) == whole.size


def test_a_shared_draw_is_shared_along_the_other_dims_only_and_does_not_depend_on_batching():
    from pipeline.campaign.study import Study

    study = Study(name="toy", schema=None, coords=None, case_dims=("a", "b"), batch_dim="b", variables=None,
                  setup=None, compute=None, summary=None, figures=None, draws={"screen": ("a",), "all": ()})
    coords = {"a": np.arange(3), "b": np.arange(4)}
    draw = np.vectorize(lambda s: int(np.random.default_rng(s).integers(1 << 30)))
    whole = engine.batch_seeds(study, 7, "toy", {"a": slice(0, 3), "b": slice(0, 4)}, ("a", "b"), coords)
    part = engine.batch_seeds(study, 7, "toy", {"a": slice(1, 3), "b": slice(2, 3)}, ("a", "b"), coords)
    screen, every, case = draw(whole.shared["screen"]), draw(whole.shared["all"]), draw(whole.case)
    assert np.all(screen == screen[:, :1]) and len(set(screen[:, 0])) == 3     # one per a, the same for every b
    assert len(set(every.ravel())) == 1
    assert len(set(case.ravel())) == case.size
    assert not set(screen.ravel()) & set(case.ravel()) and every[0, 0] not in set(screen.ravel())
    np.testing.assert_array_equal(draw(part.shared["screen"]), screen[1:3, 2:3])
    np.testing.assert_array_equal(draw(part[...]), case[1:3, 2:3])


def test_a_draw_along_no_case_dimension_is_refused_before_anything_is_written(make_cfg, tmp_path):
    from dataclasses import replace

    from studies import REGISTRY

    study = replace(REGISTRY["convergence"], draws={"screen": ("controller",)})
    cfg = make_cfg(*SMOKE, f"results_dir={tmp_path / 'r'}")
    with pytest.raises(engine.CampaignError, match=r"draw 'screen' is shared along \['controller'\]"):
        engine.run(cfg, study)
    assert not (tmp_path / "r").exists()


def test_batches_cover_cases_once():
    coords = {"a": np.arange(2), "b": np.arange(5)}
    regions = engine.batches(coords, ("a", "b"), "b", 2)
    hit = np.zeros((2, 5), int)
    for r in regions:
        hit[r["a"], r["b"]] += 1
    assert np.all(hit == 1) and len(regions) == 6


@pytest.mark.slow
def test_study_all_runs_every_study_on_one_cluster(smoke_campaign, smoke_copy):
    """``study=all`` (the shared smoke campaign): one folder per study, each store complete, on one shared
    LocalCluster; then ``figures_only`` redraws them all without starting a cluster."""
    from studies import REGISTRY

    root = smoke_campaign.root
    assert smoke_campaign.stdout.count("study ") >= len(REGISTRY)
    for name in REGISTRY:
        attrs = store.read_attrs(root / name / "data.zarr")
        assert attrs["study"] == name and attrs.get("end_time"), name
        assert (root / name / "summary.json").exists(), name
    # The workers were shared: each study's peak-RSS record names the same two worker processes.
    workers = {name: tuple(json.loads(store.read_attrs(root / name / "data.zarr")["peak_rss_mib"])["workers"])
               for name in REGISTRY}
    assert len(set(workers.values())) == 1 and len(next(iter(workers.values()))) == 2, workers
    # ... and it ends with the report: one section per study, each study's figures in it.
    report = (root / "report.html").read_text(encoding="utf-8")
    for name in REGISTRY:
        assert f'<h2 id="{name}">' in report, name
        for fig in (root / name / "figures").glob("*.png"):
            assert fig.name in report, fig
    assert (root / "report.md").exists()
    copy = smoke_copy()
    for name in REGISTRY:
        shutil.rmtree(copy / name / "figures")
    (copy / "report.html").unlink()
    again = run_cli("study=all", "scale=smoke", "progress=false", f"results_dir={copy}", "figures_only=true")
    assert again.returncode == 0, again.stderr[-2000:]
    for name in REGISTRY:
        drawn = {p.name for p in (copy / name / "figures").iterdir()}
        assert drawn == {p.name for p in (root / name / "figures").iterdir()}, name
    assert (copy / "report.html").exists()


def test_progress_bar_on_a_terminal_and_log_records_elsewhere(monkeypatch, caplog):
    """A terminal gets tqdm's bar with its remaining-time estimate; a log gets a record at most every
    ``interval`` seconds plus the last one, each with an ETA."""
    import io
    import logging

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    monkeypatch.setattr("sys.stderr", tty)
    bar = engine._Progress(4, True, "fgs")
    for _ in range(4):
        bar.step()
    bar.close()
    text = tty.getvalue()
    assert "fgs" in text and "4/4" in text and "<00:00" in text, text   # tqdm's [elapsed<remaining]

    monkeypatch.setattr("sys.stderr", io.StringIO())
    clock = iter(np.arange(0.0, 100.0, 10.0))   # 10 s per batch
    monkeypatch.setattr(engine.time, "perf_counter", lambda: float(next(clock)))
    with caplog.at_level(logging.INFO, logger=engine.log.name):
        bar = engine._Progress(6, True, "fgs", interval=30.0)
        for _ in range(6):
            bar.step()
    records = [r.getMessage() for r in caplog.records if "batches" in r.getMessage()]
    assert records == ["fgs: 3/6 batches (50%), 30 s elapsed, ETA 30 s",
                       "fgs: 6/6 batches (100%), 60 s elapsed, ETA 0 s"], records
    assert not engine._Progress(3, False, "fgs").bar
