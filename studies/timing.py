"""Timing study (the paper's section 3.1): FFT cost, GS iteration cost, throughput.

The timers are :mod:`pipeline.timers` (configurations interleaved round by
round, medians after a warm-up); ratios (speed-up, floor ratio) compare
numbers from the same run. The model timed is the ``system``'s sensor
(``system.q``, ``system.mask``) at ``study.pupil_px``. The pipeline's GS runs
on the FFT library the campaign's plan picks at its length (``system.fft_plan``
of ``fft_backend=auto``, as every study gets it, or the pinned backend) with
the default elementwise kernels; beside it, the same iteration on every
installed library with each kernel implementation. Timing numbers are, by
nature, not reproducible bit for bit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import List

import numpy as np

from pipeline.campaign.study import Study, Variable
from pipeline.config import StudyConfig
from pipeline.fft import FFT2, fft_length, resolve_backend
from pipeline.figures import timing as figures
from pipeline import kernels as gs_kernels
from pipeline.system import plain_config
from pipeline.timers import FFT_LIBRARIES as FFT_BACKENDS
from pipeline.timers import GS_IMPLS as IMPLS
from pipeline.timers import GS_KERNELS as KERNELS
from pipeline.timers import GS_POLICIES as POLICIES
from pipeline.timers import cpu_model, measure_throughput, time_fft_table, time_gs_table
from pipeline.claims.timing import CLAIMS, PAPER
from pipeline.summaries.timing import summary
from studies.fft_plan import study_hooks

DTYPES = ("complex64", "complex128")


@dataclass
class TimingConfig(StudyConfig):
    name: str = "timing"
    sizes: List[int] = field(default_factory=lambda: [212, 424, 448, 432])   # FFT lengths timed
    fft_repeats: int = 30          # interleaved rounds of FFT timing
    fft_calls: int = 5             # transforms per sample (amortises the timer)
    gs_repeats: int = 5            # interleaved rounds of GS timing
    gs_iterations: int = 20        # iterations per GS sample
    batches: List[int] = field(default_factory=lambda: [1, 8])   # GS batch sizes timed (measurements per call)
    throughput_seconds: float = 4.0  # seconds per throughput measurement
    pupil_px: int = 106            # pixels across the pupil of the timed GS model (SEAL: 106)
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
    if not s.throughput_seconds > 0:
        raise ValueError("study.throughput_seconds: must be > 0")


def coords(cfg) -> dict:
    return {"run": np.arange(1), "size": np.asarray(cfg.study.sizes), "backend": np.asarray(FFT_BACKENDS),
            "dtype": np.asarray(DTYPES), "workers": np.asarray([1, 2]), "impl": np.asarray(IMPLS),
            "batch": np.asarray(cfg.study.batches), "threads": np.asarray([1, 2]),
            "mode": np.asarray(["one_core", "two_workers", "two_threads", "two_threads_batch8"]),
            "policy": np.asarray(POLICIES), "kernels": np.asarray(KERNELS)}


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
                                                       "into backend (the campaign's plan at its length)",
                               reproducible=False),
        "gs_backend_iteration_ms": Variable(("policy", "backend", "kernels"), np.float64, "ms",
                                            "median time of one GS iteration (one frame, one thread) on each FFT "
                                            "library and kernel implementation (NaN: not installed)",
                                            reproducible=False),
    }


def setup(cfg, cache):
    return None


def _model_args(cfg) -> tuple:
    return float(cfg.system.q), plain_config(cfg.system.mask)


def fft_lengths(cfg) -> dict:
    """``{impl: n}``: the FFT length of each pipeline GS (what the plan hook resolves)."""
    p, (q, _) = int(cfg.study.pupil_px), _model_args(cfg)
    return {impl: fft_length(p, q, policy) for impl, policy in zip(IMPLS[1:], POLICIES)}


def gs_backends(cfg) -> dict:
    """``{impl: backend}``: the library the campaign's plan runs each pipeline GS's length on.

    ``system.fft_plan`` (resolved by the driver for ``fft_backend=auto``: the
    plan hook times the GS transforms at these lengths) or the pinned
    ``system.fft_backend``; a length the plan does not hold gets auto's default.
    """
    backend = cfg.system.fft_backend
    plan = {str(k): str(v) for k, v in (cfg.system.get("fft_plan") or {}).items()} if backend == "auto" else backend
    return {impl: FFT2(resolve_backend(plan, n)).backend for impl, n in fft_lengths(cfg).items()}


def compute(ctx, cfg, region, seeds) -> dict:
    p, (q, _), s = int(cfg.study.pupil_px), _model_args(cfg), cfg.study
    sizes = [fft_length(p, q, "exact"), fft_length(p, q, "fast"), fft_length(p, q, "exact")]
    backends = gs_backends(cfg)
    fft_ms = time_fft_table(list(s.sizes), list(DTYPES), (1, 2), int(s.fft_repeats), int(s.fft_calls))
    q, mask = _model_args(cfg)
    by_impl, by_backend = time_gs_table(p, q, mask, int(s.gs_iterations), int(s.gs_repeats), list(s.batches),
                                        backends)
    return {"fft_ms": fft_ms, "gs_iteration_ms": by_impl, "gs_backend_iteration_ms": by_backend,
            "throughput": measure_throughput(p, float(s.throughput_seconds), backends["pipeline"], q, mask),
            "gs_fft_size": np.asarray(sizes),
            "gs_backend": np.asarray([FFT_BACKENDS.index(b) for b in ("numpy", backends["pipeline"],
                                                                      backends["pipeline_exact"])])}


STUDY = Study(name="timing", schema=TimingConfig, coords=coords, case_dims=("run",), batch_dim="run",
              variables=variables, setup=setup, compute=compute, summary=summary, figures=figures.make,
              validate=validate,
              attrs={"cpu": cpu_model(), "cores": os.cpu_count(), "gs_kernels": gs_kernels.kernels().name},
              coord_attrs={"mode": {"description": "how the two cores are used (throughput)"}},
              paper=PAPER, claims=CLAIMS, **study_hooks(fft_lengths))
