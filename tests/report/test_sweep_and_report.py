"""Sweeps through Hydra's -m collected into one dataset, and the report built from stored results.

One 2 x 2 smoke sweep of the f-GS study (seed x system.unwrap, real LocalClusters and zarr stores) serves
every test here: collecting it, reporting it, and reporting one of its jobs as a study folder.
"""

import json
import shutil
from html.parser import HTMLParser

import numpy as np
import pytest
import xarray as xr

from pipeline.report import render
from pipeline.report.sweep import CollectError, collect
from tests.campaign.conftest import run_cli


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    res = run_cli("-m", "study=fgs", "scale=smoke", "seed=0,1", "system.unwrap=wls,none", f"results_dir={out}",
                  "progress=false", timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return out / "multirun"


def test_collect_a_two_by_two_sweep(sweep):
    res = run_cli("collect", f"results_dir={sweep}")
    assert res.returncode == 0, res.stderr[-2000:]
    ds = xr.open_zarr(str(sweep / "sweep.zarr"))   # plain: consolidated, no warning needed
    assert json.loads(ds.attrs["swept_keys"]) == ["seed", "system.unwrap"]
    assert ds["seed"].values.tolist() == [0, 1]
    assert sorted(ds["system.unwrap"].values.tolist()) == ["none", "wls"]
    assert ds["error"].dims[:2] == ("seed", "system.unwrap")
    assert ds.attrs["study"] == "fgs" and ds.attrs["n_jobs"] == 4
    jobs = sorted(p.parent for p in sweep.glob("*/data.zarr"))
    assert len(jobs) == 4
    for job in jobs:
        own = xr.open_zarr(str(job / "data.zarr"), consolidated=False)
        cfg = own.attrs["config"]
        seed = int(next(ln.split(":")[1] for ln in cfg.splitlines() if ln.startswith("seed:")))
        unwrap = next(ln.split(":")[1].strip() for ln in cfg.splitlines() if ln.strip().startswith("unwrap:"))
        point = ds.sel({"seed": seed, "system.unwrap": unwrap})
        np.testing.assert_array_equal(point["error"].values, own["error"].values)
        assert str(point["job_dir"].values) == job.name
        assert str(point["job_config_hash"].values) == own.attrs["config_hash"]
        assert json.loads(str(point["job_summary"].values)) == json.loads((job / "summary.json").read_text())
        assert float(point["job_wall_s"].values) > 0
    # The swept values change the numbers: unwrapping or not is not the same reconstruction.
    a = ds["error"].sel({"system.unwrap": "wls"}).values
    b = ds["error"].sel({"system.unwrap": "none"}).values
    assert not np.allclose(a, b)


def test_collect_refuses_an_incomplete_grid_in_one_line(sweep, tmp_path):
    part = tmp_path / "multirun"
    shutil.copytree(sweep, part, ignore=shutil.ignore_patterns("sweep.zarr*", "report.*"))
    victim = sorted(p.parent for p in part.glob("*/data.zarr"))[0]
    shutil.rmtree(victim)
    res = run_cli("collect", f"results_dir={part}")
    assert res.returncode != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "not a full grid" in lines[0], res.stderr
    assert not (part / "sweep.zarr").exists()
    with pytest.raises(CollectError, match="no job stores"):
        collect(tmp_path)


class _Refs(HTMLParser):
    """Every URL-bearing attribute, and whether the document closed its body."""

    def __init__(self):
        super().__init__()
        self.refs, self.tags, self.text = [], [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("src", "href", "data", "action", "poster", "srcset") or (k == "style" and "url(" in (v or "")):
                self.refs.append((tag, k, v or ""))

    def handle_data(self, data):
        self.text.append(data)


def _parse(path):
    p = _Refs()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def test_report_of_a_study_folder_is_one_self_contained_file(sweep, tmp_path):
    job = sorted(p.parent for p in sweep.glob("*/data.zarr"))[0]
    folder = tmp_path / "fgs"
    shutil.copytree(job, folder)
    res = run_cli("report", f"results_dir={tmp_path}")
    assert res.returncode == 0, res.stderr[-2000:]
    html_path, md_path = tmp_path / "report.html", tmp_path / "report.md"
    parsed = _parse(html_path)
    assert {"html", "body", "table", "img"} <= set(parsed.tags)
    assert "link" not in parsed.tags and "script" not in parsed.tags
    assert parsed.refs and all(v.startswith("data:image/png;base64,") for _, _, v in parsed.refs), parsed.refs
    text = html_path.read_text(encoding="utf-8")
    figures = sorted(f.name for f in (folder / "figures").iterdir())
    assert figures
    for name in figures:      # every figure file of the study appears (PNG embedded, PDF named beside it)
        assert name in text, name
    assert sum(1 for _, _, v in parsed.refs if v.startswith("data:image/png")) == sum(
        1 for n in figures if n.endswith(".png"))
    # provenance from the store
    own = xr.open_zarr(str(folder / "data.zarr"))
    for needle in (own.attrs["config_hash"], own.attrs["git_describe"], "reduced statistics", "n_screens"):
        assert needle in text, needle
    md = md_path.read_text(encoding="utf-8")
    assert "| fgs |" in md and all(f"figures/{n}" in md for n in figures if n.endswith(".png"))
    # the verdict follows the summary: break the claim and the report says so
    summary = json.loads((folder / "summary.json").read_text())
    for ratio, verdict in ((3.0, "✔"), (0.5, "✘")):
        summary["first_iteration_ratio"]["32"] = ratio
        (folder / "summary.json").write_text(json.dumps(summary))
        render.build(tmp_path)
        row = next(ln for ln in md_path.read_text(encoding="utf-8").splitlines()
                   if ln.startswith("| fgs | after 1 iteration"))
        assert row.rstrip().endswith(f"| {verdict} |"), row
    # studies absent from the folder are listed as not run
    assert "| convergence | D/r0 = 1 plateaus" in md and "— not run" in md


def test_report_shows_a_collected_sweep_as_one_section(sweep):
    assert run_cli("collect", f"results_dir={sweep}").returncode == 0
    res = run_cli("report", f"results_dir={sweep}")
    assert res.returncode == 0, res.stderr[-2000:]
    md = (sweep / "report.md").read_text(encoding="utf-8")
    assert md.count("### sweep of fgs: seed, system.unwrap") == 1
    rows = [ln for ln in md.splitlines() if ln.startswith(("| 0 |", "| 1 |"))]
    assert len(rows) == 4 and {r.split("|")[2].strip() for r in rows} == {"wls", "none"}


def test_readme_block_is_generated(sweep, tmp_path):
    job = sorted(p.parent for p in sweep.glob("*/data.zarr"))[0]
    shutil.copytree(job, tmp_path / "res" / "fgs")
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{render.README_BEGIN}\nhand-kept numbers\n{render.README_END}\nafter\n")
    res = run_cli("report", f"results_dir={tmp_path / 'res'}", f"readme={readme}")
    assert res.returncode == 0, res.stderr[-2000:]
    text = readme.read_text()
    assert "hand-kept numbers" not in text and text.startswith("# x\n\nbefore\n") and text.endswith("after\n")
    assert "| fgs | after 1 iteration" in text


@pytest.mark.parametrize("args, needle", [(("report", "results_dir=/nonexistent/x"), "results_dir"),
                                          (("report", "colour=red"), "colour"),
                                          (("collect",), "results_dir")])
def test_report_and_collect_bad_input_in_one_line(args, needle, tmp_path):
    res = run_cli(*args)
    assert res.returncode != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], res.stderr


def test_an_unreadable_sweep_is_named_in_the_report_not_fatal(tmp_path):
    bad = tmp_path / "x" / "multirun" / "sweep.zarr"
    bad.mkdir(parents=True)
    (bad / ".zattrs").write_text("{")
    render.build(tmp_path)
    md = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert f"{bad}: cannot be read" in md
    with pytest.raises(ValueError, match="holds no study results"):
        render.build(tmp_path / "x" / "multirun" / "sweep.zarr")


def test_publish_copies_the_markdown_and_the_figures_it_shows(sweep, tmp_path):
    """``report ... publish=DIR``: DIR holds report.md and exactly the PNG figures it links to (no store, no PDF,
    no HTML), at the same relative paths, so every link resolves; a second publish replaces the first whole; a
    missing figure is refused in one line and leaves DIR as it was."""
    import re

    job = sorted(p.parent for p in sweep.glob("*/data.zarr"))[0]
    shutil.copytree(job, tmp_path / "res" / "fgs")
    dest = tmp_path / "docs" / "reproduction"
    res = run_cli("report", f"results_dir={tmp_path / 'res'}", f"publish={dest}")
    assert res.returncode == 0, res.stderr[-2000:]
    md = (dest / "report.md").read_text(encoding="utf-8")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert links and all((dest / link).is_file() for link in links)
    published = {str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file()}
    assert published == {"report.md", *links}
    assert all(p.endswith(".png") for p in published - {"report.md"})
    (dest / "stale.txt").write_text("x")
    (dest / "notes.md").write_text("written by hand")
    assert run_cli("report", f"results_dir={tmp_path / 'res'}", f"publish={dest}").returncode == 0
    assert not (dest / "stale.txt").exists()
    assert (dest / "notes.md").read_text() == "written by hand"     # the one hand-written page is kept
    md = (dest / "report.md").read_text(encoding="utf-8")
    assert "[notes.md](notes.md)" in md and "[notes.md]" not in (tmp_path / "res" / "report.md").read_text()
    # what a reader of the published page sees: no absolute path of this machine, no PDF it does not hold,
    # no Python reprs, no "None"
    assert str(tmp_path) not in md and ".pdf" not in md.replace("a PDF of it", "")
    assert "{'" not in md and "None" not in md
    (tmp_path / "res" / links[0]).unlink()
    with pytest.raises(ValueError, match="^publish: figure"):
        render.publish(tmp_path / "res", dest)
    assert (dest / links[0]).is_file()          # the published copy is untouched


def test_compare_shows_each_verdict_beside_the_other_folders(sweep, tmp_path):
    """``compare=DIR``: one row per claim judged in either folder, the verdict here and in DIR; a claim DIR
    cannot judge counts as changed; compared with a copy of itself, nothing changed."""
    jobs = sorted(p.parent for p in sweep.glob("*/data.zarr"))
    shutil.copytree(jobs[0], tmp_path / "res" / "fgs")
    shutil.copytree(jobs[0], tmp_path / "same" / "fgs")
    shutil.copytree(jobs[0], tmp_path / "other" / "fgs")
    (tmp_path / "other" / "fgs" / "summary.json").write_text("{}")      # nothing there to judge
    n_claims = len(render._claims("fgs"))
    render.build(tmp_path / "res", compare=tmp_path / "same")
    md = (tmp_path / "res" / "report.md").read_text(encoding="utf-8")
    assert f"0 of {n_claims} verdicts differ" in md
    render.build(tmp_path / "res", compare=tmp_path / "other")
    md = (tmp_path / "res" / "report.md").read_text(encoding="utf-8")
    assert f"{n_claims} of {n_claims} verdicts differ" in md
    with pytest.raises(ValueError, match="^compare: .* is not a folder"):
        render.build(tmp_path / "res", compare=tmp_path / "nowhere")


def test_a_smoke_report_says_its_verdicts_are_indicative_and_defines_its_terms(smoke_campaign):
    md = (smoke_campaign.root / "report.md").read_text(encoding="utf-8")
    assert "Indicative only: these verdicts come from a run at smoke scale on the tiny system (" in md
    assert "A *plateau* is the first recorded iteration" in md and "a *range* is the largest amplitude" in md
    assert str(smoke_campaign.root) not in md and "{'" not in md
    html = (smoke_campaign.root / "report.html").read_text(encoding="utf-8")
    assert "Indicative only" in html and str(smoke_campaign.root) not in html
