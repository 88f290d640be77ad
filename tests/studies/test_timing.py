"""The timing study: its contract at smoke scale, and its naive baseline against the pipeline GS."""

import json

import numpy as np
import xarray as xr

from pipeline.campaign import engine, store
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.timers import naive_gs
from studies import run as run_study


def test_naive_baseline_is_the_same_algorithm_as_the_pipeline():
    """The paper-style loop (fft2, angle/exp, complex128) and the optimised engine agree to round-off."""
    model = PyramidModel(circular_pupil(24), FocalMask.pyramid(1.2), 4, dtype=np.complex128, fft_backend="scipy")
    phase = np.random.default_rng(3).normal(size=(24, 24)) * 0.4 * model.pupil
    image = model.image(phase)
    a = naive_gs(image, model.pupil, model.mask_field, 15)
    b = GerchbergSaxton(model).reconstruct(image, n_iter=15)
    inside = model.pupil > 0
    d = np.angle(np.exp(1j * (a - b)))[inside]
    assert np.abs(d - d.mean()).max() < 1e-8


def test_timing_smoke_contract(make_cfg, tmp_path):
    # The campaign's plan says scipy at the smoke GS's length (96, below what auto times, where it would
    # take its default): the pipeline GS must run on what the plan says, not on a choice of its own.
    cfg = make_cfg("study=timing", "scale=smoke", f"results_dir={tmp_path}", "progress=false")
    cfg.system.fft_plan = {96: "scipy"}
    run_study(cfg)
    ds = xr.open_zarr(str(tmp_path / "data.zarr"), consolidated=store.CONSOLIDATED).load()
    assert ds["fft_ms"].dims == ("size", "backend", "dtype", "workers")
    assert ds["gs_iteration_ms"].dims == ("impl", "batch", "threads")
    assert {"numpy", "scipy", "ducc0", "mkl_fft", "pyfftw"} == set(ds["backend"].values)
    from pipeline import kernels
    from pipeline.fft import available_backends

    libs = [str(ds["backend"].values[int(i)]) for i in ds["gs_backend"].values]
    assert libs == ["numpy", "scipy", "scipy"], libs
    # Beside it, the iteration on every installed library with each kernel implementation.
    by = ds["gs_backend_iteration_ms"]
    assert by.dims == ("policy", "backend", "kernels")
    for b in ds["backend"].values:
        for k in ds["kernels"].values:
            ok = b in available_backends() and k in kernels.available()
            assert bool(np.all(np.isfinite(by.sel(backend=b, kernels=k)))) == ok, (b, k)
    assert {"naive_numpy_complex128", "pipeline"} <= set(ds["impl"].values)
    scipy_ms = ds["fft_ms"].sel(backend="scipy").values
    assert np.all(np.isfinite(scipy_ms)) and np.all(scipy_ms > 0)
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("fft_ms", "gs_iteration_ms", "speedup_vs_naive", "floor_ratio", "throughput_iter_per_s",
                "machine", "paper"):
        assert key in s, key
    assert s["speedup_vs_naive"]["pipeline_exact"] > 1
    assert s["throughput_iter_per_s"]["one_core"] > 0 and s["throughput_iter_per_s"]["two_cores"] > 0
    assert s["paper"]["fft_ms"]["424"]["numpy"] == 7.1
    assert libs[1] in s["policy"]["pipeline"]
    assert s["fft_plan"]["plan"] == {"96": "scipy"} and s["fft_plan"]["gs"]["pipeline"] == {"n_fft": 96,
                                                                                               "backend": "scipy"}
    assert s["gs_kernels"] == kernels.kernels().name
    assert set(s["gs_backend_iteration_ms"]["fast (n_fft=96)"]) == set(available_backends())
    assert s["gpu_check"].startswith("not run")
