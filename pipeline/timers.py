"""Timers of the FFT and of GS (the paper's section 3.1), and the paper's own GS as the baseline (pure: no I/O).

Every timer interleaves its configurations round by round and reports
medians over rounds after a warm-up, so that machine noise hits every
configuration alike; compare numbers from one run only (ratios).
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time

import numpy as np
import scipy.fft

from pipeline import kernels as gs_kernels
from pipeline.fft import available_backends, fft_length
from pipeline.optics.mask import build_mask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton

#: FFT libraries the table times (more than the models run: numpy is the paper's, pyfftw FFTW's).
FFT_LIBRARIES = ("numpy", "scipy", "ducc0", "mkl_fft", "pyfftw")
#: The GS implementations timed: the paper's NumPy GS, the pipeline's at each FFT length policy.
GS_IMPLS = ("naive_numpy_complex128", "pipeline", "pipeline_exact")
#: ``system.fft_size`` of the pipeline and pipeline_exact GS.
GS_POLICIES = ("fast", "exact")
#: The GS iteration's elementwise steps (:mod:`pipeline.kernels`).
GS_KERNELS = ("numba", "numpy")


# -- the paper's implementation style, kept as the baseline ----------------------
def naive_gs(image, pupil, mask, n_iter):
    """GS as the paper describes it: numpy.fft.fft2, complex128, angle and exp.

    ``image`` (n, n) detector intensity, ``pupil`` (p, p) amplitude, ``mask`` (n, n) focal mask
    (FFT order); returns the pupil phase [rad] after ``n_iter`` iterations.
    """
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


def fft_callable(backend: str, dtype, workers: int, n: int):
    """A call of one (n, n) complex FFT of ``backend`` with ``workers`` threads; None where it cannot run."""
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


def time_fft_table(sizes, dtypes, workers=(1, 2), repeats: int = 30, calls: int = 5) -> np.ndarray:
    """Median ms of one 2-D complex FFT, shape (size, :data:`FFT_LIBRARIES`, dtype, workers); NaN where absent."""
    shape = (len(sizes), len(FFT_LIBRARIES), len(dtypes), len(workers))
    runs = {}
    for idx in np.ndindex(*shape):
        i, b, d, w = idx
        f = fft_callable(FFT_LIBRARIES[b], dtypes[d], workers[w], int(sizes[i]))
        if f is not None:
            f()  # warm-up (plans, caches)
            runs[idx] = f
    samples = {k: [] for k in runs}
    for _ in range(int(repeats)):
        for k, f in runs.items():
            t = time.perf_counter()
            for _ in range(int(calls)):
                f()
            samples[k].append((time.perf_counter() - t) / int(calls))
    out = np.full(shape, np.nan)
    for k, v in samples.items():
        out[k] = 1e3 * float(np.median(v))
    return out


def time_calls(runs: dict, repeats: int, per_call: int = 1) -> dict:
    """``{key: median ms per unit}`` of callables ``runs``, interleaved over ``repeats`` rounds after a warm-up.

    ``per_call`` units (e.g. GS iterations) are done by each call.
    """
    for f in runs.values():
        f()
    samples = {key: [] for key in runs}
    for _ in range(int(repeats)):
        for key, f in runs.items():
            t = time.perf_counter()
            f()
            samples[key].append((time.perf_counter() - t) / per_call)
    return {key: 1e3 * float(np.median(v)) for key, v in samples.items()}


def timing_model(pupil_px: int, q: float, mask: dict, fft_size: str, threads: int = 1, dtype=np.complex64,
                 backend="auto") -> FourierFilterModel:
    """The sensor model a timing runs: a ``pupil_px`` circular pupil, ``mask`` (a ``system.mask`` mapping)."""
    return FourierFilterModel(circular_pupil(pupil_px), build_mask(mask), n_fft=fft_length(pupil_px, q, fft_size),
                              dtype=dtype, threads=threads, fft_backend=backend)


def throughput_worker(p: int, seconds: float, threads: int, batch: int, backend: str = "auto", q: float = 4.0,
                      mask: str = '{"kind": "pyramid", "separation": 1.2}') -> None:
    """Child process: run GS for ``seconds``, print measurement-iterations per second (``mask`` as JSON)."""
    model = timing_model(p, q, json.loads(mask), "fast", threads, backend=backend)
    gs = GerchbergSaxton(model)
    images = model.image(np.random.default_rng(2).normal(size=(batch, p, p)) * 0.3)
    gs.reconstruct(images, n_iter=3)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        gs.reconstruct(images, n_iter=10)
        n += 10 * batch
    print(n / (time.perf_counter() - t0))


def time_gs_table(p: int, q: float, mask: dict, iterations: int, repeats: int, batches: list,
                  backends: dict) -> tuple[np.ndarray, np.ndarray]:
    """Median ms of one GS iteration, interleaved: (impl, batch, threads) of :data:`GS_IMPLS` (the pipeline's on
    ``backends[impl]``, the FFT library its length runs on) and (policy, backend, kernels) of one frame, one
    thread, on every installed library and kernel set (NaN: not installed). ``p`` px across the pupil, ``q``
    samples per lambda/D, ``mask`` a ``system.mask`` mapping, ``iterations`` per sample."""
    k = int(iterations)
    phase = np.random.default_rng(1).normal(size=(max(batches), p, p)) * 0.3
    runs = {}
    for t_i, threads in enumerate((1, 2)):
        for impl, policy in zip(GS_IMPLS[1:], GS_POLICIES):
            model = timing_model(p, q, mask, policy, threads, backend=backends[impl])
            gs = GerchbergSaxton(model)
            images = model.image(phase)
            for b_i, b in enumerate(batches):
                runs[("impl", GS_IMPLS.index(impl), b_i, t_i)] = (
                    lambda g=gs, im=images[:b]: g.reconstruct(im, n_iter=k))
    for i, policy in enumerate(GS_POLICIES):
        for j, backend in enumerate(FFT_LIBRARIES):
            if backend not in available_backends():
                continue
            model = timing_model(p, q, mask, policy, 1, backend=backend)
            image = model.image(phase[0])
            for m, name in enumerate(GS_KERNELS):
                if name in gs_kernels.available():
                    gs = GerchbergSaxton(model, kernels=name)
                    runs[("backend", i, j, m)] = (lambda g=gs, im=image: g.reconstruct(im, n_iter=k))
    exact = timing_model(p, q, mask, "exact", 1, np.complex128)
    image0 = exact.image(phase[0])
    runs[("impl", 0, list(batches).index(1) if 1 in batches else 0, 0)] = \
        lambda: naive_gs(image0, exact.pupil, exact.mask_field, k)
    by_impl = np.full((len(GS_IMPLS), len(batches), 2), np.nan)
    by_backend = np.full((len(GS_POLICIES), len(FFT_LIBRARIES), len(GS_KERNELS)), np.nan)
    for key, ms in time_calls(runs, int(repeats), per_call=k).items():
        (by_impl if key[0] == "impl" else by_backend)[key[1:]] = ms
    return by_impl, by_backend


def measure_throughput(p: int, seconds: float, backend: str, q: float, mask: dict) -> np.ndarray:
    """Measurement-iterations per second of GS (``p``, ``q``, ``mask`` as :func:`time_gs_table`), each rate over
    ``seconds`` in child processes: one process, two processes, two threads (batch 1 and 8)."""
    def rate(procs):
        return sum(float(proc.communicate()[0].strip().splitlines()[-1]) for proc in procs)

    def spawn(threads, batch):
        code = (f"from pipeline.timers import throughput_worker; "
                f"throughput_worker({p}, {seconds}, {threads}, {batch}, {backend!r}, {q!r}, {json.dumps(mask)!r})")
        return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)

    one = rate([spawn(1, 1)])
    two_workers = rate([spawn(1, 1), spawn(1, 1)])
    two_threads = rate([spawn(2, 1)])
    two_threads_b8 = rate([spawn(2, 8)])
    return np.array([one, two_workers, two_threads, two_threads_b8])


def cpu_model() -> str:
    """This machine's CPU, as ``/proc/cpuinfo`` names it."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
