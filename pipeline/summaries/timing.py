"""The ``timing`` study's ``summary.json``, from its stored Dataset."""

from __future__ import annotations

import json

import numpy as np

from pipeline.claims.timing import PAPER
from pipeline.rounding import rounded
from pipeline.timers import GS_IMPLS as IMPLS
from pipeline.timers import GS_POLICIES as POLICIES


def summary(ds) -> dict:
    fft = ds["fft_ms"]
    gsi = ds["gs_iteration_ms"]
    out = {"fft_ms": {}, "gs_iteration_ms": {}}
    for size in ds["size"].values:
        out["fft_ms"][str(int(size))] = {
            str(b): {str(d): {f"workers_{int(w)}": rounded(fft.sel(size=size, backend=b, dtype=d, workers=w))
                              for w in ds["workers"].values} for d in ds["dtype"].values}
            for b in ds["backend"].values}
    for impl in ds["impl"].values:
        out["gs_iteration_ms"][str(impl)] = {
            f"batch_{int(b)}": {f"threads_{int(t)}": rounded(gsi.sel(impl=impl, batch=b, threads=t))
                                for t in ds["threads"].values} for b in ds["batch"].values}
    naive = float(gsi.sel(impl="naive_numpy_complex128", batch=1, threads=1))
    best = float(gsi.sel(impl="pipeline", batch=1, threads=1))
    exact = float(gsi.sel(impl="pipeline_exact", batch=1, threads=1))
    out["speedup_vs_naive"] = {"pipeline_fast": rounded(naive / best), "pipeline_exact": rounded(naive / exact)}
    n_of = {str(i): int(n) for i, n in zip(ds["impl"].values, ds["gs_fft_size"].values)}
    floor = {}
    for impl in ("pipeline", "pipeline_exact"):
        n = n_of[impl]
        if n in ds["size"].values:
            best_fft = float(fft.sel(size=n, dtype="complex64", workers=1).min(skipna=True))
            floor[impl] = rounded(float(gsi.sel(impl=impl, batch=1, threads=1)) / (4 * best_fft))
    out["floor_ratio"] = floor.get("pipeline")
    out["floor_ratio_exact"] = floor.get("pipeline_exact")
    tp = {str(m): rounded(ds["throughput"].sel(mode=m)) for m in ds["mode"].values}
    two = max(("two_workers", "two_threads", "two_threads_batch8"), key=lambda m: tp[m] or 0)
    out["throughput_iter_per_s"] = {"one_core": tp["one_core"], "two_cores": tp[two], "two_cores_by": two,
                                    "two_core_ratio": rounded(tp[two] / tp["one_core"]) if tp["one_core"] else None,
                                    "all": tp}
    lib = {str(i): str(ds["backend"].values[int(b)]) for i, b in zip(ds["impl"].values, ds["gs_backend"].values)}
    kern = ds.attrs.get("gs_kernels", "numpy")
    out["fft_plan"] = {"fft_backend": ds.attrs.get("fft_backend", "auto"),
                       "plan": json.loads(ds.attrs.get("fft_plan") or "{}"),
                       "gs": {impl: {"n_fft": n_of[impl], "backend": lib[impl]} for impl in IMPLS[1:]}}
    out["gs_kernels"] = kern
    by = ds["gs_backend_iteration_ms"]
    out["gs_backend_iteration_ms"] = {
        f"{policy} (n_fft={n_of[impl]})": {
            str(b): {str(k): rounded(by.sel(policy=policy, backend=b, kernels=k)) for k in ds["kernels"].values}
            for b in ds["backend"].values if np.isfinite(by.sel(policy=policy, backend=b)).any()}
        for impl, policy in zip(IMPLS[1:], POLICIES)}
    out["gpu_check"] = "not run: this study times the CPU; the GPU check is benchmarks/gpu_check.py (CuPy)"
    out["policy"] = {"pipeline": f"fft_size=fast (n_fft={n_of['pipeline']}), complex64, "
                                 f"pruned pupil-plane FFTs, {kern} kernels for the elementwise steps, "
                                 f"{lib['pipeline']} (the campaign's plan at n_fft={n_of['pipeline']})",
                     "pipeline_exact": f"fft_size=exact (n_fft={n_of['pipeline_exact']}), "
                                       f"{lib['pipeline_exact']}, otherwise the same",
                     "naive_numpy_complex128": f"numpy.fft.fft2, complex128, angle/exp (n_fft={n_of['pipeline_exact']})"}
    out["machine"] = {"cpu": ds.attrs.get("cpu", "unknown"), "cores": ds.attrs.get("cores")}
    out["paper"] = PAPER
    return out


