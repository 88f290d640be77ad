"""Figures of the timing study: FFT time against size per backend; GS iteration time per implementation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import plt, save


def make(ds, folder: Path) -> list[Path]:
    return fft_times(ds, folder) + gs_times(ds, folder)


def fft_times(ds, folder: Path) -> list[Path]:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    sizes = ds["size"].values
    order = np.argsort(sizes)
    for ax, dtype in zip(axes, ds["dtype"].values):
        for k, b in enumerate(ds["backend"].values):
            for w, ls in zip(ds["workers"].values, ("-", ":")):
                v = ds["fft_ms"].sel(backend=b, dtype=dtype, workers=w).values[order]
                if np.all(np.isnan(v)):
                    continue
                ax.plot(sizes[order], v, ls, marker="o", color=f"C{k}", label=f"{b}, {int(w)} thread(s)")
        ax.set_title(str(dtype))
        ax.set_xlabel("FFT size N (N x N)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].plot([424, 448], [7.1, 3.2], "k*", ms=10, label="paper, numpy (SEAL computer)")
    axes[0].plot([212], [0.64], "kx", ms=10, label="paper, FFTW 212")
    axes[0].set_ylabel("ms per 2-D FFT")
    axes[0].legend(fontsize=7)
    return save(fig, folder, "timing_fft")


def gs_times(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(7, 4))
    labels, values = [], []
    for impl in ds["impl"].values:
        for b in ds["batch"].values:
            for t in ds["threads"].values:
                v = float(ds["gs_iteration_ms"].sel(impl=impl, batch=b, threads=t))
                if np.isfinite(v):
                    labels.append(f"{impl}\nbatch {int(b)}, {int(t)} thr")
                    values.append(v / b)
    ax.barh(range(len(values)), values, color="C0")
    ax.set_yticks(range(len(values)), labels, fontsize=7)
    ax.set_xlabel("ms per GS iteration per measurement")
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    return save(fig, folder, "timing_gs")
