"""Where a study's numbers came from, read from its store's attrs and its config.yaml.

Nothing here computes physics: it reads zarr attributes and the ``done``
marks, and compares the run's study config with the ``paper`` scale's to
say what was reduced (e.g. ``n_screens: 2 of 10``).
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign import store
from pipeline.campaign.stamps import config_differences

#: Study keys that change how work is cut, not the statistics.
#: Study keys that set no statistic: labels, batching, and input files (a recording's path is its run's own).
_NOT_STATISTICS = {"name", "batch_size", "chunk", "recording"}


def _json(value, default=None):
    try:
        return json.loads(value) if isinstance(value, str) else (value if value is not None else default)
    except ValueError:
        return default


def _wall(start: str | None, end: str | None) -> float | None:
    try:
        return (_dt.datetime.fromisoformat(end) - _dt.datetime.fromisoformat(start)).total_seconds()
    except (TypeError, ValueError):
        return None


def _run_seconds(runs: list) -> tuple[float | None, int]:
    """(seconds summed over the runs that ended, the number of runs interrupted) of a store's ``runs``."""
    ended = [_wall(r.get("start"), r.get("end")) for r in runs if r.get("end")]
    return (sum(w for w in ended if w is not None) if ended else None), sum(1 for r in runs if not r.get("end"))


def _done(group) -> tuple[int, int]:
    """(computed, total) cases of a store's ``done`` marks, over every group that has them."""
    n = total = 0
    arrays = [group["done"]] if "done" in group else []
    arrays += [g["done"] for _, g in group.groups() if "done" in g]
    for a in arrays:
        v = np.asarray(a[...])
        n, total = n + int((v == 1).sum()), total + v.size
    return n, total


def read(folder: Path) -> dict:
    """The provenance of the study run in ``folder`` (a results folder with ``data.zarr``).

    Returns a dict of plain values: ``git_describe``, ``config_hash``,
    ``package_version``, ``versions`` (dict), ``python``, ``machine`` (dict),
    ``start_time``, ``end_time``, ``wall_s`` (the seconds of the runs that
    computed into the store, summed; for a store without a ``runs`` record,
    end − start), ``runs`` (that record), ``interrupted_runs``, ``scale``, ``fft_backend``,
    ``fft_plan``, ``peak_rss_mib``, ``cases_done`` and ``cases_total``; a
    store that cannot be read gives ``{"error": reason}``.
    """
    path = folder / "data.zarr"
    try:
        group = store.open_group(path)
        attrs = dict(group.attrs)
        done, total = _done(group)
    except Exception as exc:   # noqa: BLE001 -- the report says so and goes on
        return {"error": f"{path}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"}
    runs = _json(attrs.get("runs"), [])
    run_s, interrupted = _run_seconds(runs)
    return {
        "git_describe": attrs.get("git_describe", "not recorded"),
        "config_hash": attrs.get("config_hash", "not recorded"),
        "package_version": attrs.get("package_version", "not recorded"),
        "versions": _json(attrs.get("versions"), {}),
        "python": attrs.get("python", "not recorded"),
        "machine": _json(attrs.get("machine"), {}),
        "start_time": attrs.get("start_time"),
        "end_time": attrs.get("end_time"),
        "wall_s": run_s if runs else _wall(attrs.get("start_time"), attrs.get("end_time")),
        "runs": runs,
        "interrupted_runs": interrupted,
        "scale": attrs.get("scale", "not recorded"),
        "fft_backend": attrs.get("fft_backend"),
        "fft_plan": _json(attrs.get("fft_plan"), {}),
        "peak_rss_mib": _json(attrs.get("peak_rss_mib"), {}),
        "cases_done": done,
        "cases_total": total,
    }


def _describe(value) -> str:
    if isinstance(value, list):
        if len(value) > 4 and all(isinstance(v, (int, float)) for v in value):
            return f"{len(value)} values {value[0]:g}…{value[-1]:g}"
        return "[" + ", ".join(str(v) for v in value) + "]"
    return str(value)


def paper_study_config(study: str) -> dict | None:
    """The ``study`` section of ``study=<study> scale=paper`` as Hydra composes it (None if it cannot)."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    overrides = [f"study={study}", "scale=paper"]
    try:
        if GlobalHydra.instance().is_initialized():
            cfg = compose(config_name="config", overrides=overrides)
        else:
            with initialize_config_module(config_module="conf", version_base="1.3"):
                cfg = compose(config_name="config", overrides=overrides)
    except Exception:   # noqa: BLE001 -- a study the package no longer knows: nothing to compare with
        return None
    return OmegaConf.to_container(cfg.study, resolve=True)


def config(folder: Path) -> dict:
    """The run's ``config.yaml`` as plain data ({} where there is none)."""
    path = Path(folder) / "config.yaml"
    return OmegaConf.to_container(OmegaConf.load(path), resolve=False) if path.is_file() else {}


def reductions(folder: Path, study: str) -> list[str]:
    """How the run's statistics differ from the paper scale's: ``"n_screens: 2 (paper 10)"``, ..."""
    cfg_file = folder / "config.yaml"
    if not cfg_file.exists():
        return ["config.yaml missing: cannot compare with the paper scale"]
    ours = OmegaConf.to_container(OmegaConf.load(cfg_file), resolve=False).get("study", {})
    paper = paper_study_config(study)
    if paper is None:
        return ["no paper scale for this study"]
    # nested keys dotted, never a dict's repr
    return [f"{k}: {_describe(a)} (paper {_describe(b)})"
            for k, a, b in config_differences(ours, paper, skip=_NOT_STATISTICS)]
