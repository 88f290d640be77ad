"""Timing study (the paper's section 3.1): FFT cost, GS iteration cost, throughput.

Everything is measured in one process, configurations interleaved round by
round, medians over repeats after a warm-up, so that machine noise hits every
configuration alike; ratios (speed-up, floor ratio) compare numbers from the
same run. Timing numbers are, by nature, not reproducible bit for bit.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import List

import numpy as np
import scipy.fft

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.fft import available_backends, fastest, fft_length, time_backends
from pipeline.figures import timing as figures
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline.reconstruct.gs import GerchbergSaxton

FFT_BACKENDS = ("numpy", "scipy", "ducc0", "mkl_fft", "pyfftw")
DTYPES = ("complex64", "complex128")
IMPLS = ("naive_numpy_complex128", "pipeline", "pipeline_exact")
PAPER = {"fft_ms": {"424": {"numpy": 7.1}, "448": {"numpy": 3.2}, "212": {"fftw": 0.64}},
         "machine": "SEAL control computer"}


@dataclass
class TimingConfig(StudyConfig):
    name: str = "timing"
    sizes: List[int] = field(default_factory=lambda: [212, 424, 448, 432])
    fft_repeats: int = 30          # interleaved rounds of FFT timing
    fft_calls: int = 5             # transforms per sample (amortises the timer)
    gs_repeats: int = 5            # interleaved rounds of GS timing
    gs_iterations: int = 20        # iterations per GS sample
    batches: List[int] = field(default_factory=lambda: [1, 8])
    throughput_seconds: float = 4.0  # per throughput measurement
    pupil_px: int = 106            # GS timing system (SEAL: 106 px, q = 4)
    batch_size: int = 1


def validate(cfg) -> None:
    s = cfg.study
    if not s.sizes or min(s.sizes) < 8:
        raise ValueError("study.sizes: needs FFT sizes >= 8")
    for key in ("fft_repeats", "fft_calls", "gs_repeats", "gs_iterations"):
        if s[key] < 1:
            raise ValueError(f"study.{key}: must be >= 1, got {s[key]}")
    if not s.batches or min(s.batches) < 1:
        raise ValueError("study.batches: needs batch sizes >= 1")
    if s.pupil_px < 8:
        raise ValueError(f"study.pupil_px: must be >= 8, got {s.pupil_px}")
    if s.throughput_seconds <= 0:
        raise ValueError("study.throughput_seconds: must be > 0")


def coords(cfg) -> dict:
    return {"run": np.arange(1), "size": np.asarray(cfg.study.sizes), "backend": np.asarray(FFT_BACKENDS),
            "dtype": np.asarray(DTYPES), "workers": np.asarray([1, 2]), "impl": np.asarray(IMPLS),
            "batch": np.asarray(cfg.study.batches), "threads": np.asarray([1, 2]),
            "mode": np.asarray(["one_core", "two_workers", "two_threads", "two_threads_batch8"])}


def variables(cfg) -> dict:
    return {
        "fft_ms": Variable(("size", "backend", "dtype", "workers"), np.float64, "ms",
                           "median time of one 2-D complex FFT (NaN: backend absent or no threads option)",
                           reproducible=False),
        "gs_iteration_ms": Variable(("impl", "batch", "threads"), np.float64, "ms",
                                    "median time of one GS iteration per batch call (all measurements)",
                                    reproducible=False),
        "throughput": Variable(("mode",), np.float64, "1/s",
                               "measurement-iterations per second of the pipeline GS, both cores busy or one",
                               reproducible=False),
        "gs_fft_size": Variable(("impl",), np.int64, "px", "FFT size of each implementation's GS loop"),
        "gs_backend": Variable(("impl",), np.int64, "", "FFT library of each implementation's GS loop, as an index "
                                                       "into backend (the fastest installed at its length, as "
                                                       "fft_backend=auto picks)", reproducible=False),
    }


def setup(cfg, cache):
    return None


# -- the paper's implementation style, kept as the baseline ----------------------
def naive_gs(image, pupil, mask, n_iter):
    """GS as the paper describes it: numpy.fft.fft2, complex128, angle and exp."""
    n, p = image.shape[-1], pupil.shape[-1]
    o = (n - p) // 2
    amp_d = np.sqrt(image / image.sum() * np.sum(pupil**2))
    a_p = np.zeros((n, n))
    a_p[o:o + p, o:o + p] = pupil
    phi_d = np.angle(np.fft.ifft2(np.fft.fft2(a_p) * mask))
    for _ in range(n_iter):
        psi_p = np.fft.ifft2(np.fft.fft2(amp_d * np.exp(1j * phi_d)) * np.conj(mask))
        phi_p = np.angle(psi_p)
        psi_d = np.fft.ifft2(np.fft.fft2(a_p * np.exp(1j * phi_p)) * mask)
        phi_d = np.angle(psi_d)
    return phi_p[o:o + p, o:o + p]


def _fft_callable(backend, dtype, workers, n):
    x = (np.random.default_rng(0).normal(size=(n, n)) + 0j).astype(dtype)
    if backend == "numpy":
        if workers != 1:
            return None
        return lambda: np.fft.fft2(x)
    if backend == "scipy":
        return lambda: scipy.fft.fft2(x, workers=workers, overwrite_x=True)
    if backend == "ducc0":
        if "ducc0" not in available_backends():
            return None
        import ducc0.fft

        return lambda: ducc0.fft.c2c(x, axes=(0, 1), out=x, nthreads=workers)
    if backend == "mkl_fft":
        if "mkl_fft" not in available_backends():
            return None
        from mkl_fft.interfaces import scipy_fft as mkl

        return lambda: mkl.fft2(x, workers=workers, overwrite_x=True)
    if backend == "pyfftw":
        try:
            import pyfftw
        except ImportError:
            return None
        a = pyfftw.empty_aligned((n, n), dtype=dtype)
        a[...] = x
        plan = pyfftw.FFTW(a, a, axes=(0, 1), threads=workers, flags=("FFTW_MEASURE",))
        return plan
    raise ValueError(backend)


def time_ffts(cfg) -> np.ndarray:
    s = cfg.study
    shape = (len(s.sizes), len(FFT_BACKENDS), len(DTYPES), 2)
    calls = {}
    for idx in np.ndindex(*shape):
        i, b, d, w = idx
        f = _fft_callable(FFT_BACKENDS[b], DTYPES[d], (1, 2)[w], int(s.sizes[i]))
        if f is not None:
            f()  # warm-up (plans, caches)
            calls[idx] = f
    samples = {k: [] for k in calls}
    for _ in range(int(s.fft_repeats)):
        for k, f in calls.items():
            t = time.perf_counter()
            for _ in range(int(s.fft_calls)):
                f()
            samples[k].append((time.perf_counter() - t) / int(s.fft_calls))
    out = np.full(shape, np.nan)
    for k, v in samples.items():
        out[k] = 1e3 * float(np.median(v))
    return out


def _seal_model(p, policy, threads, dtype=np.complex64, backend="auto"):
    return PyramidModel(circular_pupil(p), FocalMask.pyramid(1.2), n_fft=fft_length(p, 4.0, policy), dtype=dtype,
                        threads=threads, fft_backend=backend)


def gs_backends(cfg) -> dict:
    """``{impl: backend}``: each pipeline GS on the installed backend fastest at its FFT length (as auto picks)."""
    p = int(cfg.study.pupil_px)
    lengths = {impl: fft_length(p, 4.0, policy) for impl, policy in (("pipeline", "fast"), ("pipeline_exact", "exact"))}
    plan = fastest(time_backends(set(lengths.values()), repeats=3))
    return {impl: plan[str(n)] for impl, n in lengths.items()}


def time_gs(cfg, backends) -> np.ndarray:
    s = cfg.study
    k = int(s.gs_iterations)
    rng = np.random.default_rng(1)
    p = int(s.pupil_px)
    phase = rng.normal(size=(max(s.batches), p, p)) * 0.3
    runs = {}
    for t_i, threads in enumerate((1, 2)):
        for impl, policy in (("pipeline", "fast"), ("pipeline_exact", "exact")):
            model = _seal_model(p, policy, threads, backend=backends[impl])
            gs = GerchbergSaxton(model)
            images = model.image(phase)
            for b_i, b in enumerate(s.batches):
                runs[(IMPLS.index(impl), b_i, t_i)] = (lambda g=gs, im=images[:b]: g.reconstruct(im, n_iter=k))
    exact = _seal_model(p, "exact", 1, np.complex128)
    image0 = exact.image(phase[0])
    mask = exact.mask_field
    runs[(0, list(s.batches).index(1) if 1 in s.batches else 0, 0)] = lambda: naive_gs(image0, exact.pupil, mask, k)
    for f in runs.values():
        f()
    samples = {key: [] for key in runs}
    for _ in range(int(s.gs_repeats)):
        for key, f in runs.items():
            t = time.perf_counter()
            f()
            samples[key].append((time.perf_counter() - t) / k)
    out = np.full((len(IMPLS), len(s.batches), 2), np.nan)
    for key, v in samples.items():
        out[key] = 1e3 * float(np.median(v))
    return out


def throughput_worker(p: int, seconds: float, threads: int, batch: int, backend: str = "auto") -> None:
    """Child process: run pipeline GS for ``seconds``, print measurement-iterations per second."""
    model = _seal_model(p, "fast", threads, backend=backend)
    gs = GerchbergSaxton(model)
    images = model.image(np.random.default_rng(2).normal(size=(batch, p, p)) * 0.3)
    gs.reconstruct(images, n_iter=3)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        gs.reconstruct(images, n_iter=10)
        n += 10 * batch
    print(n / (time.perf_counter() - t0))


def _spawn(p, seconds, threads, batch, backend):
    code = (f"from studies.timing import throughput_worker; "
            f"throughput_worker({p}, {seconds}, {threads}, {batch}, {backend!r})")
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)


def measure_throughput(cfg, backend) -> np.ndarray:
    """Measurement-iterations per second: one process, two processes, two threads (batch 1 and 8)."""
    sec, p = float(cfg.study.throughput_seconds), int(cfg.study.pupil_px)

    def rate(procs):
        return sum(float(proc.communicate()[0].strip().splitlines()[-1]) for proc in procs)

    one = rate([_spawn(p, sec, 1, 1, backend)])
    two_workers = rate([_spawn(p, sec, 1, 1, backend), _spawn(p, sec, 1, 1, backend)])
    two_threads = rate([_spawn(p, sec, 2, 1, backend)])
    two_threads_b8 = rate([_spawn(p, sec, 2, 8, backend)])
    return np.array([one, two_workers, two_threads, two_threads_b8])


def compute(ctx, cfg, region, seeds) -> dict:
    p = int(cfg.study.pupil_px)
    sizes = [fft_length(p, 4.0, "exact"), fft_length(p, 4.0, "fast"), fft_length(p, 4.0, "exact")]
    backends = gs_backends(cfg)
    return {"fft_ms": time_ffts(cfg), "gs_iteration_ms": time_gs(cfg, backends),
            "throughput": measure_throughput(cfg, backends["pipeline"]), "gs_fft_size": np.asarray(sizes),
            "gs_backend": np.asarray([FFT_BACKENDS.index(b) for b in ("numpy", backends["pipeline"],
                                                                      backends["pipeline_exact"])])}


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def summary(ds) -> dict:
    fft = ds["fft_ms"]
    gsi = ds["gs_iteration_ms"]
    out = {"fft_ms": {}, "gs_iteration_ms": {}}
    for size in ds["size"].values:
        out["fft_ms"][str(int(size))] = {
            str(b): {str(d): {f"workers_{int(w)}": _num(fft.sel(size=size, backend=b, dtype=d, workers=w))
                              for w in ds["workers"].values} for d in ds["dtype"].values}
            for b in ds["backend"].values}
    for impl in ds["impl"].values:
        out["gs_iteration_ms"][str(impl)] = {
            f"batch_{int(b)}": {f"threads_{int(t)}": _num(gsi.sel(impl=impl, batch=b, threads=t))
                                for t in ds["threads"].values} for b in ds["batch"].values}
    naive = float(gsi.sel(impl="naive_numpy_complex128", batch=1, threads=1))
    best = float(gsi.sel(impl="pipeline", batch=1, threads=1))
    exact = float(gsi.sel(impl="pipeline_exact", batch=1, threads=1))
    out["speedup_vs_naive"] = {"pipeline_fast": _num(naive / best), "pipeline_exact": _num(naive / exact)}
    n_of = {str(i): int(n) for i, n in zip(ds["impl"].values, ds["gs_fft_size"].values)}
    floor = {}
    for impl in ("pipeline", "pipeline_exact"):
        n = n_of[impl]
        if n in ds["size"].values:
            best_fft = float(fft.sel(size=n, dtype="complex64", workers=1).min(skipna=True))
            floor[impl] = _num(float(gsi.sel(impl=impl, batch=1, threads=1)) / (4 * best_fft))
    out["floor_ratio"] = floor.get("pipeline")
    out["floor_ratio_exact"] = floor.get("pipeline_exact")
    tp = {str(m): _num(ds["throughput"].sel(mode=m)) for m in ds["mode"].values}
    two = max(("two_workers", "two_threads", "two_threads_batch8"), key=lambda m: tp[m] or 0)
    out["throughput_iter_per_s"] = {"one_core": tp["one_core"], "two_cores": tp[two], "two_cores_by": two,
                                    "two_core_ratio": _num(tp[two] / tp["one_core"]) if tp["one_core"] else None,
                                    "all": tp}
    lib = {str(i): str(ds["backend"].values[int(b)]) for i, b in zip(ds["impl"].values, ds["gs_backend"].values)}
    out["policy"] = {"pipeline": f"fft_size=fast (n_fft={n_of['pipeline']}), complex64, "
                                 f"pruned pupil-plane FFTs, in-place projections, {lib['pipeline']} (fastest here)",
                     "pipeline_exact": f"fft_size=exact (n_fft={n_of['pipeline_exact']}), "
                                       f"{lib['pipeline_exact']}, otherwise the same",
                     "naive_numpy_complex128": f"numpy.fft.fft2, complex128, angle/exp (n_fft={n_of['pipeline_exact']})"}
    out["machine"] = {"cpu": ds.attrs.get("cpu", "unknown"), "cores": ds.attrs.get("cores")}
    out["paper"] = PAPER
    return out


def _num(v):
    v = float(v)
    return round(v, 4) if np.isfinite(v) else None


STUDY = Study(name="timing", schema=TimingConfig, coords=coords, case_dims=("run",), batch_dim="run",
              variables=variables, setup=setup, compute=compute, summary=summary, figures=figures.make,
              validate=validate,
              attrs={"cpu": _cpu_model(), "cores": os.cpu_count()})
