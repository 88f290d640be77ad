"""The engine's fixed costs per run: writing batches into the store, and reading it back for the summary.

    python benchmarks/engine_overhead.py [--screens 48] [--repeats 3]

On the store of the suite's long smoke campaign (``study=convergence
scale=smoke``, ``--screens`` screens per D/r0, one case a batch: 96 batches at
48), alternated in one process:

* writing every batch with ``store.write_region`` as the engine did before
  (each call opens the group and every array: their metadata read each time)
  and as it does now (``opened``: the arrays opened once a run);
* reading the finished store whole, as ``engine.finish`` does, with dask's
  default scheduler while a LocalCluster client is open (tasks on the
  workers: what the engine did) and with ``scheduler="synchronous"`` (now).

Prints the median seconds of each and their ratio. The values written are
random arrays of each variable's shape: the cost is the store's, not the
physics'.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _config(screens: int):
    from hydra import compose, initialize_config_module

    from pipeline.config import register
    from studies import REGISTRY

    register(REGISTRY.values())
    with initialize_config_module(config_module="conf", version_base="1.3"):
        return compose(config_name="config", overrides=[
            "study=convergence", "scale=smoke", f"study.n_screens={screens}",
            "study.record_at=[1,2,5,10,20,50,100]"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--screens", type=int, default=48)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()

    from dask.distributed import Client, LocalCluster

    from pipeline.campaign import engine, store
    from studies import REGISTRY

    cfg = _config(a.screens)
    g = REGISTRY["convergence"].layout(cfg)[""]
    regions = engine.batches(g.coords, g.case_dims, g.batch_dim, 1)
    dims_of = {k: v.dims for k, v in g.variables.items()}
    rng = np.random.default_rng(0)
    root = Path(tempfile.mkdtemp(prefix="engine-overhead-"))
    try:
        template = root / "template.zarr"
        store.create(template, g.coords, g.variables, g.case_dims, g.batch_dim, 1, {"study": "convergence"})
        shapes = {k: tuple(len(g.coords[d]) for d in dims) for k, dims in dims_of.items()}

        def values_of(region):
            return {k: rng.normal(size=tuple(len(range(*region[d].indices(n))) if d in region else n
                                             for d, n in zip(dims_of[k], shapes[k]))).astype(np.float32)
                    for k in dims_of}

        batches = [(r, values_of(r)) for r in regions]

        def write(cached: bool) -> Path:
            path = root / f"run-{time.perf_counter_ns()}.zarr"
            shutil.copytree(template, path)
            opened = {} if cached else None
            for region, values in batches:
                store.write_region(path, region, values, dims_of, g.case_dims, "", opened)
            return path

        times = {"reopened": [], "opened once": []}
        last = None
        for _ in range(a.repeats):
            for name, cached in (("reopened", False), ("opened once", True)):
                t0 = time.perf_counter()
                path = write(cached)
                times[name].append(time.perf_counter() - t0)
                if last is not None:
                    a_, b_ = store.open_dataset(last).load(), store.open_dataset(path).load()
                    assert all(np.array_equal(a_[k].values, b_[k].values, equal_nan=True) for k in dims_of)
                last = path
        med = {k: float(np.median(v)) for k, v in times.items()}
        print(f"write {len(batches)} batches: reopened {med['reopened']:.2f} s, opened once "
              f"{med['opened once']:.2f} s, ratio {med['reopened'] / med['opened once']:.2f}")

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster):
            reads = {"on the workers": [], "synchronous": []}
            for _ in range(a.repeats):
                for name, kw in (("on the workers", {}), ("synchronous", {"scheduler": "synchronous"})):
                    t0 = time.perf_counter()
                    store.open_dataset(last).load(**kw)
                    reads[name].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) for k, v in reads.items()}
        print(f"read the store whole: on the workers {med['on the workers']:.2f} s, synchronous "
              f"{med['synchronous']:.2f} s, ratio {med['on the workers'] / med['synchronous']:.1f}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
