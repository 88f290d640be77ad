"""Hydra multirun jobs combined into one dataset: the swept keys become dimensions.

``python -m pipeline -m study=fgs seed=0,1 system.unwrap=wls,none`` writes one
results folder per job under ``results_dir/multirun/``; :func:`collect` reads
each job's store and ``config.yaml``, finds the keys whose values differ
between jobs (the swept ones), and writes ``sweep.zarr`` beside the jobs: every
stored variable gains one dimension per swept key, and each job's provenance
(folder, config hash, ``git describe``, start and end time, its
``summary.json``) is a variable over the swept dimensions.
"""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import xarray as xr
from omegaconf import OmegaConf

from pipeline.campaign import store

from pipeline.report.provenance import read as read_provenance

SWEEP = "sweep.zarr"
#: Keys that say where and how a job ran, not what it computed.
_NOT_SWEPT = ("results_dir", "cache_dir", "progress", "figures_only", "repair", "executor.", "system.fft_plan")


class CollectError(ValueError):
    """A sweep that cannot be collected; the message is one line naming the folder or key."""


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _label(value):
    """A coordinate value: scalars as they are (None as "none"), anything else as its JSON text."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return "none" if value is None else value
    return json.dumps(value)


def jobs(root: Path) -> list[Path]:
    """The job folders of a multirun folder: those holding a ``data.zarr``."""
    return sorted(p.parent for p in Path(root).glob("*/data.zarr"))


def _job_config(job: Path) -> dict:
    f = job / "config.yaml"
    if not f.exists():
        raise CollectError(f"collect: {f} is missing (the job did not finish); rerun the sweep")
    return _flat(OmegaConf.to_container(OmegaConf.load(f), resolve=False))


def collect(root: Path) -> Path:
    """Combine the jobs under ``root`` (a Hydra multirun folder) into ``root/sweep.zarr``; returns its path.

    Raises :class:`CollectError` (one line) when there are no jobs, when they
    ran different studies, when one is unfinished, or when the swept values
    do not form a full grid; nothing is written then.
    """
    root = Path(root)
    if not root.is_dir():
        raise CollectError(f"results_dir: {root} is not a folder")
    found = jobs(root)
    if not found:
        raise CollectError(f"results_dir: no job stores (*/data.zarr) under {root}; run a sweep with -m first")
    configs = [_job_config(j) for j in found]
    studies = sorted({c.get("study.name") for c in configs})
    if len(studies) != 1:
        raise CollectError(f"collect: the jobs under {root} ran different studies ({', '.join(map(str, studies))}); "
                           "collect one study per folder")
    keys = sorted({k for c in configs for k in c})
    swept = [k for k in keys if not k.startswith(_NOT_SWEPT)
             and len({json.dumps(c.get(k), sort_keys=True) for c in configs}) > 1]
    values = {k: sorted({_label(c.get(k)) for c in configs}, key=lambda v: (str(type(v)), v)) for k in swept}
    at = {}
    for job, c in zip(found, configs):
        point = tuple(_label(c.get(k)) for k in swept)
        if point in at:
            raise CollectError(f"collect: {job.name} and {at[point].name} ran the same configuration")
        at[point] = job
    missing = [p for p in itertools.product(*values.values()) if p not in at]
    if missing:
        what = ", ".join(f"{k}={v}" for k, v in zip(swept, missing[0]))
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise CollectError(f"collect: the sweep under {root} is not a full grid: no job for {what}{more}")
    parts = []
    for point, job in at.items():
        parts.append(_job_dataset(job, dict(zip(swept, point))))
    if not swept:   # one job: a sweep of one
        swept, parts = ["job"], [p.expand_dims(job=[at[()].name]) for p in parts]
    combined = xr.merge(parts, combine_attrs="drop_conflicts", join="outer", compat="no_conflicts")
    if "done" in combined:   # a full grid of finished jobs: no hole to fill, keep the marks' type
        combined["done"] = combined["done"].fillna(0).astype(np.int8)
    common = {k: v for k, v in configs[0].items() if k not in swept and not k.startswith(_NOT_SWEPT)}
    combined.attrs = {"study": studies[0], "swept_keys": json.dumps(swept), "n_jobs": len(found),
                      "multirun_dir": str(root.resolve()), "common_config": json.dumps(common, default=str)}
    out, tmp = root / SWEEP, root / (SWEEP + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    combined.to_zarr(tmp, mode="w", consolidated=True, zarr_format=2)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def _job_dataset(job: Path, point: dict) -> xr.Dataset:
    path = job / "data.zarr"
    try:
        group = store.open_group(path)
    except Exception as exc:   # noqa: BLE001
        raise CollectError(f"collect: {path} is not a readable store ({type(exc).__name__})") from None
    if "done" not in group:
        raise CollectError(f"collect: {path} is a DataTree store (bench_replay); collect supports "
                           "single-dataset studies only")
    prov = read_provenance(job)
    if prov.get("cases_done") != prov.get("cases_total"):
        raise CollectError(f"collect: {path} is unfinished ({prov.get('cases_done')} of "
                           f"{prov.get('cases_total')} cases); rerun the sweep to finish it")
    summary = job / "summary.json"
    ds = xr.open_zarr(str(path), consolidated=False).load()
    ds.attrs = {}
    info = {"job_dir": job.name, "job_config_hash": prov["config_hash"], "job_git_describe": prov["git_describe"],
            "job_start_time": prov["start_time"] or "", "job_end_time": prov["end_time"] or "",
            "job_summary": summary.read_text() if summary.exists() else ""}
    for k, v in info.items():
        ds[k] = xr.DataArray(np.asarray(v, dtype=str), attrs={"description": f"the job's {k[4:].replace('_', ' ')}"})
    ds["job_wall_s"] = xr.DataArray(float(prov["wall_s"]) if prov["wall_s"] is not None else np.nan,
                                    attrs={"units": "s", "description": "the job's start to end"})
    return ds.expand_dims({k: [v] for k, v in point.items()})


def open_sweep(path: Path) -> xr.Dataset:
    """A collected sweep (``sweep.zarr``) as written by :func:`collect`."""
    return xr.open_zarr(str(path), consolidated=True)


def job_points(ds: xr.Dataset) -> list[dict]:
    """Every job of a sweep as ``{swept key: value}``, in grid order."""
    swept = json.loads(ds.attrs["swept_keys"])
    grids = [ds[k].values.tolist() for k in swept]
    return [dict(zip(swept, p)) for p in itertools.product(*grids)]
