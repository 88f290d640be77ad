"""Calibrate, fit and choose: a recording's bench model in one step, as arrays (pure).

:func:`calibrate_and_fit` runs the calibration (:func:`~pipeline.bench.calibration.calibrate`),
the least-squares fit (:func:`~pipeline.bench.fit.fit`) and the nominal model
(:func:`~pipeline.bench.calibration.nominal`), and keeps whichever of the three
reproduces the recorded reference best: a fit that made things worse is never
the model a recording is replayed through. It returns plain arrays (what a
cache or a store holds); :func:`kept_model` rebuilds the kept
:class:`~pipeline.bench.calibration.Calibration` from them.
"""

from __future__ import annotations

import numpy as np

from pipeline.bench.calibration import (DIAMETER_TOLERANCE, MODELS, BenchGeometry, Calibration, _grid_size,
                                        calibrate, face_pushes, kept_of, nominal, pupil_images)
from pipeline.bench.fit import fit as fit_model
from pipeline.bench.fit import model_frames
from pipeline.reconstruct.metrics import relative_residual
from pipeline.bench.zernike_calibration import (calibrate_and_fit_zernike, calibrate_zernike, clear_pupil_image,
                                                kept_zernike_model)

#: Changes whenever the procedure's numbers do (part of a cached calibration's key).
PROCEDURE_VERSION = 2


def face_labels(recording) -> list:
    """The faces of the recording's mask, in the order the calibration stores them: the quadrant labels of
    a pyramid, the push directions (degrees, as text) of a 3-sided one, none for a Zernike WFS."""
    return [q if isinstance(q, str) else f"{q:g}" for q in face_pushes(recording)]


def pupil_grid_size(recording, diameter_tolerance: float = DIAMETER_TOLERANCE) -> int:
    """Pixels across the model pupil :func:`calibrate_and_fit` builds for ``recording`` (any sensor)."""
    if recording.sensor == "zernike":
        return _grid_size(clear_pupil_image(recording, diameter_tolerance).diameter)
    return _grid_size(float(np.mean([im.diameter for im in pupil_images(recording, diameter_tolerance)])))


def calibrate_only(recording, n_fft: int, dtype=np.complex64, fft_backend="auto",
                   diameter_tolerance: float = DIAMETER_TOLERANCE) -> Calibration:
    """The calibrated model of any sensor's recording, without the fit (every refusal of the calibration)."""
    if recording.sensor == "zernike":
        return calibrate_zernike(recording, n_fft, dtype=dtype, fft_backend=fft_backend,
                                 diameter_tolerance=diameter_tolerance)
    return calibrate(recording, n_fft, dtype=dtype, fft_backend=fft_backend, diameter_tolerance=diameter_tolerance)


def calibrate_and_fit(recording, n_fft: int, dtype=np.complex64, fft_backend="auto", fit: bool = True,
                      max_nfev: int = 150, diameter_tolerance: float = DIAMETER_TOLERANCE, threads: int = 1) -> dict:
    """The recording's bench model and its figures of merit, as arrays.

    Parameters
    ----------
    recording : Recording
    n_fft : int
        The model's FFT grid, detector pixels.
    dtype, fft_backend
        Precision and FFT library of the models.
    fit : bool
        Refine the calibrated model by least squares.
    max_nfev : int
        The fit's evaluation limit (reaching it sets ``fit_limit_reached``).
    diameter_tolerance : float
        Relative tolerance of the located pupil diameter against the manifest's.
    threads : int
        Threads of the fit (:func:`pipeline.bench.fit.fit`; no number depends on it).

    A Zernike WFS recording is calibrated by
    :func:`pipeline.bench.zernike_calibration.calibrate_and_fit_zernike` (its arrays are named there).

    Returns
    -------
    dict of ndarray
        The kept model (``structure``, ``diameter`` [px], ``tilts`` [px], ``apex_offset`` [lambda/D],
        ``scale``, ``gap_depth``, ``model_kept``: its index in :data:`MODELS`), the calibration's
        measurements (``diameter_calibrated``, ``tilts_calibrated``, ``centres``, ``levels``, ``origin``),
        the reference residuals of the three models (``residual_nominal``, ``residual_before``:
        calibrated, ``residual_fitted``, ``residual_after``: the kept one), the pupil frames'
        residuals (``pupil_before``, ``pupil_after``, recording order), the flat images in counts
        (``reference_before``, ``reference_after``), ``nfev`` and ``fit_limit_reached``.
    """
    if recording.sensor == "zernike":
        return calibrate_and_fit_zernike(recording, n_fft, dtype=dtype, fft_backend=fft_backend, fit=fit,
                                         max_nfev=max_nfev, diameter_tolerance=diameter_tolerance, threads=threads)
    cal = calibrate(recording, n_fft, dtype=dtype, fft_backend=fft_backend, diameter_tolerance=diameter_tolerance)
    res = fit_model(cal, recording, max_nfev=max_nfev, threads=threads) if fit else None
    nom = nominal(cal, recording.diameter_px, recording.pupil_directions or None)
    frames = {"nominal": model_frames(nom, recording), "calibrated": model_frames(cal, recording)}
    models = {"nominal": nom, "calibrated": cal}
    if res is not None and res.kept == "fitted":
        models["fitted"] = res.calibration
        frames["fitted"] = model_frames(res.calibration, recording)
    residual = {k: float(relative_residual(f[0], cal.reference)) for k, f in frames.items()}
    kept = kept_of(residual)
    model, after, before = models[kept], frames[kept], frames["calibrated"]
    pupils = cal.subtract_dark(recording.pupil_frames)
    g = model.geometry
    return {
        "structure": model.structure, "diameter": np.float64(model.diameter), "tilts": g.tilts_px,
        "apex_offset": np.asarray(g.apex_offset), "scale": np.float64(g.scale), "gap_depth": np.float64(g.gap_depth),
        "model_kept": np.int8(MODELS.index(kept)), "pupil": model.pupil,
        "diameter_calibrated": np.float64(cal.diameter), "tilts_calibrated": cal.geometry.tilts_px,
        "centres": cal.centres, "levels": cal.levels, "origin": np.asarray(cal.origin),
        "residual_nominal": np.float64(residual["nominal"]), "residual_before": np.float64(residual["calibrated"]),
        "residual_fitted": np.float64(res.reference_fitted if res else np.nan),
        "residual_after": np.float64(residual[kept]),
        "pupil_before": relative_residual(before[1:], pupils), "pupil_after": relative_residual(after[1:], pupils),
        # Model flat images in counts: the gain is the model's flux over the detector / the reference's.
        "reference_before": before[0] * cal.reference.sum() / before[0].sum(),
        "reference_after": after[0] * cal.reference.sum() / after[0].sum(),
        "nfev": np.int64(res.n_evaluations if res else 0),
        "fit_limit_reached": np.int8(bool(res.limit_reached) if res else 0),
    }


def kept_model(arrays: dict, recording, n_fft: int, dtype=np.complex64, fft_backend="auto") -> Calibration:
    """The :class:`Calibration` of the kept model, rebuilt from :func:`calibrate_and_fit`'s arrays."""
    if recording.sensor == "zernike":
        return kept_zernike_model(arrays, recording, n_fft, dtype=dtype, fft_backend=fft_backend)
    ref = recording.reference - (0 if recording.dark is None else recording.dark)
    return Calibration(n_fft=int(n_fft), structure=np.asarray(arrays["structure"]),
                       diameter=float(arrays["diameter"]), centres=np.asarray(arrays["centres"]),
                       levels=np.asarray(arrays["levels"]), origin=tuple(int(v) for v in arrays["origin"]),
                       detector_shape=tuple(recording.detector_shape),
                       geometry=BenchGeometry(tilts_px=np.asarray(arrays["tilts"]),
                                              apex_offset=tuple(float(v) for v in arrays["apex_offset"]),
                                              scale=float(arrays["scale"]), gap_depth=float(arrays["gap_depth"])),
                       reference=ref, dark=recording.dark, dtype=dtype, fft_backend=fft_backend)

