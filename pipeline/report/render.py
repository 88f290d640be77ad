"""``report.html`` (one self-contained file) and ``report.md`` from a results folder.

The report reads only what runs stored: each study folder's
``summary.json``, ``data.zarr`` attrs, ``config.yaml`` and ``figures/``, and
each collected ``sweep.zarr``. Verdicts come from
:mod:`pipeline.claims`; figures are embedded in the HTML as base64
PNG (no network, no file beside it needed); ``report.md`` links them by
relative path.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import os
import re
import shutil
from collections import Counter
from pathlib import Path

from pipeline.campaign import store
from pipeline import claims as C
from pipeline.report import provenance
from pipeline.report.experiments import EXPERIMENTS, value
from pipeline.report.sweep import SWEEP, job_points, open_sweep

from studies import REGISTRY

#: The report's order of studies: the registry's (``study=all``'s).
STUDY_ORDER = list(REGISTRY)
README_BEGIN, README_END = "<!-- claims:begin -->", "<!-- claims:end -->"
CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.4}
table{border-collapse:collapse;margin:0.8em 0;font-size:0.92em}
th,td{border:1px solid #ccc;padding:0.3em 0.6em;text-align:left;vertical-align:top}
th{background:#f3f3f3}
td.v{font-size:1.2em;text-align:center}
.v-ok{color:#1a7f37}.v-near{color:#9a6700}.v-no{color:#cf222e}.v-none{color:#777}
figure{display:inline-block;margin:0.5em;max-width:48%;vertical-align:top}
figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:0.85em;color:#555}
code{background:#f6f8fa;padding:0 0.2em}
dl.prov{display:grid;grid-template-columns:max-content auto;gap:0.1em 1em;font-size:0.9em}
dl.prov dt{font-weight:600}
"""
_VCLASS = {C.REPRODUCED: "v-ok", C.WITHIN: "v-near", C.NOT_REPRODUCED: "v-no", C.NOT_RUN: "v-none"}


def discover(root: Path) -> tuple[dict, list]:
    """Study folders ``{study: folder}`` and collected sweeps ``[path]`` under ``root``.

    A study folder holds ``summary.json`` and ``config.yaml`` (its study is the
    config's ``study.name``); folders inside a multirun are the sweep's jobs,
    shown through their ``sweep.zarr``, not as studies.
    """
    from omegaconf import OmegaConf

    studies, sweeps = {}, []
    for summary in sorted(root.rglob("summary.json")):
        folder = summary.parent
        if "multirun" in folder.relative_to(root).parts or "multirun" in root.parts:
            continue
        cfg = folder / "config.yaml"
        try:
            name = OmegaConf.load(cfg).study.name if cfg.exists() else folder.name
        except Exception:   # noqa: BLE001 -- a broken config: name it by its folder
            name = folder.name
        studies.setdefault(str(name), folder)
    for s in sorted(root.rglob(SWEEP)):
        if s.is_dir() and not s.name.endswith(".tmp"):
            sweeps.append(s)
    return dict(sorted(studies.items(), key=lambda kv: (STUDY_ORDER.index(kv[0]) if kv[0] in STUDY_ORDER
                                                          else len(STUDY_ORDER), kv[0]))), sweeps


def _table(study: str, summary: dict | None) -> list | None:
    """A study's own tables of numbers (``Study.report``: one table or a list) for a study beyond the paper;
    None if it has none."""
    make = REGISTRY[study].report if study in REGISTRY else None
    if make is None or summary is None:
        return None
    try:
        made = make(summary)
    except (KeyError, TypeError, ValueError) as exc:   # an older summary: say so, do not fail the report
        return [{"title": "numbers", "note": f"the summary cannot be tabulated ({type(exc).__name__}: {exc})",
                 "header": [], "rows": []}]
    return [made] if isinstance(made, dict) else list(made)


def _beyond_the_paper(study: str) -> bool:
    """A study with numbers of its own (``Study.report``) and no paper claim to judge."""
    s = REGISTRY.get(study)
    return s is not None and s.report is not None and not s.claims


def _heading(study: str) -> str:
    """A study's section title: its name, marked when it goes beyond the paper."""
    return f"{study} — beyond the paper" if _beyond_the_paper(study) else study


def _claims(study: str) -> tuple:
    """The paper's claims that study ``study`` declares (none for a study this version does not know)."""
    return REGISTRY[study].claims if study in REGISTRY else ()


def _load_summary(folder: Path | None) -> tuple[dict | None, str | None]:
    if folder is None:
        return None, None
    try:
        return json.loads((folder / "summary.json").read_text()), None
    except (OSError, ValueError) as exc:
        return None, f"{folder / 'summary.json'}: {exc}"


def _figures(folder: Path) -> list[tuple[str, list[Path]]]:
    """``[(stem, [files])]`` of a study's figures folder, PNG first."""
    figdir = folder / "figures"
    if not figdir.is_dir():
        return []
    stems: dict[str, list[Path]] = {}
    for f in sorted(figdir.iterdir()):
        if f.is_file():
            stems.setdefault(f.stem, []).append(f)
    return [(s, sorted(fs, key=lambda f: (f.suffix != ".png", f.suffix))) for s, fs in sorted(stems.items())]


def _fmt_wall(s) -> str:
    return "not recorded" if s is None else f"{s:.0f} s ({s / 60:.1f} min)"


def _runs_note(prov: dict) -> str:
    """How the wall time was made up: the runs that computed into the store (a resumed store has several)."""
    runs = prov.get("runs") or []
    if not runs:
        return " (start to end)"
    codes = sorted({r.get("git_describe", "?") for r in runs})
    note = f" over {len(runs)} run{'s' if len(runs) > 1 else ''} (code {', '.join(codes)})"
    if prov.get("interrupted_runs"):
        note += f"; {prov['interrupted_runs']} interrupted, its time not counted"
    return note


def _prov_items(prov: dict, reductions: list[str]) -> list[tuple[str, str]]:
    if "error" in prov:
        return [("store", prov["error"])]
    m = prov.get("machine") or {}
    versions = ", ".join(f"{k} {v}" for k, v in (prov.get("versions") or {}).items())
    plan = prov.get("fft_plan") or {}
    items = [
        ("git describe", prov["git_describe"]), ("config hash", prov["config_hash"]),
        ("package", f"gs-npwfs {prov['package_version']}, Python {prov['python']}"),
        ("versions", versions or "not recorded"),
        ("machine", ", ".join(f"{k} {v}" for k, v in m.items()) if m else "not recorded"),
        ("started / ended", f"{prov['start_time']} / {prov['end_time']}"),
        ("wall time", _fmt_wall(prov["wall_s"]) + _runs_note(prov)),
        ("scale", str(prov["scale"])),
        ("cases", f"{prov['cases_done']} of {prov['cases_total']} computed"),
        ("FFT", f"{prov['fft_backend'] or 'n/a'}" + (f"; plan {', '.join(f'{n}: {b}' for n, b in plan.items())}"
                                                     if plan else "")),
        ("reduced statistics", "; ".join(reductions) if reductions else "none: the paper's scale"),
    ]
    if prov.get("peak_rss_mib"):
        items.append(("peak RSS (MiB)", _rss(prov["peak_rss_mib"])))
    return items


def _rss(peak: dict) -> str:
    """``driver 1812, workers 1420 and 1420`` from the store's {process: MiB or {worker address: MiB}}."""
    parts = []
    for k, v in peak.items():
        if isinstance(v, dict):
            values = sorted(float(x) for x in v.values())
            parts.append(f"{k} " + (" and ".join(f"{x:.0f}" for x in values) if len(values) <= 2 else
                                    f"{values[0]:.0f} to {values[-1]:.0f} ({len(values)} workers)"))
        else:
            parts.append(f"{k} {float(v):.0f}")
    return ", ".join(parts)


def display_path(path: Path) -> str:
    """``path`` as a reader of the report can use it: relative to the working folder when inside it, else its
    last two parts (never the absolute path of the machine that wrote the report)."""
    p = Path(path).resolve()
    try:
        return p.relative_to(Path.cwd().resolve()).as_posix() or "."
    except ValueError:
        return Path(*p.parts[-2:]).as_posix()


def _indicative(doc) -> str | None:
    """Why the verdicts are indicative only: a smoke-scale run, or one on the tiny system (None: neither)."""
    smoke = tiny = False
    for name, folder, *_ in doc.sections:
        cfg = provenance.config(folder) if folder else {}
        smoke |= (cfg.get("scale") or {}).get("name") == "smoke"
        tiny |= (cfg.get("system") or {}).get("name") == "tiny"
    if not (smoke or tiny):
        return None
    run = " ".join(w for w, on in (("at smoke scale", smoke), ("on the tiny system", tiny)) if on)
    return f"Indicative only: these verdicts come from a run {run} (seconds of statistics), not the paper's."


def _terms() -> str:
    """The two words the claims use, defined by the summaries that compute them."""
    from pipeline.summaries.convergence import PLATEAU_FACTOR
    from pipeline.summaries.dynamic_range import THRESHOLD

    return (f"A *plateau* is the first recorded iteration whose median error is within {PLATEAU_FACTOR}× of the "
            f"last recorded one; a *range* is the largest amplitude (rad rms) up to which the mean error over "
            f"screens stays ≤ {THRESHOLD}.")


def _comparison(rows: list, other: Path) -> dict:
    """The claims' verdicts here beside those of the results folder ``other`` (e.g. paper scale vs quick).

    A :func:`table_md` table: one row per claim judged in either folder, its verdict and value here and
    there ("— not run" where a folder has no such study), and whether the verdict changed.
    """
    other = Path(other)
    if not other.is_dir():
        raise ValueError(f"compare: {other} is not a folder")
    studies, _ = discover(other)
    if not studies:
        raise ValueError(f"compare: {other} holds no study results (summary.json)")
    there = {}
    for name, folder in studies.items():
        summary, _err = _load_summary(folder)
        there.update({(r.study, r.claim): r for r in C.judge(_claims(name), summary)})
    out = []
    for r in rows:
        o = there.get((r.study, r.claim))
        o_verdict, o_ours = (o.verdict, o.ours) if o is not None else ("—", "not run")
        if r.verdict == o_verdict == "—":
            continue   # judged in neither folder
        changed = "" if o_verdict == r.verdict else f"{o_verdict} → {r.verdict}"
        out.append([r.study, r.claim, f"{r.verdict} {r.ours}", f"{o_verdict} {o_ours}", changed])
    n = sum(1 for row in out if row[4])
    return {"title": f"Verdicts here and in {other}",
            "note": f"{n} of {len(out)} verdicts differ between this results folder and `{other}` "
                    "(its summaries judged by the same claims).",
            "header": ["study", "claim", "here", f"in {other.name if other.name not in ('', '.') else other}",
                       "changed (there → here)"],
            "rows": out}


class _Doc:
    """The report built once, written as HTML and Markdown."""

    def __init__(self, root: Path, compare: Path | None = None):
        self.root = root
        self.studies, self.sweeps = discover(root)
        self.rows: list[C.Row] = []
        self.sections = []   # (study, folder, rows, prov items, figures, error)
        self.tables = {}     # study -> its Study.report tables (studies beyond the paper)
        # A folder of sweeps only (a multirun) lists no study sections; otherwise every study appears,
        # "not run" where its folder is missing.
        names = STUDY_ORDER + [s for s in self.studies if s not in STUDY_ORDER] if self.studies else []
        for name in names:
            folder = self.studies.get(name)
            summary, err = _load_summary(folder)
            rows = C.judge(_claims(name), summary)
            self.rows += rows
            table = _table(name, summary)
            if table is not None:
                self.tables[name] = table
            items = _prov_items(provenance.read(folder), provenance.reductions(folder, name)) if folder else []
            self.sections.append((name, folder, rows, items, _figures(folder) if folder else [], err))
        self.sweep_sections, self.sweep_errors = [], []
        for p in self.sweeps:
            try:
                self.sweep_sections.append(self._sweep(p))
            except Exception as exc:   # noqa: BLE001 -- one unreadable sweep is reported, not fatal
                self.sweep_errors.append(f"{p}: cannot be read ({type(exc).__name__}: {str(exc)[:200]})")
        self.comparison = _comparison(self.rows, compare) if compare is not None else None

    def _sweep(self, path: Path) -> dict:
        ds = open_sweep(path)
        study = ds.attrs.get("study", "?")
        swept = json.loads(ds.attrs.get("swept_keys", "[]"))
        exp = EXPERIMENTS.get(path.parent.parent.name) if path.parent.name == "multirun" else None
        jobs = []
        for point in job_points(ds):
            sel = ds.sel(point)
            text = str(sel["job_summary"].values)
            try:
                summary = json.loads(text) if text else None
            except ValueError:
                summary = None
            jobs.append((point, summary, str(sel["job_dir"].values), str(sel["job_git_describe"].values),
                         float(sel["job_wall_s"].values)))
        metrics = []
        if exp is not None:
            metrics = [(label, [value(s or {}, p) for _, s, *_ in jobs]) for label, p in exp.metrics]
        conclusion = exp.conclude([(p, s or {}) for p, s, *_ in jobs]) if exp and exp.conclude else None
        return {"path": path, "study": study, "swept": swept, "values": {k: ds[k].values.tolist() for k in swept},
                "jobs": jobs, "experiment": exp, "metrics": metrics, "conclusion": conclusion,
                "claims": [C.judge(_claims(study), s) for _, s, *_ in jobs]}

    def counts(self) -> Counter:
        return Counter(r.verdict for r in self.rows)


# -- HTML ---------------------------------------------------------------------------------------------

def _e(x) -> str:
    return html.escape(str(x))


def _vcell(v: str) -> str:
    return f'<td class="v {_VCLASS[v]}" title="{_e(C.VERDICTS[v])}">{_e(v)}</td>'


def _claims_table_html(rows, with_study=False) -> str:
    head = ("<th>study</th>" if with_study else "") + "<th>claim</th><th>paper</th><th>ours</th><th>tolerance</th>" \
        "<th>verdict</th>"
    body = "".join("<tr>" + (f"<td>{_e(r.study)}</td>" if with_study else "") + f"<td>{_e(r.claim)}</td>"
                   f"<td>{_e(r.paper)}</td><td>{_e(r.ours)}</td><td>{_e(r.tolerance)}</td>{_vcell(r.verdict)}</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _table_html(t: dict) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in t["header"])
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>" for row in t["rows"])
    return (f"<h3>{_e(t['title'])}</h3><p>{_e(t['note'])}</p>"
            + (f"<table><tr>{head}</tr>{body}</table>" if t["header"] else ""))


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{_e(path.name)}" src="data:image/png;base64,{data}">'


def _sweep_html(sw: dict) -> str:
    exp = sw["experiment"]
    title = exp.title if exp else f"sweep of {sw['study']}: {', '.join(sw['swept'])}"
    out = [f"<h3>{_e(title)}</h3>"]
    if exp:
        out.append(f"<p>{_e(exp.question)}</p><p>Rerun: " + " ; ".join(f"<code>{_e(c)}</code>" for c in exp.commands)
                   + "</p>")
    out.append(f"<p><code>{_e(sw['path'])}</code>: study <b>{_e(sw['study'])}</b>, "
               f"{len(sw['jobs'])} jobs, swept " + ", ".join(f"<code>{_e(k)}</code> ∈ {_e(v)}"
                                                           for k, v in sw["values"].items()) + "</p>")
    names = [r.claim for r in (sw["claims"][0] if sw["claims"] else [])]
    head = "".join(f"<th>{_e(k)}</th>" for k in sw["swept"]) + "".join(f"<th>{_e(m)}</th>" for m, _ in sw["metrics"])
    head += "".join(f"<th>{_e(n)}</th>" for n in names) + "<th>job</th>"
    body = []
    for j, (point, _, job, git, wall) in enumerate(sw["jobs"]):
        cells = "".join(f"<td>{_e(point[k])}</td>" for k in sw["swept"])
        cells += "".join(f"<td>{_e(C.fmt(vals[j]))}</td>" for _, vals in sw["metrics"])
        cells += "".join(f'<td class="{_VCLASS[r.verdict]}">{_e(r.verdict)} {_e(r.ours)}</td>' for r in sw["claims"][j])
        cells += f"<td>{_e(job)}<br>{_e(git)}, {wall:.0f} s</td>"
        body.append(f"<tr>{cells}</tr>")
    out.append(f"<table><tr>{head}</tr>{''.join(body)}</table>")
    if sw["conclusion"]:
        out.append(f"<p><b>Outcome</b> (computed from the jobs' summaries): {_e(sw['conclusion'])}</p>")
    return "\n".join(out)


def to_html(doc: _Doc) -> str:
    n = doc.counts()
    tally = ", ".join(f"{n.get(v, 0)} {v} {C.VERDICTS[v]}" for v in C.VERDICTS)
    parts = [f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>GS-nPWFS reproduction report</title><style>{CSS}</style></head><body>",
             "<h1>Reproduction report: GS reconstruction of non-modulated pyramid WFS signals</h1>",
             f"<p>Results folder <code>{_e(display_path(doc.root))}</code>; report generated "
             f"{_e(_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds'))} by gs-npwfs "
             f"<code>{_e(store.git_describe())}</code>. Claims: {_e(tally)}.</p>",
             "<p>Verdicts are computed from each study's <code>summary.json</code> against the stated tolerance: "
             "✔ reproduced, ≈ within the looser tolerance (or only at this reduced scale), ✘ not reproduced, "
             "— not run. Measurements are always from the 4× finer binned simulator, never from the "
             f"reconstruction model. {_e(_terms()).replace('*', '')}</p>"]
    if _indicative(doc):
        parts.append(f"<p><strong>{_e(_indicative(doc))}</strong></p>")
    if doc.rows:
        parts += ["<h2>Claims</h2>", _claims_table_html(doc.rows, with_study=True)]
    if doc.comparison is not None:
        parts.append(_table_html(doc.comparison))
    for name, folder, rows, items, figs, err in doc.sections:
        parts.append(f'<h2 id="{_e(name)}">{_e(_heading(name))}</h2>')
        if folder is None:
            parts.append("<p>— not run in this results folder.</p>")
        else:
            parts.append(f"<p><code>{_e(display_path(folder))}</code></p>")
        if err:
            parts.append(f"<p class=\"v-no\">{_e(err)}</p>")
        if name in doc.tables:
            parts += [_table_html(t) for t in doc.tables[name]]
        elif rows or not _beyond_the_paper(name):
            parts.append(_claims_table_html(rows))
        if items:
            parts.append('<dl class="prov">' + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in items)
                         + "</dl>")
        for stem, files in figs:
            png = [f for f in files if f.suffix == ".png"]
            names = " · ".join(f.name for f in files)
            if png:
                parts.append(f"<figure>{_img(png[0])}<figcaption>{_e(names)}</figcaption></figure>")
            else:
                parts.append(f"<p>figure files (no PNG to embed): {_e(names)}</p>")
    parts.append("<h2>Sweeps and fidelity experiments</h2>")
    for sw in doc.sweep_sections:
        parts.append(_sweep_html(sw))
    parts += [f'<p class="v-no">{_e(err)}</p>' for err in doc.sweep_errors]
    missing = _missing_experiments(doc)
    if missing:
        parts.append("<p>Experiments not collected under this folder (run them with the commands shown; "
                     "the report of their folder, or of a folder above it, shows them):</p><ul>"
                     + "".join(f"<li>{_e(e.title)}: " + " ; ".join(f"<code>{_e(c)}</code>" for c in e.commands)
                               + "</li>" for e in missing) + "</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


# -- Markdown -------------------------------------------------------------------------------------------

def _md(x) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def claims_table_md(rows, with_study=True) -> str:
    """The claims as a Markdown table (the README's table is this, generated)."""
    head = ("| study " if with_study else "") + "| claim | paper | ours | tolerance | verdict |"
    sep = ("|---" if with_study else "") + "|---|---|---|---|:-:|"
    lines = [head, sep]
    for r in rows:
        lines.append(("| " + _md(r.study) + " " if with_study else "") + f"| {_md(r.claim)} | {_md(r.paper)} | "
                     f"{_md(r.ours)} | {_md(r.tolerance)} | {r.verdict} |")
    return "\n".join(lines)


def table_md(t: dict) -> list:
    """A study's own table (``Study.report``) as Markdown lines."""
    out = [f"### {_md(t['title'])}", "", _md(t["note"]), ""]
    if t["header"]:
        out += ["| " + " | ".join(_md(h) for h in t["header"]) + " |", "|" + "---|" * len(t["header"])]
        out += ["| " + " | ".join(_md(c) for c in row) + " |" for row in t["rows"]] + [""]
    return out


def to_markdown(doc: _Doc, here: Path) -> str:
    n = doc.counts()
    out = ["# Reproduction report: GS reconstruction of non-modulated pyramid WFS signals", "",
           f"Results folder `{display_path(doc.root)}`; gs-npwfs `{store.git_describe()}`. Claims: "
           + ", ".join(f"{n.get(v, 0)} {v} {C.VERDICTS[v]}" for v in C.VERDICTS) + ".", "",
           "Verdicts are computed from each study's `summary.json`: ✔ reproduced, ≈ within the looser tolerance "
           "(or only at this reduced scale), ✘ not reproduced, — not run. " + _terms(), ""]
    if _indicative(doc):
        out += [f"**{_indicative(doc)}**", ""]
    if doc.rows:
        out += ["## Claims", "", claims_table_md(doc.rows), ""]
    if doc.comparison is not None:
        out += table_md(doc.comparison)
    for name, folder, rows, items, figs, err in doc.sections:
        out += [f"## {_heading(name)}", "",
                "— not run in this results folder." if folder is None else f"`{display_path(folder)}`", ""]
        if err:
            out += [f"**{err}**", ""]
        if name in doc.tables:
            for t in doc.tables[name]:
                out += table_md(t)
        elif rows or not _beyond_the_paper(name):
            out += [claims_table_md(rows, with_study=False), ""]
        out += [f"- **{k}**: {_md(v)}" for k, v in items] + ([""] if items else [])
        for stem, files in figs:
            png = [f for f in files if f.suffix == ".png"]
            if png:
                pdf = " (a PDF of it beside the store)" if any(f.suffix == ".pdf" for f in files) else ""
                out += [f"![{stem}]({os.path.relpath(png[0], here)})", f"*{stem}*{pdf}", ""]
            else:
                out += [f"figure files: {', '.join(f.name for f in files)}", ""]
    out += ["## Sweeps and fidelity experiments", ""]
    for sw in doc.sweep_sections:
        exp = sw["experiment"]
        out += [f"### {exp.title if exp else 'sweep of ' + sw['study'] + ': ' + ', '.join(sw['swept'])}", ""]
        if exp:
            out += [exp.question, "", "Rerun: " + " ; ".join(f"`{c}`" for c in exp.commands), ""]
        out += [f"`{sw['path']}`: {len(sw['jobs'])} jobs, swept "
                + ", ".join(f"`{k}` ∈ {v}" for k, v in sw["values"].items()), ""]
        names = [r.claim for r in (sw["claims"][0] if sw["claims"] else [])]
        cols = sw["swept"] + [m for m, _ in sw["metrics"]] + names
        out += ["| " + " | ".join(_md(c) for c in cols) + " |", "|" + "---|" * len(cols)]
        for j, (point, *_rest) in enumerate(sw["jobs"]):
            cells = [str(point[k]) for k in sw["swept"]] + [C.fmt(v[j]) for _, v in sw["metrics"]]
            cells += [f"{r.verdict} {r.ours}" for r in sw["claims"][j]]
            out.append("| " + " | ".join(_md(c) for c in cells) + " |")
        out.append("")
        if sw["conclusion"]:
            out += [f"**Outcome** (computed): {sw['conclusion']}", ""]
    out += [f"**{err}**\n" for err in doc.sweep_errors]
    missing = _missing_experiments(doc)
    if missing:
        out += ["Experiments not collected under this folder (run them with the commands shown; the report of "
                "their folder, or of a folder above it, shows them):", ""]
        out += [f"- {e.title}: " + " ; ".join(f"`{c}`" for c in e.commands) for e in missing] + [""]
    return "\n".join(out) + "\n"


def _missing_experiments(doc: _Doc) -> list:
    found = {sw["experiment"].id for sw in doc.sweep_sections if sw["experiment"]}
    return [e for e in EXPERIMENTS.values() if e.id not in found]


def _replace_block(text: str, begin: str, end: str, content: str) -> str:
    a, b = text.index(begin) + len(begin), text.index(end)
    return text[:a] + content + text[b:]


def update_readme(readme: Path, doc: _Doc) -> None:
    """Replace the README's generated claims table (between the markers) with this report's."""
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise ValueError(f"readme: {readme} has no {README_BEGIN} ... {README_END} block to replace")
    table = claims_table_md(doc.rows)
    outcomes = [f"- **{sw['experiment'].title}** ({len(sw['jobs'])} jobs): {sw['conclusion']}"
                for sw in doc.sweep_sections if sw["experiment"] and sw["conclusion"]]
    if outcomes:
        table += "\n\nFidelity experiments, outcomes computed from their sweeps:\n\n" + "\n".join(outcomes)
    note = (f"\n<!-- generated by `python -m pipeline report results_dir={doc.root} readme={readme.name}`; "
            "do not edit by hand -->\n")
    readme.write_text(_replace_block(text, README_BEGIN, README_END, note + table + "\n"))


def block_markers(block: str) -> tuple[str, str]:
    """The markers of a generated table's block in a Markdown page: ``<!-- <block>:begin -->`` ... ``:end``."""
    return f"<!-- {block}:begin -->", f"<!-- {block}:end -->"


def update_docs(page: Path, doc: _Doc) -> list:
    """Rewrite each block of ``page`` that a report table names (its ``block``) with that table; returns the
    blocks rewritten. A page with none of them is refused (nothing written)."""
    text = page.read_text()
    tables = {t["block"]: t for ts in doc.tables.values() for t in ts if t.get("block")}
    found = [k for k in tables if all(m in text for m in block_markers(k))]
    if not found:
        wanted = ", ".join(block_markers(k)[0] for k in tables) or "none: no study of this report makes one"
        raise ValueError(f"docs: {page} has no generated-table block to rewrite (the report's: {wanted})")
    for k in found:
        note = (f"\n<!-- generated by `python -m pipeline report results_dir={doc.root} docs={page}` from "
                "its summary.json; do not edit by hand -->\n")
        text = _replace_block(text, *block_markers(k), note + "\n".join(table_md(tables[k])[2:]) + "\n")
    page.write_text(text)
    return found


#: The largest published report, its Markdown and the figures it shows, in bytes: it is kept in the repository.
PUBLISH_LIMIT = 10 * 2**20

#: The one hand-written file of a published report's folder (what the generated report cannot say): kept.
PUBLISHED_NOTES = "notes.md"

_FIGURE_LINK = re.compile(r"!\[[^\]]*\]\(([^)]+)\)")


def publish(root: Path, dest: Path) -> Path:
    """Copy ``root/report.md`` and the PNG figures it shows into ``dest`` (replaced whole): no store, no PDF.

    The figures keep their paths relative to ``root`` (``<study>/figures/<name>.png``), so the Markdown's links
    hold unchanged. ``dest/notes.md`` (:data:`PUBLISHED_NOTES`), written by hand beside the generated report,
    is kept. Written into a temporary folder and renamed: a failure leaves ``dest`` as it was.

    Raises
    ------
    ValueError
        ``root`` has no report.md, a figure it shows is missing or lies outside ``root``, or the whole exceeds
        :data:`PUBLISH_LIMIT`.
    """
    root, dest = Path(root), Path(dest)
    md_path = root / "report.md"
    if not md_path.is_file():
        raise ValueError(f"results_dir: {md_path} does not exist (write the report first)")
    text = md_path.read_text(encoding="utf-8")
    links = sorted(set(_FIGURE_LINK.findall(text)))
    for link in links:
        if os.path.isabs(link) or ".." in Path(link).parts or not (root / link).is_file():
            raise ValueError(f"publish: figure {link!r} of {md_path} is not a file inside {root}")
    notes = dest / PUBLISHED_NOTES
    size = len(text.encode("utf-8")) + sum((root / link).stat().st_size for link in links)
    size += notes.stat().st_size if notes.is_file() else 0
    if size > PUBLISH_LIMIT:
        raise ValueError(f"publish: {size / 2**20:.1f} MiB of report and figures, over the "
                         f"{PUBLISH_LIMIT / 2**20:.0f} MiB a published report may take")
    tmp = dest.with_name(dest.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for link in links:
        (tmp / link).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(root / link, tmp / link)
    if notes.is_file():   # the generated report links the hand-written page that explains its verdicts
        first = text.find("\n\n", text.find("Results folder"))
        text = (text[:first] + f"\n\nWhy each ✘ and ≈, and what differs between scales: [{PUBLISHED_NOTES}]"
                f"({PUBLISHED_NOTES})." + text[first:])
        shutil.copyfile(notes, tmp / PUBLISHED_NOTES)
    (tmp / "report.md").write_text(text, encoding="utf-8")
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)
    return dest


def build(root: Path, readme: Path | None = None, compare: Path | None = None,
          docs: Path | None = None) -> tuple[Path, Path]:
    """Write ``root/report.html`` and ``root/report.md``; returns their paths.

    ``readme``: a README whose claims block is rewritten from this report. ``docs``: a Markdown page whose
    generated-table blocks (:func:`update_docs`) are rewritten from this report. ``compare``: another results
    folder (e.g. ``results/all/quick`` beside ``results/all/paper``) whose verdicts the report shows
    beside its own. Both files are written under temporary names and renamed, so a failure leaves no
    half-written report.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"results_dir: {root} is not a folder")
    doc = _Doc(root, compare)
    if not doc.studies and not doc.sweeps:
        raise ValueError(f"results_dir: {root} holds no study results (summary.json) and no sweep.zarr")
    html_path, md_path = root / "report.html", root / "report.md"
    pieces = {html_path: to_html(doc), md_path: to_markdown(doc, root)}
    for p, text in pieces.items():
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    if readme is not None:
        update_readme(Path(readme), doc)
    if docs is not None:
        update_docs(Path(docs), doc)
    return html_path, md_path
