"""The results store: one zarr group per run, laid out by xarray.

The template is written once (metadata only, arrays filled with NaN or 0 by
their fill value); each finished batch is then written into its region with
zarr directly by the driver alone, followed by its ``done`` marks, so a
crash loses at most the batches in flight. One consolidation setting
(``consolidated=False``) is used for every read and write: metadata stay
exact while regions are being filled.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import dask.array as da
import numpy as np
import xarray as xr
import zarr

CONSOLIDATED = False
DONE = "done"


def config_hash(payload) -> str:
    """Stable short hash of a JSON-able payload (sorted keys)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _fill(dtype) -> object:
    return np.nan if np.issubdtype(np.dtype(dtype), np.floating) else 0


def _chunks(dims, shape, case_dims, batch_dim, batch_size):
    return tuple(batch_size if d == batch_dim else (1 if d in case_dims else n) for d, n in zip(dims, shape))


def create(path: Path, coords: dict, variables: dict, case_dims, batch_dim: str, batch_size: int,
           attrs: dict) -> None:
    """Write an empty store: coordinates, every variable (unwritten), ``done`` = 0."""
    ds, encoding = _template(coords, variables, case_dims, batch_dim, batch_size, attrs)
    # zarr format 2: its string dtypes (coordinate labels) are part of the stable spec.
    ds.to_zarr(path, mode="w", compute=False, consolidated=CONSOLIDATED, encoding=encoding, zarr_format=2)


def create_tree(path: Path, groups: dict, batch_size: int, attrs: dict) -> None:
    """Write an empty DataTree store: ``attrs`` on the root, one child per ``groups`` entry.

    ``groups`` maps a child's name to a :class:`~pipeline.campaign.study.Group`.
    """
    nodes, encoding = {"/": xr.Dataset(attrs=attrs)}, {}
    for name, g in groups.items():
        ds, enc = _template(g.coords, g.variables, g.case_dims, g.batch_dim, batch_size, {})
        nodes[name], encoding[f"/{name}"] = ds, enc
    xr.DataTree.from_dict(nodes).to_zarr(path, mode="w", compute=False, consolidated=CONSOLIDATED,
                                         encoding=encoding, zarr_format=2)


def _template(coords, variables, case_dims, batch_dim, batch_size, attrs):
    data_vars = {}
    for name, var in list(variables.items()) + [(DONE, None)]:
        dims = tuple(case_dims) if var is None else tuple(var.dims)
        dtype = np.int8 if var is None else np.dtype(var.dtype)
        shape = tuple(len(coords[d]) for d in dims)
        arr = da.full(shape, _fill(dtype), dtype=dtype,
                      chunks=_chunks(dims, shape, case_dims, batch_dim, batch_size))
        vattrs = {} if var is None else {"units": var.units, "description": var.description}
        if var is None:
            vattrs = {"description": "1 where the case has been computed and written"}
        data_vars[name] = (dims, arr, vattrs)
    ds = xr.Dataset(data_vars, coords={k: np.asarray(v) for k, v in coords.items()}, attrs=attrs)
    return ds, {n: {"chunks": ds[n].data.chunksize} for n in data_vars}


def _group(path: Path, name: str, mode: str):
    root = zarr.open_group(str(path), mode=mode)
    return root[name] if name else root


def write_region(path: Path, region: dict, values: dict, dims_of: dict, case_dims, group: str = "") -> None:
    """Write a batch's arrays into their region (of child ``group``), then mark its cases done."""
    group = _group(path, group, "r+")
    for name, value in values.items():
        dims = dims_of[name]
        key = tuple(region.get(d, slice(None)) for d in dims)
        group[name][key] = np.asarray(value)
    group[DONE][tuple(region[d] for d in case_dims)] = 1


def done_mask(path: Path, group: str = "") -> np.ndarray:
    """The ``done`` array (of child ``group``), as booleans."""
    return np.asarray(_group(path, group, "r")[DONE][...]) > 0


def open_dataset(path: Path) -> xr.Dataset:
    """Open a store for reading (lazy)."""
    return xr.open_zarr(str(path), consolidated=CONSOLIDATED)


def open_tree(path: Path) -> xr.DataTree:
    """Open a DataTree store for reading (lazy)."""
    return xr.open_datatree(str(path), engine="zarr", consolidated=CONSOLIDATED)


def update_attrs(path: Path, **attrs) -> None:
    zarr.open_group(str(path), mode="r+").attrs.update(attrs)


def read_attrs(path: Path) -> dict:
    return dict(zarr.open_group(str(path), mode="r").attrs)


def _git_describe() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                             timeout=10, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(config_yaml: str) -> dict:
    """Attrs recording how a store was made."""
    versions = {}
    for pkg in ("numpy", "scipy", "hcipy", "dask", "distributed", "xarray", "zarr", "hydra-core", "ducc0"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    try:
        version = metadata.version("gs-npwfs")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {
        "config": config_yaml,
        "package_version": version,
        "git_describe": _git_describe(),
        "versions": json.dumps(versions),
        "python": platform.python_version(),
        "start_time": now(),
    }


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
