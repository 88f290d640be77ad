"""The results store: one zarr group per run, laid out by xarray.

The template is written once (metadata only, arrays filled with NaN or 0 by
their fill value); each finished batch is then written into its region with
zarr directly by the driver alone, followed by its ``done`` marks, so a
crash loses at most the batches in flight. One consolidation setting
(``consolidated=False``) is used for every read and write by the pipeline:
metadata stay exact while regions are being filled. A run that completes
consolidates the metadata (``.zmetadata``) as its last write, so that a plain
``xarray.open_zarr(path)`` opens a finished store without a warning; a run
that writes into an existing store removes it first (a stale ``.zmetadata``
would hide the new attrs from such readers).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import dask.array as da
import numpy as np
import xarray as xr
import zarr

from pipeline.campaign.coordinates import coordinate_attrs
from pipeline.campaign.stamps import config_hash, now  # noqa: F401 (the store's API, used by the engine)

CONSOLIDATED = False
DONE = "done"
_ZARR3 = int(zarr.__version__.split(".")[0]) >= 3


def open_group(path: Path, mode: str = "r"):
    """The store's root group from its exact metadata, never from a consolidated copy.

    zarr 3 reads ``.zmetadata`` when it exists; a completed store has one, and
    a damaged store's copy would hide the damage from :func:`inspect`.
    """
    kw = {"use_consolidated": False} if _ZARR3 else {}
    return zarr.open_group(str(path), mode=mode, **kw)


def _fill(dtype) -> object:
    return np.nan if np.issubdtype(np.dtype(dtype), np.floating) else 0


def _chunks(dims, shape, case_dims, batch_dim, batch_size):
    return tuple(batch_size if d == batch_dim else (1 if d in case_dims else n) for d, n in zip(dims, shape))


def create(path: Path, coords: dict, variables: dict, case_dims, batch_dim: str, batch_size: int,
           attrs: dict, coord_attrs: dict | None = None) -> None:
    """Write an empty store: coordinates (with their units: :mod:`pipeline.campaign.coordinates`), every variable
    (unwritten), ``done`` = 0."""
    ds, encoding = _template(coords, variables, case_dims, batch_dim, batch_size, attrs, coord_attrs)
    # zarr format 2: its string dtypes (coordinate labels) are part of the stable spec.
    ds.to_zarr(path, mode="w", compute=False, consolidated=CONSOLIDATED, encoding=encoding, zarr_format=2)


def create_tree(path: Path, groups: dict, batch_size: int, attrs: dict) -> None:
    """Write an empty DataTree store: ``attrs`` on the root, one child per ``groups`` entry.

    ``groups`` maps a child's name to a :class:`~pipeline.campaign.study.Group`.
    """
    nodes, encoding = {"/": xr.Dataset(attrs=attrs)}, {}
    for name, g in groups.items():
        ds, enc = _template(g.coords, g.variables, g.case_dims, g.batch_dim, batch_size, {}, g.coord_attrs)
        nodes[name], encoding[f"/{name}"] = ds, enc
    xr.DataTree.from_dict(nodes).to_zarr(path, mode="w", compute=False, consolidated=CONSOLIDATED,
                                         encoding=encoding, zarr_format=2)


def _template(coords, variables, case_dims, batch_dim, batch_size, attrs, coord_attrs=None):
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
    coordinates = {k: (k, np.asarray(v), coordinate_attrs(k, v, coord_attrs)) for k, v in coords.items()}
    ds = xr.Dataset(data_vars, coords=coordinates, attrs=attrs)
    return ds, {n: {"chunks": ds[n].data.chunksize} for n in data_vars}


def _group(path: Path, name: str, mode: str):
    root = open_group(path, mode)
    return root[name] if name else root


def write_region(path: Path, region: dict, values: dict, dims_of: dict, case_dims, group: str = "",
                 opened: dict | None = None) -> None:
    """Write a batch's arrays into their region (of child ``group``), then mark its cases done.

    ``opened``: a dict the caller keeps for one run, in which the arrays opened
    here are kept for its next batches (opening an array reads its metadata:
    about 3 ms, as much as writing a small chunk).
    """
    arrays = {} if opened is None else opened.setdefault((str(path), group), {})
    if "" not in arrays:   # the group itself
        arrays[""] = _group(path, group, "r+")

    def array(name):
        if name not in arrays:
            arrays[name] = arrays[""][name]
        return arrays[name]

    for name, value in values.items():
        dims = dims_of[name]
        key = tuple(region.get(d, slice(None)) for d in dims)
        array(name)[key] = np.asarray(value)
    array(DONE)[tuple(region[d] for d in case_dims)] = 1


@dataclass(frozen=True)
class Damage:
    """One damaged piece of a store.

    Attributes
    ----------
    group : str
        Child group ("" for the root).
    variable : str
    chunk : tuple of int or None
        The chunk's index; None when the variable's metadata is missing or unreadable.
    why : str
    """

    group: str
    variable: str
    chunk: tuple | None
    why: str

    def __str__(self) -> str:
        where = "/".join(p for p in (self.group, self.variable) if p)
        if self.chunk is None:
            return f"{where}: {self.why}"
        return f"{where} chunk {'.'.join(map(str, self.chunk))}: {self.why}"


def why(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}"[:160]


def inspect(path: Path, expected: dict | None = None) -> list[Damage]:
    """Every damaged piece of the store at ``path``: undecodable chunks, missing or unreadable metadata.

    ``expected`` maps a child group's name to the names of the arrays it must
    hold (a run's layout); without it only what the store itself lists is
    checked, plus any folder that has chunks but no metadata. Each array is
    decoded whole, and chunk by chunk only when that fails, so a sound store
    costs one read.
    """
    with warnings.catch_warnings():   # zarr warns of a folder without metadata: reported below instead
        warnings.simplefilter("ignore")
        return _inspect(Path(path), expected)


def _inspect(path: Path, expected: dict | None) -> list[Damage]:
    root = open_group(path, "r")
    damage: list[Damage] = []
    groups = dict(expected) if expected is not None else {"": None}
    if expected is None:
        groups.update({name: None for name, _ in root.groups()})
    for gname, names in groups.items():
        folder = path / gname if gname else path
        try:
            grp = root[gname] if gname else root
        except (KeyError, ValueError, OSError) as exc:
            damage.append(Damage(gname, "", None, f"group unreadable ({why(exc)})"))
            continue
        listed = set(grp.array_keys())
        orphans = {e.name for e in os.scandir(folder) if e.is_dir() and not (Path(e.path) / ".zgroup").exists()
                   and not (Path(e.path) / ".zarray").exists()} if folder.is_dir() else set()
        for name in sorted((set(names or ()) | orphans) - listed):
            damage.append(Damage(gname, name, None, "array metadata (.zarray) missing or unreadable"))
        for name in sorted(listed):
            arr = grp[name]
            try:
                arr[...]
                continue
            except Exception:    # noqa: BLE001 -- whatever the codec raises, the chunk is damaged
                pass
            for idx in np.ndindex(*arr.cdata_shape):
                try:
                    arr.blocks[idx]
                except Exception as exc:   # noqa: BLE001
                    damage.append(Damage(gname, name, idx, f"cannot be decoded ({why(exc)})"))
    return damage


def remove_partial_writes(path: Path) -> int:
    """Delete the temporary files of chunk writes a killed run left (zarr writes ``*.partial``, then renames)."""
    n = 0
    for f in Path(path).rglob("*.partial"):
        f.unlink(missing_ok=True)
        n += 1
    return n


def repair(path: Path, damage: list[Damage], layout: dict, batch_size: int) -> int:
    """Make a damaged store resumable: the cases its damage touches become not done; returns how many.

    An undecodable chunk is deleted. Missing metadata is rewritten from the
    layout; the chunks still on disk become readable again (and are checked
    on the next inspection), and every chunk missing from disk is treated as
    lost (a chunk equal to its fill value is never written, so this may
    recompute a few cases that were fine). ``layout`` maps a group's name to
    its :class:`~pipeline.campaign.study.Group`.
    """
    unconsolidate(path)
    with warnings.catch_warnings():   # zarr warns of the folder whose metadata is being rewritten
        warnings.simplefilter("ignore")
        return _repair(Path(path), damage, layout, batch_size)


def _repair(path: Path, damage: list[Damage], layout: dict, batch_size: int) -> int:
    reset = 0
    for d in sorted(damage, key=lambda d: d.variable != DONE):   # done first: resets below read it
        g = layout.get(d.group)
        if g is None or (d.variable not in g.variables and d.variable != DONE):
            continue   # a folder this run does not know: left alone
        folder = path / d.group / d.variable
        if d.chunk is None:
            kept = dict(_group(path, d.group, "r").attrs)   # xarray's append rewrites the group's attrs
            ds, enc = _template(g.coords, g.variables, g.case_dims, g.batch_dim, batch_size, kept, g.coord_attrs)
            ds[[d.variable]].to_zarr(str(path), group=d.group or None, mode="a", compute=False,
                                     consolidated=CONSOLIDATED, encoding={d.variable: enc[d.variable]},
                                     zarr_format=2)
            _group(path, d.group, "r+").attrs.update(kept)
            arr = _group(path, d.group, "r")[d.variable]
            lost = [idx for idx in np.ndindex(*arr.cdata_shape) if not (folder / _key(idx)).exists()]
        else:
            (folder / _key(d.chunk)).unlink(missing_ok=True)
            lost = [d.chunk]
        for idx in lost:
            reset += _reset_cases(path, d.group, g, d.variable, idx)
    return reset


def _key(idx) -> str:
    return ".".join(map(str, idx))


def _reset_cases(path: Path, group: str, g, variable: str, idx) -> int:
    """Mark not done every case whose values lie in chunk ``idx`` of ``variable``; returns how many were done."""
    grp = _group(path, group, "r+")
    arr = grp[variable]
    dims = list(arr.attrs["_ARRAY_DIMENSIONS"])
    sel = []
    for dim in g.case_dims:
        if dim in dims:
            i, c = idx[dims.index(dim)], arr.chunks[dims.index(dim)]
            sel.append(slice(i * c, (i + 1) * c))
        else:
            sel.append(slice(None))   # the variable has no such dim: every case along it wrote it
    sel = tuple(sel)
    try:
        was = int((np.asarray(grp[DONE][sel]) > 0).sum())
    except Exception:   # noqa: BLE001 -- the done chunk itself is the damaged one
        was = int(np.prod([len(range(*s.indices(len(g.coords[k])))) for s, k in zip(sel, g.case_dims)]))
    grp[DONE][sel] = 0
    return was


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
    open_group(path, "r+").attrs.update(attrs)


def runs(path: Path) -> list[dict]:
    """The store's record of the runs that computed into it: ``[{"start", "end", "batches", "git_describe"}]``.

    ``end`` is absent for a run that was interrupted; a store made before this record has ``[]``.
    """
    value = open_group(path).attrs.get("runs")
    return json.loads(value) if value else []


def consolidate(path: Path) -> None:
    """Write ``.zmetadata`` (every group's and array's metadata in one file) for plain readers."""
    zarr.consolidate_metadata(str(path), zarr_format=2)


def unconsolidate(path: Path) -> None:
    """Remove ``.zmetadata`` before the store changes (readers then fall back to the exact metadata)."""
    (Path(path) / ".zmetadata").unlink(missing_ok=True)


def read_attrs(path: Path) -> dict:
    return dict(open_group(path, "r").attrs)


def git_describe() -> str:
    """``git describe --always --dirty`` of the package's checkout (``unknown`` outside one)."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                             timeout=10, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(config_yaml: str) -> dict:
    """Attrs recording how a store was made."""
    versions = {}
    for pkg in ("numpy", "scipy", "hcipy", "dask", "distributed", "xarray", "zarr", "hydra-core", "ducc0",
                "mkl_fft"):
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
        "git_describe": git_describe(),
        "versions": json.dumps(versions),
        "python": platform.python_version(),
        "machine": json.dumps(machine()),
        "start_time": now(),
    }


def machine() -> dict:
    """Where a store was computed: host, CPU model, logical cores, OS."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"host": platform.node(), "cpu": cpu, "cores": os.cpu_count(), "os": platform.platform(terse=True)}
