"""Bench calibration of a Zernike WFS: the pupil from its clear frame, the dot fitted to the reference.

A ZWFS images the pupil once. Its recording holds a clear-pupil frame (the dot
out of the beam), which is the pupil's intensity itself: its outer edge is
located as a pyramid's pupil images are (:func:`~pipeline.bench.pupil_location.locate_pupil`:
vanes, an obstruction, missing segments), and the model's pupil is taken from
that frame, level-normalised, on a window of detector pixels around it (so the
pupil keeps its sub-pixel position and the detector maps one to one onto the
model's grid, no resampling).

A ZWFS image is the pupil field interfering with the reference wave, and a
detector pixel that a sharp edge (the rim, a vane, a segment gap) crosses sums
the intensity of two fields: a lit share ``f`` of the pixel holds ``A + c``,
the rest ``c`` alone (``c`` the reference wave, smooth over a pixel). Its
intensity is ``|f A + c|^2 + f (1 - f) A^2``: the mean field's, plus the
field's variance inside the pixel, which no single coherent sample carries. So
the model's pupil amplitude is the mean ``f sqrt(L)`` (``L`` the lit level
around the pixel, the clear frame's 3 x 3 maximum) and the variance
``I_clear - (f sqrt(L))^2`` is an incoherent image the model adds
(:meth:`ZernikeCalibration.incoherent_grid`) and a reconstruction subtracts
from the frames before it takes their square root (on a segmented pupil it
divides the reference residual at the true dot by about four:
docs/bench-replay.md). The dot is what a bench does
not know well: its diameter, its phase delay and its centre on the PSF (a few
per cent and tenths of lambda/D off the nominal ones change the reference image
by tens of per cent). :func:`fit_dot` fits those four numbers to the reference
frame (flat wavefront, dot in the beam) by least squares after a coarse search
of the centre, with the dot area-sampled (:class:`~pipeline.optics.mask.ZernikeDot`'s
``rim="area"``) so that the reference wave has the dot's true area on the q = 4
grid and the residual moves continuously with every parameter. The flat image
does not see the sign of ``sin(theta)`` (``theta`` and ``2 pi - theta`` give the
same one): the fit starts from the nominal delay and keeps its side.

Pure: a :class:`~pipeline.bench.recording.Recording` in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from pipeline.bench.calibration import (DIAMETER_TOLERANCE, MODELS, Calibration, check_reference, model_grid_size,
                                        grey_disk, kept_of, located_image)
from pipeline.bench.fit import search_and_fit
from pipeline.optics.mask import ZernikeDot
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.metrics import relative_residual

#: Parameter scales of the fit vector: log diameter, phase (rad), dot offset x, y (lambda/D).
DOT_SCALES = np.array([0.01, 0.01, 0.01, 0.01])
#: The clear frame's pixels farther than this beyond the located edge are dark in the model (noise only).
EDGE_MARGIN_PX = 1.0


@dataclass(frozen=True)
class DotGeometry:
    """The Zernike dot as the model has it.

    Attributes
    ----------
    diameter : float
        lambda/D of the calibrated pupil.
    phase : float
        Phase delay, radians.
    offset : (float, float)
        The dot's centre relative to the PSF (x, y), lambda/D of the calibrated pupil.
    rim : str
        :class:`~pipeline.optics.mask.ZernikeDot`'s ``rim``.
    """

    diameter: float
    phase: float
    offset: tuple = (0.0, 0.0)
    rim: str = "area"
    #: No pupil magnification or gap depth is fitted for a ZWFS (the clear frame shows them).
    scale: float = 1.0
    gap_depth: float = 1.0

    def vector(self) -> np.ndarray:
        return np.array([np.log(self.diameter), self.phase, *self.offset], float)

    def from_vector(self, v) -> "DotGeometry":
        v = np.asarray(v, float)
        return replace(self, diameter=float(np.exp(v[0])), phase=float(v[1]), offset=(float(v[2]), float(v[3])))


@dataclass
class ZernikeCalibration(Calibration):
    """A Zernike WFS's calibrated model: ``structure`` is the pupil's mean amplitude per pixel,
    ``variance`` the intensity its pixels hold beyond it (see the module), ``geometry`` a
    :class:`DotGeometry`; the grid maps of :class:`~pipeline.bench.calibration.Calibration` apply
    unchanged."""

    variance: np.ndarray | None = None
    #: FourierFilterModel's ``structured``: the area-rim dot by matrix Fourier transforms (False: the FFT grid's)
    structured: bool = True

    def pupil_amplitude(self, geometry=None) -> np.ndarray:
        return self.structure

    def incoherent_grid(self) -> np.ndarray | None:
        if self.variance is None:
            return None
        out = np.zeros((self.n_fft, self.n_fft))
        o, p = (self.n_fft - self.n_pupil) // 2, self.n_pupil
        out[o:o + p, o:o + p] = self.variance
        return out

    def dot(self, geometry: DotGeometry | None = None) -> ZernikeDot:
        """The dot in the model's own units (lambda/D of its pupil array)."""
        g = self.geometry if geometry is None else geometry
        return ZernikeDot(float(g.phase), float(g.diameter) * self.n_pupil / self.diameter, g.rim)

    def model(self, geometry: DotGeometry | None = None) -> FourierFilterModel:
        g = self.geometry if geometry is None else geometry
        k = self.n_pupil / self.diameter
        return FourierFilterModel(self.structure, self.dot(g), n_fft=self.n_fft, dtype=self.dtype,
                                  fft_backend=self.fft_backend, apex_offset=tuple(np.asarray(g.offset) * k),
                                  structured=self.structured)

    def push_phases(self, *args, **kwargs):
        raise TypeError("a Zernike WFS has no pushed pupil frames")


def clear_pupil_image(recording, diameter_tolerance: float = DIAMETER_TOLERANCE):
    """The located pupil image of ``calibration.clear_pupil`` (dark subtracted), checked against the manifest.

    Raises ``ValueError`` naming ``calibration.clear_pupil`` and the numbers.
    """
    return located_image(recording, recording.clear_pupil, "calibration.clear_pupil", diameter_tolerance)


def calibrate_zernike(recording, n_fft: int, dtype=np.complex64, fft_backend="auto",
                      diameter_tolerance: float = DIAMETER_TOLERANCE) -> ZernikeCalibration:
    """The ZWFS model of a ``zernike`` recording: its measured pupil and the nominal dot (area-sampled).

    Raises
    ------
    ValueError
        One line naming the key: the clear frame's pupil (see :func:`clear_pupil_image`), a pupil
        that does not fit the grid (``pupil.diameter_px``), a dot wider than the model's focal
        field (``sensor.dot_diameter``), a reference with no light in the pupil.
    """
    im = clear_pupil_image(recording, diameter_tolerance)
    dark = recording.dark
    clear = recording.clear_pupil - (0 if dark is None else dark)
    n = model_grid_size(im.diameter)
    if 2 * n > n_fft:
        raise ValueError(f"pupil.diameter_px: the calibrated pupil ({im.diameter:.1f} px) does not fit an "
                         f"n_fft = {n_fft} grid (needs n_fft >= {2 * n})")
    cx, cy = im.centre
    x0, y0 = int(round(cx - (n - 1) / 2)), int(round(cy - (n - 1) / 2))
    offset = (cx - x0 - (n - 1) / 2, cy - y0 - (n - 1) / 2)
    rows, cols = clear.shape
    window = np.zeros((n, n))
    ys, xs = slice(max(y0, 0), min(y0 + n, rows)), slice(max(x0, 0), min(x0 + n, cols))
    window[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0] = clear[ys, xs]
    c = np.arange(n) - (n - 1) / 2
    r = np.hypot(*np.meshgrid(c - offset[0], c - offset[1]))
    intensity = np.clip(window / im.level, 0, None) * (r <= im.diameter / 2 + EDGE_MARGIN_PX)
    level = ndimage.maximum_filter(intensity, size=3)
    lit = np.where(level > 0, np.clip(intensity / np.maximum(level, 1e-12), 0, 1), 0.0)
    amplitude = lit * np.sqrt(level)
    ref = recording.reference - (0 if dark is None else dark)
    check_reference(ref, [im])
    start = (n_fft - n) // 2
    cal = ZernikeCalibration(
        n_fft=int(n_fft), structure=amplitude, diameter=float(im.diameter), centres=np.array([im.centre]),
        levels=np.ones(1), origin=(start - x0, start - y0), detector_shape=tuple(recording.detector_shape),
        geometry=DotGeometry(diameter=float(recording.dot_diameter), phase=float(recording.dot_phase)),
        reference=ref, dark=dark, dtype=dtype, fft_backend=fft_backend, pupil_offset=offset,
        variance=np.clip(intensity - amplitude**2, 0, None))
    try:
        cal.dot().field(cal.n_fft, cal.n_fft / cal.n_pupil)
    except ValueError as exc:
        raise ValueError(f"sensor.dot_diameter: {str(exc).partition(': ')[2]}") from None
    return cal


def nominal_zernike(cal: ZernikeCalibration, diameter_px: float) -> ZernikeCalibration:
    """What one would model without calibration: a clear disk of the nominal diameter where the pupil
    was located, the nominal dot, binary, centred on the PSF."""
    n = cal.n_pupil
    disk = np.sqrt(grey_disk(n, float(diameter_px), centre=tuple(float(v) for v in cal.pupil_offset)))
    g = cal.geometry
    return replace(cal, structure=disk, diameter=float(diameter_px), variance=None,
                   geometry=DotGeometry(diameter=g.diameter, phase=g.phase, rim="binary"))


@dataclass
class DotFit:
    """:func:`fit_dot`'s result: the fitted calibration and the reference residuals before and after."""

    calibration: ZernikeCalibration
    reference_before: float
    reference_after: float
    n_evaluations: int
    limit_reached: bool = False
    kept: str = "fitted"
    reference_fitted: float = float("nan")


def reference_residual(cal: ZernikeCalibration, geometry: DotGeometry | None = None) -> float:
    """Relative L2 over the detector of the model's flat image against the reference."""
    flat = np.zeros((cal.n_pupil,) * 2)
    return float(relative_residual(cal.to_detector(cal.model_image(cal.model(geometry), flat)), cal.reference))


def _bounds(cal: ZernikeCalibration, g0: DotGeometry) -> tuple:
    """Where the fit may take the dot: half to twice the nominal diameter (within the model's focal field),
    the delay on the nominal's side of pi (the flat image cannot tell theta from 2 pi - theta), the centre
    within 1 lambda/D of the PSF."""
    field = 0.9 * cal.diameter      # the model's focal field spans n_pupil lambda/D of its array: D px of the pupil
    d_lo, d_hi = 0.5 * g0.diameter, min(2.0 * g0.diameter, field)
    eps = 1e-3
    if g0.phase < np.pi:
        t_lo, t_hi = eps, np.pi
    elif g0.phase > np.pi:
        t_lo, t_hi = np.pi, 2 * np.pi - eps
    else:
        t_lo, t_hi = eps, 2 * np.pi - eps
    lo = np.array([np.log(d_lo), t_lo, -1.0, -1.0])
    hi = np.array([np.log(max(d_hi, d_lo * 1.0001)), t_hi, 1.0, 1.0])
    return lo, hi


def fit_dot(cal: ZernikeCalibration, max_nfev: int = 150, offset_search: float = 0.3, offset_steps: int = 7,
            threads: int = 1) -> DotFit:
    """Fit the dot's diameter, phase delay and centre to the reference frame by least squares.

    Bounded (:func:`_bounds`): half to twice the nominal diameter, the delay on the nominal's side of pi,
    the centre within 1 lambda/D of the PSF.

    Parameters
    ----------
    cal : ZernikeCalibration
    max_nfev : int
        Most residual evaluations of the least squares (each is one model image).
    offset_search, offset_steps : float, int
        The coarse search of the dot's centre: ``offset_steps``^2 points over
        +-``offset_search`` lambda/D (the residual has local minima in it).
    threads : int
        Threads of the coarse search and of the Jacobian's columns (the result does not depend on it).
    """
    from concurrent.futures import ThreadPoolExecutor

    if int(threads) != threads or threads < 1:
        raise ValueError(f"threads: must be an integer >= 1, got {threads}")
    work = replace(cal, dtype=np.complex128)   # finite differences need more than complex64's digits
    before = reference_residual(cal)
    norm = cal.reference / cal.reference.sum()
    scale = float(np.sqrt((norm**2).sum()))
    flat = np.zeros((cal.n_pupil,) * 2)
    g0 = cal.geometry
    grid = [g0.from_vector([np.log(g0.diameter), g0.phase, ox, oy])
            for ox in np.linspace(-offset_search, offset_search, offset_steps)
            for oy in np.linspace(-offset_search, offset_search, offset_steps)]

    def image_residual(v):
        m = work.to_detector(work.model_image(work.model(g0.from_vector(v)), flat))
        return ((m / m.sum() - norm) / scale).ravel()

    with ThreadPoolExecutor(int(threads)) as pool:
        v, sol = search_and_fit(lambda g: reference_residual(work, g), grid, g0.vector(), before, image_residual,
                                DOT_SCALES, max_nfev, pool.map, bounds=_bounds(cal, g0), vector=lambda g: g.vector())
    fitted = replace(cal, geometry=g0.from_vector(v))
    after = reference_residual(fitted)
    kept, reference_fitted = "fitted", after
    if after > before:   # never hand back a model worse on the reference than the calibrated one
        fitted, after, kept = cal, before, "calibrated"
    return DotFit(calibration=fitted, reference_before=before, reference_after=after, n_evaluations=int(sol.nfev),
                  limit_reached=bool(sol.status == 0), kept=kept, reference_fitted=reference_fitted)


def calibrate_and_fit_zernike(recording, n_fft: int, dtype=np.complex64, fft_backend="auto", fit: bool = True,
                              max_nfev: int = 150, diameter_tolerance: float = DIAMETER_TOLERANCE,
                              threads: int = 1) -> dict:
    """:func:`pipeline.bench.procedure.calibrate_and_fit` for a Zernike WFS: the kept model and its figures.

    Returns
    -------
    dict of ndarray
        The kept model (``structure``: mean pupil amplitude, ``variance``, ``diameter`` [px],
        ``pupil_offset`` [px], ``dot_diameter`` [lambda/D], ``dot_phase`` [rad], ``dot_offset``
        [lambda/D], ``dot_rim``: 0 binary / 1 area, ``model_kept``), the nominal dot
        (``dot_diameter_nominal``, ``dot_phase_nominal``), the located pupil (``centres``,
        ``diameter_calibrated``, ``origin``), the reference residuals of the three models
        (``residual_nominal``, ``residual_before``, ``residual_fitted``, ``residual_after``), the
        flat images in counts (``reference_before``, ``reference_after``), ``nfev``,
        ``fit_limit_reached`` and ``pupil`` (the kept amplitude).
    """
    cal = calibrate_zernike(recording, n_fft, dtype=dtype, fft_backend=fft_backend,
                            diameter_tolerance=diameter_tolerance)
    res = fit_dot(cal, max_nfev=max_nfev, threads=threads) if fit else None
    models = {"nominal": nominal_zernike(cal, recording.diameter_px), "calibrated": cal}
    if res is not None and res.kept == "fitted":
        models["fitted"] = res.calibration
    residual = {k: reference_residual(m) for k, m in models.items()}
    kept = kept_of(residual)
    model = models[kept]
    flat = np.zeros((cal.n_pupil,) * 2)

    def counts(c):
        im = c.to_detector(c.model_image(c.model(), flat))
        return im * cal.reference.sum() / im.sum()

    g = model.geometry
    return {
        "structure": model.structure, "pupil": model.structure,
        "variance": np.zeros_like(model.structure) if model.variance is None else model.variance,
        "diameter": np.float64(model.diameter), "pupil_offset": np.asarray(model.pupil_offset, float),
        "dot_diameter": np.float64(g.diameter), "dot_phase": np.float64(g.phase),
        "dot_offset": np.asarray(g.offset, float), "dot_rim": np.int8(g.rim == "area"),
        "dot_diameter_nominal": np.float64(recording.dot_diameter),
        "dot_phase_nominal": np.float64(recording.dot_phase),
        "model_kept": np.int8(MODELS.index(kept)), "diameter_calibrated": np.float64(cal.diameter),
        "centres": cal.centres, "levels": cal.levels, "origin": np.asarray(cal.origin),
        "residual_nominal": np.float64(residual["nominal"]), "residual_before": np.float64(residual["calibrated"]),
        "residual_fitted": np.float64(res.reference_fitted if res else np.nan),
        "residual_after": np.float64(residual[kept]),
        "reference_before": counts(cal), "reference_after": counts(model),
        "nfev": np.int64(res.n_evaluations if res else 0),
        "fit_limit_reached": np.int8(bool(res.limit_reached) if res else 0),
    }


def kept_zernike_model(arrays: dict, recording, n_fft: int, dtype=np.complex64, fft_backend="auto"):
    """The :class:`ZernikeCalibration` of the kept model, rebuilt from :func:`calibrate_and_fit_zernike`'s arrays."""
    ref = recording.reference - (0 if recording.dark is None else recording.dark)
    variance = np.asarray(arrays["variance"])
    return ZernikeCalibration(
        n_fft=int(n_fft), structure=np.asarray(arrays["structure"]), diameter=float(arrays["diameter"]),
        centres=np.asarray(arrays["centres"]), levels=np.asarray(arrays["levels"]),
        origin=tuple(int(v) for v in arrays["origin"]), detector_shape=tuple(recording.detector_shape),
        geometry=DotGeometry(diameter=float(arrays["dot_diameter"]), phase=float(arrays["dot_phase"]),
                             offset=tuple(float(v) for v in arrays["dot_offset"]),
                             rim="area" if int(arrays["dot_rim"]) else "binary"),
        reference=ref, dark=recording.dark, dtype=dtype, fft_backend=fft_backend,
        pupil_offset=tuple(float(v) for v in arrays["pupil_offset"]),
        variance=variance if np.any(variance) else None)
