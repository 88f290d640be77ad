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

from pipeline.bench.calibration import DIAMETER_TOLERANCE, MODELS, Calibration
from pipeline.bench.sensors import bench_sensor

#: Changes whenever the procedure's numbers do (part of a cached calibration's key).
PROCEDURE_VERSION = 3


def face_labels(recording) -> list:
    """The faces of the recording's mask, in the order the calibration stores them: the quadrant labels of
    a pyramid, the push directions (degrees, as text) of a 3-sided one, none for a Zernike WFS."""
    return [q if isinstance(q, str) else f"{q:g}" for q in bench_sensor(recording.sensor).faces(recording)]


def pupil_grid_size(recording, diameter_tolerance: float = DIAMETER_TOLERANCE) -> int:
    """Pixels across the model pupil :func:`calibrate_and_fit` builds for ``recording`` (any sensor)."""
    return bench_sensor(recording.sensor).grid_size(recording, diameter_tolerance)


def calibrate_only(recording, n_fft: int, dtype=np.complex64, fft_backend="auto",
                   diameter_tolerance: float = DIAMETER_TOLERANCE) -> Calibration:
    """The calibrated model of any sensor's recording, without the fit (every refusal of the calibration)."""
    return bench_sensor(recording.sensor).calibrate(recording, n_fft, dtype, fft_backend, diameter_tolerance)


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

    Each sensor kind's :meth:`~pipeline.bench.sensors.base.BenchSensor.calibrate_and_fit` does it (a Zernike
    WFS's: :func:`pipeline.bench.zernike_calibration.calibrate_and_fit_zernike`, its arrays named there).

    Returns
    -------
    dict of ndarray
        A pyramid's: the kept model (``structure``, ``diameter`` [px], ``tilts`` [px], ``apex_offset``
        [lambda/D], ``scale``, ``gap_depth``, ``model_kept``: its index in :data:`MODELS`), the calibration's
        measurements (``diameter_calibrated``, ``tilts_calibrated``, ``centres``, ``levels``, ``origin``),
        the reference residuals of the three models (``residual_nominal``, ``residual_before``:
        calibrated, ``residual_fitted``, ``residual_after``: the kept one), the pupil frames'
        residuals (``pupil_before``, ``pupil_after``, recording order), the flat images in counts
        (``reference_before``, ``reference_after``), ``nfev`` and ``fit_limit_reached``.
    """
    return bench_sensor(recording.sensor).calibrate_and_fit(recording, n_fft, dtype, fft_backend, fit, max_nfev,
                                                            diameter_tolerance, threads)


def calibration_key(recording_digest: str, q, fft_size: str, dtype: str, fit: bool = True, max_nfev: int = 150,
                    diameter_tolerance: float = DIAMETER_TOLERANCE) -> dict:
    """What determines :func:`calibrate_and_fit`'s arrays (the disk cache's key): the recording's content, the
    model's sampling (``system.q``, ``system.fft_size``, ``system.dtype``), the fit's settings and this procedure's
    version. The ``bench_replay`` study and the ``reconstruct`` command key their calibrations alike."""
    return {"kind": "bench-calibration", "recording": recording_digest, "q": q, "fft_size": fft_size,
            "dtype": dtype, "fit": bool(fit), "max_nfev": int(max_nfev),
            "diameter_tolerance": float(diameter_tolerance), "procedure": PROCEDURE_VERSION}


def kept_model(arrays: dict, recording, n_fft: int, dtype=np.complex64, fft_backend="auto") -> Calibration:
    """The kept model (a :class:`Calibration`), rebuilt from :func:`calibrate_and_fit`'s arrays."""
    return bench_sensor(recording.sensor).kept_model(arrays, recording, n_fft, dtype, fft_backend)


__all__ = ["MODELS", "PROCEDURE_VERSION", "calibrate_and_fit", "calibrate_only", "calibration_key", "face_labels",
           "kept_model",
           "pupil_grid_size"]
