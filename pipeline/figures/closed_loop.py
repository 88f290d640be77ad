"""Figures of the closed-loop study (paper: SEAL_psfs), from the store alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.figures.common import masked, plt, save

LABELS = {"linear": "linear (zonal)", "gs": "GS", "gs_warm": "GS, warm start", "fgs": "f-GS"}


def make(ds, folder: Path) -> list[Path]:
    out = psfs(ds, folder) + convergence(ds, folder) + iterations(ds, folder) + registration(ds, folder)
    return out + (saturation(ds, folder) if "saturated_actuators" in ds else [])


def _report_step(ds) -> int:
    return int(yaml.safe_load(ds.attrs["config"])["study"]["report_step"])


def _log_image(ax, img, title, extent, vmin=1e-5):
    im = ax.imshow(np.log10(np.clip(img, vmin, None)), origin="lower", cmap="inferno", vmin=np.log10(vmin), vmax=0,
                   extent=extent)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("lambda/D", fontsize=8)
    return im


def _log_axis(ax):
    from matplotlib.ticker import LogFormatter   # with pyplot, on first use (pipeline.figures.common)

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=False))
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.5)))


def psfs(ds, folder: Path) -> list[Path]:
    """The paper's four panels: best flat, uncorrected, GS and linear after the report step (screen 0)."""
    k = _report_step(ds)
    fx, fy = ds["fx"].values, ds["fy"].values
    extent = (fx[0], fx[-1], fy[0], fy[-1])
    ctrl = [str(c) for c in ds["controller"].values]
    panels = [("best flat", ds["psf_best_flat"].values / ds["psf_best_flat"].values.max()),
              ("uncorrected", ds["psf"].sel(controller=ctrl[0], step=0).values)]
    for c in [c for c in ("gs", "linear") if c in ctrl] + [c for c in ctrl if c not in ("gs", "linear")]:
        sr = float(ds["strehl"].sel(controller=c, step=k, screen=0))
        panels.append((f"{LABELS.get(c, c)}, {k} steps (SR {sr:.2f})", ds["psf"].sel(controller=c, step=k).values))
    n = len(panels)
    cols = 2 if n <= 4 else 3
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.2 * rows), squeeze=False)
    for ax, (title, img) in zip(axes.ravel(), panels):
        im = _log_image(ax, img, title, extent)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.7, label="log10 (unaberrated peak = 1)")
    return save(fig, folder, "closed_loop_psfs")


def convergence(ds, folder: Path) -> list[Path]:
    """Residual rms and Strehl against step, median and range over screens, per controller."""
    steps = ds["step"].values
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, c in enumerate(ds["controller"].values):
        for ax, var in ((a1, "residual_rms"), (a2, "strehl")):
            v = ds[var].sel(controller=c)
            ax.plot(steps, v.median("screen").values, "-o", ms=2.5, color=f"C{i}", label=LABELS.get(str(c), c))
            ax.fill_between(steps, v.min("screen").values, v.max("screen").values, color=f"C{i}", alpha=0.15, lw=0)
    a1.axhline(float(ds["fitting_rms"].median()), color="k", ls=":", lw=1, label="DM fitting limit")
    a1.axvline(_report_step(ds), color="grey", ls="--", lw=0.8)
    a2.axvline(_report_step(ds), color="grey", ls="--", lw=0.8)
    _log_axis(a1)
    a1.set_ylabel("residual (rad rms)")
    a2.set_ylabel("Strehl ratio (focal camera)")
    a2.set_ylim(0, 1)
    for ax in (a1, a2):
        ax.set_xlabel("loop step")
        ax.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle(f"{ds.sizes['screen']} static screen(s), median and range", fontsize=10)
    return save(fig, folder, "closed_loop_convergence")


def iterations(ds, folder: Path) -> list[Path]:
    """Residual against the GS iterations spent so far, per GS controller (screens' median)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for i, c in enumerate(ds["controller"].values):
        if str(c) == "linear":
            continue
        spent = np.cumsum(ds["gs_iterations"].sel(controller=c).values)
        ax.plot(spent, ds["residual_rms"].sel(controller=c).median("screen").values, "-o", ms=2.5, color=f"C{i}",
                label=LABELS.get(str(c), c))
    target = float(yaml.safe_load(ds.attrs["config"])["study"]["target_rms"])
    ax.axhline(target, color="grey", ls="--", lw=0.8, label=f"{target:g} rad")
    ax.axhline(float(ds["fitting_rms"].median()), color="k", ls=":", lw=1, label="DM fitting limit")
    _log_axis(ax)
    ax.set_xlabel("GS iterations spent (cumulative)")
    ax.set_ylabel("residual (rad rms, median)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "closed_loop_iterations")


def registration(ds, folder: Path) -> list[Path]:
    """The registration maps: measured central influence and waffle, and the registered influence."""
    maps = [("central actuator (GS)", ds["influence_measured"].values),
            ("registered Gaussian", ds["influence_registered"].values),
            ("waffle (GS)", ds["waffle_measured"].values)]
    sup = ds["influence_measured"].values != 0
    x = ds["x"].values
    pitch = float(ds["dm_registered"].sel(dm_param="pitch"))
    zoom = np.abs(x) <= 4 * pitch                   # the influence maps: +-4 pitches around the centre
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.4))
    for k, (ax, (title, m)) in enumerate(zip(axes, maps)):
        v = np.nanmax(np.abs(m))
        img, s = (m, sup) if k == 2 else (m[np.ix_(zoom, zoom)], sup[np.ix_(zoom, zoom)])
        ax.imshow(masked(img, s), origin="lower", cmap="RdBu_r", vmin=-v, vmax=v)
        ax.set_title(title + ("" if k == 2 else ", +-4 pitches"), fontsize=9)
        ax.axis("off")
    err = float(ds["registration_offset_error"])
    pitch = float(ds["dm_registered"].sel(dm_param="pitch") / ds["dm_true"].sel(dm_param="pitch")) - 1
    fig.suptitle(f"registration: pitch error {100 * pitch:+.2f} %, central offset error {err:.3f} pitch", fontsize=10)
    return save(fig, folder, "closed_loop_registration")


def saturation(ds, folder: Path) -> list[Path]:
    """Actuators at the stroke's limit against step, per controller (screens' median and range)."""
    steps = ds["step"].values
    stroke = yaml.safe_load(ds.attrs["config"])["study"]["dm"].get("stroke")
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for i, c in enumerate(ds["controller"].values):
        v = ds["saturated_actuators"].sel(controller=c)
        ax.plot(steps, v.median("screen").values, "-o", ms=2.5, color=f"C{i}", label=LABELS.get(str(c), c))
        ax.fill_between(steps, v.min("screen").values, v.max("screen").values, color=f"C{i}", alpha=0.15, lw=0)
    ax.set_xlabel("loop step")
    ax.set_ylabel(f"actuators at the stroke (of {int(ds['n_controlled'])})")
    ax.set_title("unlimited stroke" if stroke is None else f"stroke ±{stroke:.3g} rad", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "closed_loop_saturation")
