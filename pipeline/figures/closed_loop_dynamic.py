"""Figures of the frozen-flow closed loop, from the store alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from pipeline.figures.common import plt, save


def make(ds, folder: Path) -> list[Path]:
    return residuals(ds, folder) + long_strehl(ds, folder) + psfs(ds, folder)


def _settle(ds) -> int:
    return int(yaml.safe_load(ds.attrs["config"])["study"]["settle_steps"])


def _curves(ds):
    """(label, controller, iterations per frame) of each distinct loop: linear once, GS (and each solver beyond it,
    in iteration-equivalents) per iterations per frame."""
    ipf = [int(v) for v in ds["iterations_per_frame"].values]
    out = []
    for c in ds["controller"].values:
        if str(c) == "linear":
            out.append(("linear (zonal)", c, ipf[0]))
        else:
            out += [(f"GS, {k} it./frame" if str(c) == "gs" else f"{c}, {k} eq./frame", c, k) for k in ipf]
    return out


def residuals(ds, folder: Path) -> list[Path]:
    """Residual rms against frame, per controller and iterations per frame, one panel per D/r0."""
    d = ds["d_over_r0"].values
    fig, axes = plt.subplots(1, len(d), figsize=(5.2 * len(d), 3.9), squeeze=False)
    steps = ds["step"].values
    for ax, dv in zip(axes[0], d):
        for i, (label, c, k) in enumerate(_curves(ds)):
            r = ds["residual_rms"].sel(controller=c, iterations_per_frame=k, d_over_r0=dv)
            ax.plot(steps, r.values, lw=1.1, color=f"C{i}", label=label)
        ax.plot(steps, ds["fitting_rms"].sel(d_over_r0=dv).values, "k:", lw=1, label="DM fitting limit")
        ax.plot(steps, ds["open_loop_rms"].sel(d_over_r0=dv).values, color="grey", lw=0.8, label="open loop")
        ax.axvline(_settle(ds), color="grey", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(f"D/r0 = {dv:g}", fontsize=10)
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("residual (rad rms)")
    axes[0][0].legend(fontsize=7)
    return save(fig, folder, "closed_loop_dynamic_residual")


def long_strehl(ds, folder: Path) -> list[Path]:
    """Long-exposure Strehl against GS iterations per frame (the linear loop as a line), per D/r0."""
    fig, ax = plt.subplots(figsize=(5.5, 3.9))
    ipf = ds["iterations_per_frame"].values
    for i, dv in enumerate(ds["d_over_r0"].values):
        sr = ds["long_exposure_strehl"].sel(d_over_r0=dv)
        solvers = [str(c) for c in ds["controller"].values if str(c) != "linear"]
        for c, style in zip(solvers, ("-o", "-s", "-^", "-v", "-D")):
            ax.plot(ipf, sr.sel(controller=c).values, style, color=f"C{i}",
                    label=f"{'GS' if c == 'gs' else c}, D/r0 = {dv:g}")
        if "linear" in ds["controller"].values:
            ax.axhline(float(sr.sel(controller="linear").isel(iterations_per_frame=0)), color=f"C{i}", ls="--",
                       lw=1, label=f"linear, D/r0 = {dv:g}")
    ax.set_xscale("log")
    ax.set_xticks(ipf)
    ax.set_xticklabels([str(int(v)) for v in ipf])
    beyond = set(map(str, ds["controller"].values)) - {"linear", "gs"}
    ax.set_xlabel("GS iterations (a solver: iteration-equivalents) per frame" if beyond else "GS iterations per frame")
    ax.set_ylabel("long-exposure Strehl")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "closed_loop_dynamic_strehl")


def psfs(ds, folder: Path) -> list[Path]:
    """Long-exposure focal-camera images at the strongest turbulence, per loop."""
    dv = ds["d_over_r0"].values[-1]
    curves = _curves(ds)
    fx, fy = ds["fx"].values, ds["fy"].values
    cols = min(3, len(curves))
    rows = int(np.ceil(len(curves) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 3.2 * rows), squeeze=False)
    for ax, (label, c, k) in zip(axes.ravel(), curves):
        sel = dict(controller=c, iterations_per_frame=k, d_over_r0=dv)
        img = ds["psf_long"].sel(**sel).values
        im = ax.imshow(np.log10(np.clip(img, 1e-5, None)), origin="lower", cmap="inferno", vmin=-5, vmax=0,
                       extent=(fx[0], fx[-1], fy[0], fy[-1]))
        ax.set_title(f"{label} (SR {float(ds['long_exposure_strehl'].sel(**sel)):.2f})", fontsize=9)
        ax.set_xlabel("lambda/D", fontsize=8)
    for ax in axes.ravel()[len(curves):]:
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.7, label="log10 (unaberrated peak = 1)")
    fig.suptitle(f"long exposure, D/r0 = {dv:g}", fontsize=10)
    return save(fig, folder, "closed_loop_dynamic_psfs")


#: Within this factor of the reference (most iterations) residual, fewer iterations per frame "keep up".
KEEP_UP = 1.1


def report_table(summary: dict) -> dict:
    """The report's section: the iterations-per-frame table."""
    rows = [[r["controller"], "" if r["iterations_per_frame"] is None else str(r["iterations_per_frame"]),
             f"{r['d_over_r0']:g}", _cell(r["long_exposure_strehl"]), _cell(r["residual_rms"]),
             _cell(r["beyond_fitting_rms"]), _cell(r["fitting_rms"]), _ms(r["reconstruction_seconds"])]
            for r in summary["rows"]]
    fewest = ", ".join(f"D/r0 {d}: {n}" for d, n in summary["fewest_iterations_per_frame"].items())
    return {"title": "closed_loop_dynamic — beyond the paper",
            "note": (f"Frozen flow at {summary['wind_speed_m_s']:g} m/s on a {summary['diameter_m']:g} m telescope, "
                     f"{summary['frame_rate_hz']:g} Hz, {summary['delay_frames']} frame(s) of delay; GS warm-started, "
                     f"{summary['bootstrap']['iterations']} iterations for the first {summary['bootstrap']['steps']} "
                     f"frames. Fewest GS iterations per frame within {KEEP_UP}x of the most: {fewest or 'none'}."),
            "header": ["controller", "GS it./frame", "D/r0", "long-exposure Strehl", "residual (rad)",
                       "beyond DM fitting (rad)", "DM fitting (rad)", "reconstruction (ms)"],
            "rows": rows}


def _cell(v) -> str:
    return "" if v is None else f"{v:.3g}"


def _ms(v) -> str:
    return "" if v is None else f"{1e3 * v:.3g}"
