"""Do two campaigns differ beyond their screen-to-screen scatter? (e.g. ``fft_size=exact`` vs ``fast``)

    python benchmarks/compare_runs.py RESULTS_A RESULTS_B [--markdown]

``RESULTS_A`` and ``RESULTS_B`` are ``study=all`` folders (one sub-folder per
study) or two single-study folders. For every stored float variable with a
statistical dimension (``screen``, ``draw``, ``frame``), the medians over it
are compared with the scatter over it (standard deviation in A): the
table gives the largest ``|median_B - median_A| / scatter`` and the share of
entries above 1. Variables without such a dimension (the linearity curves,
noise-free) get the largest difference relative to A's range of values.
Wall-clock variables (timings), images and phase maps are skipped.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import xarray as xr

STAT_DIMS = ("screen", "draw", "frame")
#: Image and phase-map axes: per-pixel values are not the statistics a summary reports.
PIXEL_DIMS = ("y", "x", "row", "col", "fy", "fx")


def _stores(root: Path) -> dict:
    if (root / "data.zarr").exists():
        return {root.name: root / "data.zarr"}
    return {p.parent.name: p for p in sorted(root.glob("*/data.zarr"))}


def _datasets(path: Path) -> dict:
    tree = xr.open_datatree(str(path), engine="zarr", consolidated=False)
    if len(tree.children):
        return {n.path: n.to_dataset() for n in tree.subtree if n.data_vars}
    return {"/": xr.open_zarr(str(path), consolidated=False)}


def compare(a: xr.Dataset, b: xr.Dataset) -> list:
    rows = []
    for name, va in a.data_vars.items():
        if name == "done" or name not in b or not np.issubdtype(va.dtype, np.floating):
            continue
        if any(d in PIXEL_DIMS for d in va.dims):
            continue
        if "reproducible" in va.attrs and str(va.attrs["reproducible"]).lower() == "false":
            continue
        if va.attrs.get("units") == "ms" or name in ("step_seconds", "throughput"):
            continue
        vb = b[name]
        if va.shape != vb.shape:
            rows.append((name, "shape differs", "", ""))
            continue
        stat = [d for d in STAT_DIMS if d in va.dims]
        xa, xb = va.values.astype(float), vb.values.astype(float)
        if stat:
            axis = tuple(va.dims.index(d) for d in stat)
            ma, mb = np.nanmedian(xa, axis=axis), np.nanmedian(xb, axis=axis)
            sd = np.nanstd(xa, axis=axis)
            ok = np.isfinite(ma) & np.isfinite(mb) & (sd > 0)
            if not ok.any():
                continue
            r = np.abs(mb - ma)[ok] / sd[ok]
            rows.append((name, f"{r.max():.2f}", f"{100 * np.mean(r > 1):.0f} %", f"over {', '.join(stat)}"))
        else:
            ok = np.isfinite(xa) & np.isfinite(xb)
            if not ok.any():
                continue
            span = np.nanmax(np.abs(xa[ok])) or 1.0
            rows.append((name, "", "", f"max |B - A| = {np.max(np.abs(xb - xa)[ok]) / span:.1e} of A's range"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    sa, sb = _stores(Path(args.a)), _stores(Path(args.b))
    print("| study | group | variable | max diff / scatter | share > 1 | |" if args.markdown else
          "study  group  variable  max-diff/scatter  share>1")
    if args.markdown:
        print("|---|---|---|---:|---:|---|")
    for study in sa:
        if study not in sb:
            continue
        da, db = _datasets(sa[study]), _datasets(sb[study])
        for g in da:
            if g not in db:
                continue
            for row in compare(da[g], db[g]):
                cells = (study, g, *row)
                print("| " + " | ".join(cells) + " |" if args.markdown else "  ".join(cells))


if __name__ == "__main__":
    main()
