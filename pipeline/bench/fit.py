"""Least-squares refinement of a calibrated bench model against the recording.

The calibrated model (:func:`pipeline.bench.calibration.calibrate`) takes its
geometry from where the pupil images sit, which leaves what only the images'
details show: how the PSF sits on the apex (the reference image of an nPWFS
changes by tens of per cent for a tenth of lambda/D), the face tilts as the
model's diffraction sees them, and the pupil scale (what remains of the edge
bias that calibration corrects). The fit minimises

    sum over the reference and the four pupil frames of  w_k || I_model / sum I_model - I / sum I ||^2 / || I / sum I ||^2

over 8 face tilts, the apex offset (2) and the pupil scale (1), with
``scipy.optimize.least_squares`` after a coarse search of the apex offset;
then the depth of the measured gaps (``BenchGeometry.gap_depth``) on the
reference alone: the pupil frames show the gaps blurred by each face's light
loss, so they cannot say how deep the model's should be, while the flat
wavefront's image, the operating point of every reconstruction, can.
The common displacement of the four faces is a pupil shift (see
:mod:`pipeline.bench.calibration`), so "pupil position" is fitted through it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from pipeline.bench.calibration import BenchGeometry, Calibration, recording_pushes
from pipeline.reconstruct.metrics import relative_residual


def scales(n_faces: int) -> np.ndarray:
    """Parameter scales of the normalised fit vector: 2 k tilts (px), apex offset (lambda/D), log scale."""
    return np.array([0.05] * (2 * n_faces) + [0.005, 0.005, 0.001])


#: :func:`scales` of a 4-sided pyramid.
SCALES = scales(4)
#: Gap depths tried on the reference after the least squares.
GAP_DEPTHS = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass
class FitResult:
    """The fitted calibration and its figures of merit.

    Attributes
    ----------
    calibration : Calibration
        With the fitted geometry.
    reference_before, reference_after : float
        Relative L2 of the model's flat image against the reference, before and after.
    pupil_before, pupil_after : ndarray, shape (4,)
        The same for the four pupil frames (recording order).
    n_evaluations : int
    limit_reached : bool
        The least squares stopped at ``max_nfev`` evaluations, not at a minimum.
    kept : str
        ``"fitted"``, or ``"calibrated"`` when the fit was worse on the reference.
    reference_fitted : float
        The fitted model's reference residual, kept or not.
    """

    calibration: Calibration
    reference_before: float
    reference_after: float
    pupil_before: np.ndarray
    pupil_after: np.ndarray
    n_evaluations: int
    limit_reached: bool = False
    kept: str = "fitted"
    reference_fitted: float = float("nan")


def _frames(cal: Calibration, recording) -> np.ndarray:
    """Reference then the pupil frames, dark-subtracted: the fit's data (1 + k, rows, cols)."""
    return np.concatenate([cal.reference[None], cal.subtract_dark(recording.pupil_frames)])


def model_frames(cal: Calibration, recording, geometry: BenchGeometry | None = None) -> np.ndarray:
    """The model's reference and pupil frames over the detector, (1 + k, rows, cols)."""
    g = cal.geometry if geometry is None else geometry
    phases = np.concatenate([np.zeros((1, cal.n_pupil, cal.n_pupil)),
                             cal.push_phases(recording.offset_lambda_over_d, recording_pushes(recording), g)])
    return cal.to_detector(cal.model(g).image(phases))


def residuals(cal: Calibration, recording, geometry: BenchGeometry | None = None) -> np.ndarray:
    """Relative L2 residuals (1 + k,) of the reference and the pupil frames."""
    return relative_residual(model_frames(cal, recording, geometry), _frames(cal, recording))


def fit(cal: Calibration, recording, pupil_weight: float = 0.5, max_nfev: int = 150,
        apex_search: float = 0.3, apex_steps: int = 7, threads: int = 1) -> FitResult:
    """Refine ``cal``'s geometry by least squares against the reference and the pupil frames.

    Parameters
    ----------
    cal : Calibration
    recording : Recording
    pupil_weight : float
        Weight of each pupil frame relative to the reference.
    max_nfev : int
        Most residual evaluations (each is five model images).
    apex_search, apex_steps : float, int
        The coarse search of the apex offset: a grid of ``apex_steps``^2
        points over +-``apex_search`` lambda/D, on the reference alone.
    threads : int
        Threads evaluating the coarse search's points and the finite-difference
        Jacobian's columns (SciPy's ``workers``): each evaluation is independent
        and taken in order, so the result does not depend on ``threads``.
    """
    if int(threads) != threads or threads < 1:
        raise ValueError(f"threads: must be an integer >= 1, got {threads}")
    with ThreadPoolExecutor(int(threads)) as pool:
        return _fit(cal, recording, pupil_weight, max_nfev, apex_search, apex_steps, pool.map)


def search_and_fit(score, grid: list, start: np.ndarray, before: float, residuals, step: np.ndarray, max_nfev: int,
                   workers=map, bounds: tuple | None = None, vector=None):
    """The fit every bench sensor kind shares: a coarse grid, then a trust-region least-squares fit from its best.

    Parameters
    ----------
    score : callable
        A grid point -> the reference residual it leaves (the residual has local minima the grid steps over).
    grid : list
        The coarse grid's points, scored in turn by ``workers``; the first of the lowest score is the fit's start
        when it is below ``before`` (the calibrated model's), else ``start`` is.
    start : ndarray
        The calibrated model's parameter vector.
    residuals : callable
        A parameter vector -> the residuals whose squares the fit minimises.
    step : ndarray
        The parameters' scales: the fit moves ``start + x * step``.
    max_nfev : int
        The fit's evaluation limit (``result.status == 0``: reached).
    workers : callable
        ``map`` or a pool's ``map``: the grid's scores and the Jacobian's columns (the result does not depend on
        it: each evaluation is independent and taken in order).
    bounds : (lo, hi), optional
        Bounds of the parameters (widened to hold the start).
    vector : callable, optional
        A grid point -> its parameter vector (default: the point is one).

    Returns
    -------
    (ndarray, scipy.optimize.OptimizeResult)
        The fitted parameter vector and the least squares' result. Whether the fitted model is kept (only where it
        is better than the calibrated one on the reference) is the caller's.
    """
    scores = list(workers(score, grid))
    best = min(range(len(grid)), key=lambda k: (scores[k], k))
    if scores[best] < before:
        start = grid[best] if vector is None else vector(grid[best])
    kw = {}
    if bounds is not None:
        lo, hi = np.minimum(bounds[0], start), np.maximum(bounds[1], start)
        kw["bounds"] = ((lo - start) / step, (hi - start) / step)
    sol = least_squares(lambda x: residuals(start + x * step), np.zeros(np.size(start)), method="trf",
                        diff_step=0.05, x_scale="jac", max_nfev=max_nfev, workers=workers, **kw)
    return start + sol.x * step, sol


def _fit(cal, recording, pupil_weight, max_nfev, apex_search, apex_steps, workers) -> FitResult:
    work = replace(cal, dtype=np.complex128)   # finite differences need more than complex64's 7 digits
    data = _frames(cal, recording)
    norm = data / data.sum(axis=(-2, -1), keepdims=True)
    scale = np.sqrt((norm**2).sum(axis=(-2, -1)))
    n_faces = len(cal.geometry.tilts_px)
    weights = np.array([1.0] + [pupil_weight] * n_faces)
    step = SCALES if n_faces == 4 else scales(n_faces)
    before = residuals(cal, recording)
    v0 = cal.geometry.vector()
    apex = slice(2 * n_faces, 2 * n_faces + 2)
    gap = cal.geometry.gap_depth
    flat = np.zeros((cal.n_pupil,) * 2)

    def reference_residual(g):
        return float(relative_residual(work.to_detector(work.model(g).image(flat)), data[0]))

    # Coarse search of the apex offset on the reference alone (the residual has local minima in it).
    grid = []
    for ax in np.linspace(-apex_search, apex_search, apex_steps):
        for ay in np.linspace(-apex_search, apex_search, apex_steps):
            v = v0.copy()
            v[apex] = ax, ay
            grid.append(v)

    def frames_residual(v):
        m = model_frames(work, recording, BenchGeometry.from_vector(v, gap))
        m = m / m.sum(axis=(-2, -1), keepdims=True)
        return (np.sqrt(weights)[:, None, None] * (m - norm) / scale[:, None, None]).ravel()

    v, sol = search_and_fit(lambda v: reference_residual(BenchGeometry.from_vector(v, gap)), grid, v0, before[0],
                            frames_residual, step, max_nfev, workers)
    geometry = BenchGeometry.from_vector(v, gap)
    depth = min(GAP_DEPTHS, key=lambda d: reference_residual(replace(geometry, gap_depth=d)))
    fitted = replace(cal, geometry=replace(geometry, gap_depth=float(depth)))
    after = residuals(fitted, recording)
    kept, reference_fitted = "fitted", float(after[0])
    if after[0] > before[0]:   # never hand back a model worse on the reference than the calibrated one
        fitted, after, kept = cal, before, "calibrated"
    return FitResult(calibration=fitted, reference_before=float(before[0]), reference_after=float(after[0]),
                     pupil_before=before[1:], pupil_after=after[1:], n_evaluations=int(sol.nfev),
                     limit_reached=bool(sol.status == 0), kept=kept, reference_fitted=reference_fitted)
