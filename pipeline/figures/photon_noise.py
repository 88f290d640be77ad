"""Figures of the photon-noise study (paper: noise_propag, noise_propag_modes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import nearest, plt, save

LABELS = {"linear": "nPWFS, linear", "modulated": "PWFS 3 λ/D, linear", "gs": "GS", "gs_unwrap": "GS + unwrap"}


def make(ds, folder: Path) -> list[Path]:
    return versus_flux(ds, folder) + modal(ds, folder)


def versus_flux(ds, folder: Path) -> list[Path]:
    cases = ds["case"].values
    fig, axes = plt.subplots(len(cases), 1, figsize=(6, 3.6 * len(cases)), squeeze=False)
    for ax, case in zip(axes[:, 0], cases):
        for k, r in enumerate(ds["reconstructor"].values):
            ax.loglog(ds["photons"].values, ds["noise_error"].sel(case=case, reconstructor=r).values, "-o", ms=3,
                      color=f"C{k}", label=LABELS.get(str(r), str(r)))
            b = float(ds["bias_error"].sel(case=case, reconstructor=r))
            if b > 0:
                ax.axhline(b, color=f"C{k}", ls=":", lw=1)
        if "crb" in ds:
            ax.loglog(ds["photons"].values, np.sqrt(ds["crb"].sel(case=case).sum("mode").values), "k--", lw=1,
                      label="Cramér–Rao bound")
        ax.set_title(f"{case} wavefront (dotted: noise-free error)")
        ax.set_xlabel("photons in the frame")
        ax.set_ylabel("noise error (rad rms)")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return save(fig, folder, "noise_propagation")


def modal(ds, folder: Path) -> list[Path]:
    p = nearest(ds["photons"].values, 8000)
    fig, ax = plt.subplots(figsize=(6, 4))
    modes = ds["mode"].values
    for k, r in enumerate(ds["reconstructor"].values):
        v = ds["noise_variance"].sel(case=ds["case"].values[0], photons=p, reconstructor=r).values
        ax.semilogy(modes, np.maximum(v, 1e-12), "-", lw=1, color=f"C{k}", label=LABELS.get(str(r), str(r)))
    if "crb" in ds:
        ax.semilogy(modes, ds["crb"].sel(case=ds["case"].values[0], photons=p).values, "k--", lw=1,
                    label="Cramér–Rao bound")
    ax.set_xlabel("Noll index")
    ax.set_ylabel("noise variance (rad²)")
    ax.set_title(f"modal noise, {ds['case'].values[0]} wavefront, {p:g} photons")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, folder, "noise_propagation_modes")
