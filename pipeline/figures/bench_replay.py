"""Figures of the bench replay (paper: SEAL_img0, SEAL_linearity, SEAL_turbu, SEAL_iteration,
SEAL_linearVSgs, and the calibrated pupil of GS_algo), from the stored DataTree alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.figures.common import masked, plt, save

CALIBRATION = "calibration"


def make(tree, folder: Path) -> list[Path]:
    paths = calibration(tree[CALIBRATION].dataset, folder)
    names = sorted(n for n in tree.children if n != CALIBRATION)   # zarr lists groups in no fixed order
    zernike = {n: tree[n].dataset for n in names if "measured_gs" in tree[n]}
    if zernike:
        paths += linearity(zernike, folder)
    for name in names:
        ds = tree[name].dataset
        if "measured_gs" in ds:
            continue
        paths += phase_set(name, ds, folder) + iterations(name, ds, folder)
        if "truth" in ds:
            paths += linear_vs_gs(name, ds, folder)
    return paths


def calibration(c, folder: Path) -> list[Path]:
    """Measured vs model reference and their differences: the calibrated and the kept model; the pupil."""
    ref = c["reference"].values
    norm = lambda im: im / im.sum()  # noqa: E731
    fig, axes = plt.subplots(2, 3, figsize=(12, 8))
    vmax = np.percentile(norm(ref), 99.9)
    for r, (key, label) in enumerate((("reference_model_before", "calibrated"), ("reference_model_after", "kept"))):
        model = c[key].values
        res = float(c[f"reference_residual_{'before' if r == 0 else 'after'}"])
        axes[r, 0].imshow(norm(ref), origin="lower", vmin=0, vmax=vmax)
        axes[r, 0].set_title("measured reference")
        axes[r, 1].imshow(norm(model), origin="lower", vmin=0, vmax=vmax)
        axes[r, 1].set_title(f"{label} model")
        d = (norm(model) - norm(ref)) / vmax
        im = axes[r, 2].imshow(d, origin="lower", cmap="RdBu_r", vmin=-0.5, vmax=0.5)
        axes[r, 2].set_title(f"difference / peak (relative L2 {res:.3f})", fontsize=10)
        fig.colorbar(im, ax=axes[r, 2], shrink=0.8)
    for ax in axes.ravel():
        ax.axis("off")
    paths = save(fig, folder, "bench_reference")
    fig, ax = plt.subplots(figsize=(4.5, 4))
    im = ax.imshow(c["pupil"].values, origin="lower", cmap="gray")
    title = f"calibrated pupil, D = {float(c['pupil_diameter']):.2f} px"
    if "dot_diameter" in c:    # a Zernike WFS: its fitted dot
        title += (f"\ndot {float(c['dot_diameter']):.3f} lambda/D, {float(c['dot_phase']):.3f} rad, offset "
                  f"({float(c['dot_offset'][0]):.3f}, {float(c['dot_offset'][1]):.3f}) lambda/D")
    ax.set_title(title, fontsize=9)
    ax.axis("off")
    fig.colorbar(im, ax=ax, shrink=0.8, label="amplitude")
    return paths + save(fig, folder, "bench_pupil")


def linearity(sets: dict, folder: Path) -> list[Path]:
    """Bench linearity curves (SEAL_linearity): GS + unwrap, GS, linear (and a ZWFS's analytic formula), per
    Zernike set."""
    fig, axes = plt.subplots(1, len(sets), figsize=(5 * len(sets), 4.5), squeeze=False)
    for ax, (name, ds) in zip(axes[0], sets.items()):
        a = ds["amplitude"].values
        ax.plot(a, a, "k:", lw=1, label="y = x")
        for var, label in (("measured_linear", "linear"), ("measured_gs_wrapped", "GS"),
                           ("measured_gs", "GS + unwrap"), ("measured_analytic", "analytic (N'Diaye)")):
            if var in ds:      # the analytic formula: a Zernike WFS's recording only
                ax.plot(a, ds[var].values, "-o", ms=3, label=label)
        ax.set_xlabel("injected amplitude (rad rms)")
        ax.set_ylabel("reconstructed (rad rms)")
        ax.set_title(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save(fig, folder, "bench_linearity")


def _disk(ds):
    y, x = np.meshgrid(ds["y"].values, ds["x"].values, indexing="ij")
    return x**2 + y**2 <= 0.25


def phase_set(name: str, ds, folder: Path) -> list[Path]:
    """SEAL_turbu: measured frame, model frame of the reconstruction, truth, reconstruction (frame 0)."""
    d = _disk(ds)
    f0 = ds.isel(frame=0)
    panels = [("measured frame", f0["frame_measured"].values, "image"),
              (f"model image of the reconstruction (residual {float(f0['image_residual']):.3f})",
               f0["frame_model"].values, "image")]
    rec = f0["phase_gs"].values
    if "truth" in ds:
        truth = f0["truth"].values
        panels.append(("input phase (truth)", truth, "phase"))
        vmax = np.abs(truth[d]).max()
    else:
        vmax = np.abs(rec[d]).max()
    panels.append((f"reconstruction: {ds['phase_gs'].attrs.get('description', 'GS + unwrap')}", rec, "phase"))
    fig, axes = plt.subplots(2, 2, figsize=(9, 9))
    ivmax = np.percentile(f0["frame_measured"].values, 99.9)
    for ax, (title, img, kind) in zip(axes.ravel(), panels):
        if kind == "image":
            ax.imshow(img, origin="lower", vmin=0, vmax=ivmax)
        else:
            im = ax.imshow(masked(img, d), origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        ax.set_title(title, fontsize=9)
    for ax in axes.ravel():
        ax.axis("off")
    fig.colorbar(im, ax=axes[1].tolist(), shrink=0.7, label="rad")
    fig.suptitle(name)
    return save(fig, folder, f"bench_{name}")


def iterations(name: str, ds, folder: Path) -> list[Path]:
    """SEAL_iteration: wrapped (top) and unwrapped (bottom) reconstructions of frame 0."""
    its = [int(i) for i in ds["iteration"].values]
    show = [i for i in (1, 200, 2000) if i in its] or its
    d = _disk(ds)
    f0 = ds.isel(frame=0)
    fig, axes = plt.subplots(2, len(show), figsize=(3.6 * len(show), 7), squeeze=False)
    vmax = np.abs(f0["phase_gs_iter"].values[..., d]).max()
    for c, i in enumerate(show):
        axes[0, c].imshow(masked(f0["phase_gs_wrapped_iter"].sel(iteration=i).values, d), origin="lower",
                          cmap="twilight", vmin=-np.pi, vmax=np.pi)
        axes[0, c].set_title(f"wrapped, {i} it.")
        im = axes[1, c].imshow(masked(f0["phase_gs_iter"].sel(iteration=i).values, d), origin="lower",
                               cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        axes[1, c].set_title(f"unwrapped, {i} it.")
    for ax in axes.ravel():
        ax.axis("off")
    fig.colorbar(im, ax=axes[1].tolist(), shrink=0.7, label="rad")
    fig.suptitle(name)
    return save(fig, folder, f"bench_{name}_iterations")


def linear_vs_gs(name: str, ds, folder: Path) -> list[Path]:
    """SEAL_linearVSgs: input projected on the modes, linear, GS at the last iteration projected."""
    d = _disk(ds)
    f0 = ds.isel(frame=0)
    truth = f0["truth_projected"].values
    vmax = np.abs(truth[d]).max()
    last = int(ds["iteration"].values[-1])
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, (title, img) in zip(axes, (("input, projected on the modes", truth),
                                       (f"linear (eps {float(f0['error_linear']):.2f})", f0["phase_linear"].values),
                                       (f"GS, {last} it., projected", f0["phase_gs_projected"].values))):
        im = ax.imshow(masked(img, d), origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=axes.tolist(), shrink=0.8, label="rad")
    fig.suptitle(name)
    return save(fig, folder, f"bench_{name}_linear_vs_gs")


def solvers_table(summary: dict) -> dict | None:
    """The report's table beyond the paper: per screen set, GS and each replayed solver's median error at each of
    ``study.record_at`` (iteration-equivalents); None without solvers."""
    rows, budgets = [], None
    for name, s in summary.get("sets", {}).items():
        if s.get("kind") != "phase" or "error_gs_iter" not in s:
            continue
        solvers = [k[len("error_"):-len("_iter")] for k in s
                   if k.startswith("error_") and k.endswith("_iter") and k not in ("error_gs_iter", "error_fgs_iter")]
        if not solvers:
            continue
        budgets = list(s["error_gs_iter"])
        for sv in ["gs", *solvers]:
            e = s[f"error_{sv}_iter"]
            rows.append([name, sv] + ["—" if e.get(b) is None else f"{e[b]:.3g}" for b in budgets])
    if not rows:
        return None
    sensor = summary.get("sensor", "pyramid")
    mask = "" if sensor == "pyramid" else (f"The recording is a {sensor}'s: the paper's bench claims above are a "
                                           "4-sided pyramid's and are not judged on it. ")
    note = (mask + "The paper's claims above are judged on GS alone. Beside it, the solvers of docs/solvers.md "
            "(study.solvers) on the same frames through the same fitted model, at equal cost: the columns are "
            "budgets in iteration-equivalents (GS iterations for GS). Median eps over the set's frames, full pupil. "
            "The paper's '200 and 2000 iterations give highly similar results' reads, for each solver, as its two "
            "last columns.")
    return {"title": "Beyond the paper: solvers on the bench", "note": note,
            "header": ["set", "solver"] + [f"ε at {b}" for b in budgets], "rows": rows}
