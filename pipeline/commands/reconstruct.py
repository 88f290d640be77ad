"""A cube of detector frames reconstructed: ``python -m pipeline reconstruct frames=CUBE.fits ...``.

For a bench engineer's own frames, outside a recording's measurement sets. The model comes from either

- ``recording=DIR``: a bench recording's calibration and fit (:mod:`pipeline.bench.procedure`, cached in
  ``cache_dir`` under the key the ``bench_replay`` study uses, so either one's calibration serves the other;
  ``system=`` then sets only the model's sampling, modes and unwrapping, SEAL's by default); the frames are
  that detector's (its shape), the recording's dark is subtracted; or
- ``system=NAME`` (``conf/system/NAME.yaml``) or ``system=PATH.yaml`` (a system config of your own): the
  simulated system's model; the frames are its detector's (``n_fft`` px square, photo-electrons), ``dark=`` is
  subtracted when given, ``reference=`` (a flat-wavefront frame) gets its own certificate: how well the model
  explains your bench before any phase is trusted.

Every frame is reconstructed by ``solver`` (any of :data:`pipeline.reconstruct.solvers.SOLVERS`, GS by default)
at ``budget`` iteration-equivalents and certified (:mod:`pipeline.reconstruct.solvers.certificate`). Written to
``out`` (refused if it exists), all at once: ``phases.fits`` (frame, y, x; rad, NaN off the pupil),
``reconstruction.zarr`` (the phases, each frame's certificate, verdict, image residual and cost) and
``reconstruction.png``. A bad file or key is refused in one line naming it, before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

#: The command's keys (``key=value``), and the ones it needs.
KEYS = ("frames", "recording", "system", "dark", "reference", "solver", "budget", "read_noise", "out", "cache_dir")
REQUIRED = ("frames", "out")


def read_image(path, key: str, ndim=(2, 3)) -> np.ndarray:
    """The first image (2-D) or cube (3-D) HDU of a FITS file, as float64; refused naming ``key`` and the file."""
    from astropy.io import fits

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{key}: {path}: no such file")
    try:
        with fits.open(p, memmap=False) as hdus:
            data = next((h.data for h in hdus if h.data is not None and np.ndim(h.data) in ndim), None)
            data = None if data is None else np.array(data, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{key}: {path}: not a FITS file ({str(exc).splitlines()[0]})") from None
    if data is None:
        raise ValueError(f"{key}: {path}: holds no {' or '.join(f'{n}-D' for n in ndim)} image")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{key}: {path}: holds non-finite pixels")
    return data


def _check_args(args: dict) -> dict:
    from pipeline.reconstruct.solvers import SOLVERS

    for key in REQUIRED:
        if not args.get(key):
            raise ValueError(f"{key}: reconstruct needs {key}=PATH")
    if not args.get("recording") and not args.get("system"):
        raise ValueError("recording: reconstruct needs a model: recording=DIR (a bench recording's calibration) or "
                         "system=NAME|PATH.yaml")
    if args.get("recording") and (args.get("dark") or args.get("reference")):
        key = "dark" if args.get("dark") else "reference"
        raise ValueError(f"{key}: with recording= the recording's own {key} is used")
    solver = args.get("solver") or "gs"
    if solver not in SOLVERS:
        raise ValueError(f"solver: unknown {solver!r}; choose from {sorted(SOLVERS)}")
    budget = _number(args, "budget", "200", int, "an integer >= 1 (iteration-equivalents)", lambda v: v >= 1)
    read_noise = _number(args, "read_noise", "0", float, "a number >= 0 (e- rms)", lambda v: v >= 0)
    out = Path(args["out"])
    if out.exists():
        raise ValueError(f"out: {out} exists; give a new folder")
    return {**args, "solver": solver, "budget": budget, "read_noise": read_noise, "out": out}


def _number(args: dict, key: str, default: str, kind, what: str, ok):
    """``args[key]`` (or ``default``) as ``kind``, refused naming ``key`` unless ``ok``."""
    text = args.get(key) or default
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not np.isfinite(value) or not ok(value):
        raise ValueError(f"{key}: expected {what}, got {text!r}")
    return value


def system_config(name: str):
    """The system config ``name`` (a shipped ``conf/system/<name>.yaml``) or a YAML file of one, on the schema."""
    from omegaconf import OmegaConf

    from pipeline.config import SystemConfig
    from pipeline.system import validate_system

    path = Path(name) if name.endswith((".yaml", ".yml")) else Path(__file__).parents[2] / "conf" / "system" / \
        f"{name}.yaml"
    if not path.is_file():
        shipped = sorted(p.stem for p in (Path(__file__).parents[2] / "conf" / "system").glob("*.yaml"))
        raise ValueError(f"system: {name}: no such system (shipped: {', '.join(shipped)}; or a PATH.yaml)")
    try:
        own = OmegaConf.load(path)
        own.pop("defaults", None)
        cfg = OmegaConf.merge(OmegaConf.structured(SystemConfig), own)
    except Exception as exc:  # noqa: BLE001 -- any parse or schema error, in one line naming the file
        raise ValueError(f"system: {path}: {str(exc).splitlines()[0]}") from None
    try:
        validate_system(cfg)
    except ValueError as exc:
        raise ValueError(f"{exc} ({path})") from None
    return cfg


def _frames(args: dict) -> np.ndarray:
    frames = read_image(args["frames"], "frames")
    return frames[None] if frames.ndim == 2 else frames


def _from_recording(args: dict, frames: np.ndarray) -> tuple:
    """(the frames' solve, what the dataset records) through a recording's calibrated and fitted model."""
    from pipeline.bench.procedure import calibrate_and_fit, calibration_key, kept_model
    from pipeline.bench.recording import read_recording
    from pipeline.bench.replay import BenchReplay
    from pipeline.campaign.cache import DiskCache
    from pipeline.fft import fft_length
    from pipeline.reconstruct.fill import fill_unlit
    from pipeline.system import DTYPES, cpu_backend

    rec = read_recording(args["recording"])        # a RecordingError names the file and the key
    if frames.shape[1:] != tuple(rec.detector_shape):
        raise ValueError(f"frames: {args['frames']}: frames of {frames.shape[1]} x {frames.shape[2]} px, the "
                         f"recording's detector is {rec.detector_shape[0]} x {rec.detector_shape[1]}")
    s = system_config(args.get("system") or "seal")    # the model's sampling, modes and unwrapping
    n = fft_length(rec.pupil_px, s.q, s.fft_size)
    cache = DiskCache(args.get("cache_dir") or str(Path(args["out"]).parent / ".cache"))
    arrays = cache.get("bench-calibration", calibration_key(rec.digest, s.q, s.fft_size, s.dtype),
                       lambda: calibrate_and_fit(rec, n, dtype=DTYPES[s.dtype], fft_backend=cpu_backend(s)))
    rp = BenchReplay(kept_model(arrays, rec, n, dtype=DTYPES[s.dtype], fft_backend=cpu_backend(s)), rec.pupil_px,
                     int(s.n_modes), s.unwrap)
    sol = rp.solver(args["solver"]).solve(rp.measurement(frames), [args["budget"]])
    phase = rp.to_truth_grid(fill_unlit(sol.phase, rp.inside))[0]      # as the bench_replay study stores it
    phase = np.where(rp.truth_pupil, phase, np.nan)
    return sol, phase, {"model": f"recording {rec.digest}", "recording": str(Path(args["recording"]).resolve())}


def _from_system(args: dict, frames: np.ndarray) -> tuple:
    """(the frames' solve, what the dataset records) through a simulated system's model."""
    from pipeline.reconstruct.solvers.certificate import certify_gs
    from pipeline.system import build_system

    cfg = system_config(args["system"])
    sys = build_system(cfg, with_linear=False)
    n = sys.model.n_fft
    if frames.shape[1:] != (n, n):
        raise ValueError(f"frames: {args['frames']}: frames of {frames.shape[1]} x {frames.shape[2]} px, the "
                         f"system's detector is {n} x {n} (system.q x system.pupil_px, fft_size)")
    dark = 0.0
    if args.get("dark"):
        dark = read_image(args["dark"], "dark", ndim=(2,))
        if dark.shape != (n, n):
            raise ValueError(f"dark: {args['dark']}: {dark.shape[0]} x {dark.shape[1]} px, the frames are {n} x {n}")
    frames = frames - dark
    if np.any(frames.sum(axis=(-2, -1)) <= 0):
        raise ValueError(f"frames: {args['frames']}: a frame holds no light (its sum, dark subtracted, <= 0)")
    extra = {"model": f"system {cfg.name}"}
    if args.get("reference"):
        ref = read_image(args["reference"], "reference", ndim=(2,)) - dark
        if ref.shape != (n, n):
            raise ValueError(f"reference: {args['reference']}: {ref.shape[0]} x {ref.shape[1]} px, the frames are "
                             f"{n} x {n}")
        flat = np.zeros((1, 1) + sys.pupil.shape)
        cert = certify_gs(sys.gs, flat, sys.counts(np.clip(ref, 0, None)[None], float(args["read_noise"]))).take(0)
        extra["reference_certificate"] = float(cert.score[0])
    measurement = sys.counts(np.clip(frames, 0, None), float(args["read_noise"]))
    sol = sys.solver(args["solver"], {}).solve(measurement, [args["budget"]])
    phase = np.where(sys.pupil > 0, sol.phase[0], np.nan)
    return sol, phase, extra


def _digest(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16] if path else ""


def reconstruct(args: dict) -> Path:
    """Run the command on ``args`` (its ``key=value`` pairs); returns the output folder."""
    import xarray as xr

    from pipeline.figures.frame_cube import make

    args = _check_args(args)
    frames = _frames(args)
    sol, phase, extra = (_from_recording if args.get("recording") else _from_system)(args, frames)
    cert = sol.certificate.take(0)
    p = phase.shape[-1]
    axis = (np.arange(p) - (p - 1) / 2) / p
    ds = xr.Dataset(
        {"phase": (("frame", "y", "x"), phase.astype(np.float32), {"units": "rad", "description": "reconstructed "
                   "phase on the pupil (NaN off it), piston free"}),
         "certificate": ("frame", cert.score.astype(np.float64), {"units": "1", "description": "image residual "
                         "over the model's floor and the frame's noise (about 1 where the phase explains the frame)"}),
         "stagnated": ("frame", np.asarray(cert.stagnated, bool), {"description": "the certificate flags the frame: "
                       "its phase does not explain it (do not trust it)"}),
         "image_residual": ("frame", cert.residual.astype(np.float64), {"units": "1", "description":
                            "||I(phase) - I|| / ||I||, on the model's intensity scale"}),
         "cost": ("frame", np.asarray(sol.cost[0], np.float64), {"units": "iteration-equivalents"})},
        coords={"frame": np.arange(phase.shape[0]), "y": ("y", axis, {"units": "pupil diameters"}),
                "x": ("x", axis, {"units": "pupil diameters"})},
        attrs={"solver": args["solver"], "budget": args["budget"], "frames": str(Path(args["frames"]).resolve()),
               "frames_digest": _digest(args["frames"]), "dark_digest": _digest(args.get("dark")),
               "reference_digest": _digest(args.get("reference")), **extra})
    out = args["out"]
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        from astropy.io import fits

        fits.PrimaryHDU(ds["phase"].values).writeto(tmp / "phases.fits")
        ds.to_zarr(tmp / "reconstruction.zarr", mode="w", consolidated=True, zarr_format=2)   # as the stores
        make(xr.open_zarr(tmp / "reconstruction.zarr", consolidated=True).load(), tmp / "reconstruction.png")
        (tmp / "summary.json").write_text(json.dumps(summary(ds), indent=2) + "\n")
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def summary(ds) -> dict:
    """The numbers a user reads first: how many frames the certificate flags, and the certificates' spread."""
    c = ds["certificate"].values
    out = {"frames": int(c.size), "flagged": int(ds["stagnated"].values.sum()),
           "certificate_median": round(float(np.median(c)), 4), "certificate_worst": round(float(np.max(c)), 4),
           "solver": ds.attrs["solver"], "budget": int(ds.attrs["budget"]), "model": ds.attrs["model"]}
    if "reference_certificate" in ds.attrs:
        out["reference_certificate"] = round(float(ds.attrs["reference_certificate"]), 4)
    return out


__all__ = ["KEYS", "REQUIRED", "read_image", "reconstruct", "summary", "system_config"]
