"""Are two campaigns' stores the same numbers, bit for bit? (a refactor must move none)

    python benchmarks/identical_stores.py RESULTS_A RESULTS_B

``RESULTS_A`` and ``RESULTS_B`` are ``study=all`` folders (one sub-folder per
study) or two single-study folders. Every data variable of every group is
compared with ``numpy.array_equal`` (NaN equal to NaN), except wall-clock
timings (the ``reproducible=False`` variables, whose descriptions say so)
and those named with ``--skip``. Prints one line per study and exits 1 on any difference.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from compare_runs import _datasets, _stores   # the same folder: run as a script

def _not_reproducible(path: Path) -> set:
    """The variables the study declares ``reproducible=False``, read from the store's own config."""
    from omegaconf import OmegaConf

    from studies import REGISTRY

    attrs = xr.open_zarr(str(path), consolidated=False).attrs
    study = REGISTRY[attrs["study"]]
    layout = study.layout(OmegaConf.create(attrs["config"]))
    return {k for g in layout.values() for k, v in g.variables.items() if not v.reproducible}


def compare(a: Path, b: Path, skip: set) -> bool:
    sa, sb = _stores(a), _stores(b)
    ok = True
    for name in sorted(set(sa) | set(sb)):
        if name not in sa or name not in sb:
            print(f"{name}: only in {'A' if name in sa else 'B'}")
            ok = False
            continue
        da, db = _datasets(sa[name]), _datasets(sb[name])
        wall = _not_reproducible(sb[name])
        n, diff, skipped = 0, [], []
        for g in sorted(set(da) | set(db)):
            if g not in da or g not in db:
                diff.append(f"group {g} only in one")
                continue
            for v in sorted(set(da[g].data_vars) | set(db[g].data_vars)):
                if v in skip or v in wall:
                    skipped.append(v)
                    continue
                if v not in da[g] or v not in db[g]:
                    diff.append(f"{g}{v} only in one")
                    continue
                x, y = da[g][v].values, db[g][v].values
                n += 1
                same = x.shape == y.shape and (np.array_equal(x, y, equal_nan=True) if x.dtype.kind in "fc"
                                               else np.array_equal(x, y))
                if not same:
                    scale = float(np.nanmax(np.abs(x))) if x.dtype.kind in "fc" and x.size else 0.0
                    d = float(np.nanmax(np.abs(x - y))) if x.shape == y.shape and x.dtype.kind in "fc" else np.nan
                    diff.append(f"{g.rstrip('/')}/{v} (max |diff| {d:.3g} at scale {scale:.3g})")
        print(f"{name}: {n} variables {'identical' if not diff else 'DIFFER: ' + '; '.join(diff)}"
              + (f" (skipped, wall-clock: {', '.join(sorted(set(skipped)))})" if skipped else ""))
        ok &= not diff
    return ok


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--skip", nargs="*", default=[], help="variables not to compare")
    args = p.parse_args()
    sys.exit(0 if compare(args.a, args.b, set(args.skip)) else 1)


if __name__ == "__main__":
    main()
