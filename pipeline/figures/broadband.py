"""Figures of the broadband study (paper: Z19_broadband, convergence_broadband)."""

from __future__ import annotations

from pathlib import Path

from pipeline.figures.common import plt, save


def make(ds, folder: Path) -> list[Path]:
    return z19(ds, folder) + convergence(ds, folder)


def z19(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    a = ds["amplitude"].values
    ax.plot(a, a, "k:", lw=1, label="y = x")
    for k, n in enumerate(ds["n_iter"].values):
        for band, ls in (("mono", "-"), ("broad", "--")):
            ax.plot(a, ds["measured"].sel(band=band, n_iter=n).values, ls, color=f"C{k}",
                    label=f"{int(n)} it., {band}")
    ax.set_xlabel("input amplitude (rad rms at λ0)")
    ax.set_ylabel("reconstructed (rad rms)")
    ax.set_title("Zernike linearity, monochromatic vs broadband")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return save(fig, folder, "broadband_z19")


def convergence(ds, folder: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    it = ds["iteration"].values
    for k, band in enumerate(ds["band"].values):
        e = ds["error"].sel(band=band)
        ax.plot(it, e.median("screen").values, "-o", ms=3, color=f"C{k}", label=str(band))
        ax.fill_between(it, e.min("screen").values, e.max("screen").values, color=f"C{k}", alpha=0.15, lw=0)
    ax.set_xscale("log")
    ax.set_xlabel("GS iterations")
    ax.set_ylabel("reconstruction error")
    ax.set_ylim(bottom=0)
    ax.set_title("convergence, monochromatic vs broadband")
    ax.grid(alpha=0.3)
    ax.legend()
    return save(fig, folder, "broadband_convergence")
