"""The faceted pyramids on the bench: the 4-sided nPWFS (the paper's, SEAL's) and the 3-sided one.

Both are calibrated alike (:mod:`pipeline.bench.calibration`: the pupil images of frames pushed towards each
face, then the least-squares fit of every face's tilt, the apex offset and the pupil's scale:
:func:`pipeline.bench.fit.fit`); they differ in their faces: a 4-sided pyramid's frames are labelled by
quadrant (``calibration.pupil_quadrants``), a 3-sided one's by push direction (``calibration.pupil_directions``,
degrees).
"""

from __future__ import annotations

import numpy as np

from pipeline.bench.calibration import (MODELS, QUADRANTS, BenchGeometry, Calibration, model_grid_size, calibrate,
                                        face_pushes, kept_of, nominal, pupil_images, recording_pushes)
from pipeline.bench.fit import fit as fit_model
from pipeline.bench.fit import model_frames
from pipeline.bench.sensors.base import BenchSensor, variable
from pipeline.rounding import rounded
from pipeline.optics.mask import QUADRANT_SIGNS, FacetedPyramid
from pipeline.reconstruct.metrics import relative_residual

#: The 3-sided pyramid's calibration pushes, degrees from +x towards +y (the synthesiser's).
PYRAMID3_DIRECTIONS = (90.0, 210.0, 330.0)
_DOT_KEYS = ("dot_diameter", "dot_phase")


class FourSidedPyramid(BenchSensor):
    """The 4-sided nPWFS: four pupil images, frames labelled by quadrant."""

    kind = "pyramid"
    format_version = 1
    n_faces = 4

    # -- reading ---------------------------------------------------------------------------------------
    def read_sensor_block(self, reader, block):
        for key in _DOT_KEYS:
            if key in block:
                reader.fail(f"sensor.{key}", f"only a zernike sensor has a dot, this one is a {self.kind!r}")
        return {}

    def read_calibration(self, reader, cal, shape):
        if isinstance(cal, dict) and "clear_pupil" in cal:
            reader.fail("calibration.clear_pupil", f"only a zernike recording has a clear pupil frame, this is a "
                                                   f"{self.kind!r}")
        key_f = "calibration.pupil_frames"
        name = reader.get(cal, "pupil_frames", key_f)
        frames = reader.detector(reader.fits(name, key_f, 3), key_f, name, shape)
        if frames.shape[0] != self.n_faces:
            reader.fail(key_f, f"expected {self.n_faces} frames (one per face of the {self.kind!r}), got "
                               f"{frames.shape[0]}", reader.resolve(name, key_f))
        return {"pupil_frames": frames, "clear_pupil": None, **self._labels(reader, cal)}

    def _labels(self, reader, cal) -> dict:
        key_q, key_d = "calibration.pupil_quadrants", "calibration.pupil_directions"
        if "pupil_directions" in cal:
            reader.fail(key_d, "a 4-sided pyramid's frames are labelled by calibration.pupil_quadrants")
        quadrants = reader.get(cal, "pupil_quadrants", key_q)
        if not isinstance(quadrants, list) or len(quadrants) != 4:
            reader.fail(key_q, f"expected 4 labels, one per pupil frame, got {quadrants!r}")
        for q in quadrants:
            if q not in QUADRANTS:
                reader.fail(key_q, f"unknown label {q!r} (expected one of {list(QUADRANTS)})")
        if len(set(quadrants)) != 4:
            reader.fail(key_q, f"repeated label in {quadrants!r}")
        return {"pupil_quadrants": tuple(quadrants), "pupil_directions": ()}

    # -- the procedure ---------------------------------------------------------------------------------
    def faces(self, recording):
        return face_pushes(recording)

    def recording_pushes(self, recording):
        return recording_pushes(recording)

    def grid_size(self, recording, diameter_tolerance):
        return model_grid_size(float(np.mean([im.diameter for im in pupil_images(recording, diameter_tolerance)])))

    def calibrate(self, recording, n_fft, dtype, fft_backend, diameter_tolerance):
        return calibrate(recording, n_fft, dtype=dtype, fft_backend=fft_backend,
                         diameter_tolerance=diameter_tolerance)

    def calibrate_and_fit(self, recording, n_fft, dtype, fft_backend, fit, max_nfev, diameter_tolerance, threads):
        """The arrays of :func:`pipeline.bench.procedure.calibrate_and_fit` (named there)."""
        cal = self.calibrate(recording, n_fft, dtype, fft_backend, diameter_tolerance)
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
            "apex_offset": np.asarray(g.apex_offset), "scale": np.float64(g.scale),
            "gap_depth": np.float64(g.gap_depth), "model_kept": np.int8(MODELS.index(kept)), "pupil": model.pupil,
            "diameter_calibrated": np.float64(cal.diameter), "tilts_calibrated": cal.geometry.tilts_px,
            "centres": cal.centres, "levels": cal.levels, "origin": np.asarray(cal.origin),
            "residual_nominal": np.float64(residual["nominal"]),
            "residual_before": np.float64(residual["calibrated"]),
            "residual_fitted": np.float64(res.reference_fitted if res else np.nan),
            "residual_after": np.float64(residual[kept]),
            "pupil_before": relative_residual(before[1:], pupils), "pupil_after": relative_residual(after[1:], pupils),
            # Model flat images in counts: the gain is the model's flux over the detector / the reference's.
            "reference_before": before[0] * cal.reference.sum() / before[0].sum(),
            "reference_after": after[0] * cal.reference.sum() / after[0].sum(),
            "nfev": np.int64(res.n_evaluations if res else 0),
            "fit_limit_reached": np.int8(bool(res.limit_reached) if res else 0),
        }

    def kept_model(self, arrays, recording, n_fft, dtype, fft_backend):
        ref = recording.reference - (0 if recording.dark is None else recording.dark)
        geometry = BenchGeometry(tilts_px=np.asarray(arrays["tilts"]),
                                 apex_offset=tuple(float(v) for v in arrays["apex_offset"]),
                                 scale=float(arrays["scale"]), gap_depth=float(arrays["gap_depth"]))
        return Calibration(n_fft=int(n_fft), structure=np.asarray(arrays["structure"]),
                           diameter=float(arrays["diameter"]), centres=np.asarray(arrays["centres"]),
                           levels=np.asarray(arrays["levels"]), origin=tuple(int(v) for v in arrays["origin"]),
                           detector_shape=tuple(recording.detector_shape), geometry=geometry, reference=ref,
                           dark=recording.dark, dtype=dtype, fft_backend=fft_backend)

    # -- the store -------------------------------------------------------------------------------------
    def calibration_variables(self):
        v = variable
        return {
            "gap_depth": v(units="1", description="fitted depth of the measured gaps (1: as measured, 0: none)"),
            "face_tilts": v(("face", "axis"), "px", "fitted image displacement per face"),
            "face_tilts_calibrated": v(("face", "axis"), "px", "from the pupil positions"),
            "pupil_centres": v(("face", "axis"), "px", "measured pupil-image centres"),
            "face_levels": v(("face",), description="pupil-frame interior level per face / their mean"),
            "apex_offset": v(("axis",), "lambda/D", "fitted PSF position on the apex"),
            "pupil_scale": v(units="1", description="fitted magnification of the calibrated pupil"),
            "pupil_residual_before": v(("face",), description="relative L2 of the model's pupil frames"),
            "pupil_residual_after": v(("face",), description="the same after the fit"),
        }

    def calibration_coords(self, recording):
        return {"face": np.asarray([q if isinstance(q, str) else f"{q:g}" for q in self.faces(recording)])}

    def calibration_values(self, arrays, recording):
        frames = self.recording_pushes(recording)
        order = [frames.index(q) for q in self.faces(recording)]   # recording order -> face order
        a = arrays
        return {"face_tilts": a["tilts"], "face_tilts_calibrated": a["tilts_calibrated"],
                "pupil_centres": a["centres"], "face_levels": a["levels"], "apex_offset": a["apex_offset"],
                "pupil_scale": a["scale"], "gap_depth": a["gap_depth"],
                "pupil_residual_before": a["pupil_before"][order], "pupil_residual_after": a["pupil_after"][order]}

    def stored_here(self, calibration):
        return "face" in calibration.dims and calibration.sizes["face"] == self.n_faces

    def calibration_summary(self, c):
        faces = [str(f) for f in c["face"].values]
        return {
            "pupil_scale": rounded(c["pupil_scale"], 5), "gap_depth": rounded(c["gap_depth"], 3),
            "face_tilts": {f: [rounded(v, 3) for v in c["face_tilts"].values[i]] for i, f in enumerate(faces)},
            "pupil_centres": {f: [rounded(v, 3) for v in c["pupil_centres"].values[i]] for i, f in enumerate(faces)},
            "apex_offset": [rounded(v, 4) for v in c["apex_offset"].values],
            "face_levels": {f: rounded(c["face_levels"].values[i]) for i, f in enumerate(faces)},
            "pupil_residual_before": rounded(np.mean(c["pupil_residual_before"].values)),
            "pupil_residual_after": rounded(np.mean(c["pupil_residual_after"].values))}

    # -- the synthesiser -------------------------------------------------------------------------------
    def span(self, spec):
        reach = np.abs(self.nominal_tilts(spec)).max() * (1 + spec.face_error)
        return spec.pupil_px * (2 * reach + 1) + 4

    def nominal_tilts(self, spec):
        return QUADRANT_SIGNS * spec.separation / 2

    def synthetic_tilts(self, spec, diameter, errors):
        # this product's order is the one the 4-sided recordings were always written with (their bits)
        return QUADRANT_SIGNS * spec.separation * diameter / 2 * errors

    def calibration_pushes(self, offset):
        push = offset / np.sqrt(2)
        return [(push * sx, push * sy) for sx, sy in QUADRANT_SIGNS]

    def calibration_manifest(self, offset):
        return {"pupil_frames": "pupil_calibration.fits", "pupil_quadrants": list(QUADRANTS),
                "offset_lambda_over_d": float(offset), "reference": "reference.fits"}

    def recording_name(self, spec, seed):
        return f"synthetic-{spec.simulator}-{spec.orientation}-seed{seed}"


class ThreeSidedPyramid(FourSidedPyramid):
    """The 3-sided pyramid: three pupil images, frames labelled by push direction (degrees)."""

    kind = "pyramid3"
    format_version = 2
    n_faces = 3
    detector_over_pupil = 300 / 106

    def _labels(self, reader, cal):
        key_q, key_d = "calibration.pupil_quadrants", "calibration.pupil_directions"
        if "pupil_quadrants" in cal:
            reader.fail(key_q, "a 3-sided pyramid's frames are labelled by calibration.pupil_directions (degrees)")
        directions = reader.get(cal, "pupil_directions", key_d)
        if not isinstance(directions, list) or len(directions) != 3:
            reader.fail(key_d, f"expected 3 directions (degrees), one per pupil frame, got {directions!r}")
        directions = [reader.number(v, key_d, positive=False) for v in directions]
        if not all(0 <= v < 360 for v in directions) or len(set(directions)) != 3:
            reader.fail(key_d, f"expected 3 distinct directions in [0, 360) degrees, got {directions}")
        return {"pupil_quadrants": (), "pupil_directions": tuple(directions)}

    def check_synthesis(self, spec):
        if spec.orientation != "normal":
            raise ValueError("orientation: a 3-sided pyramid is simulated in the normal orientation only")

    def nominal_tilts(self, spec):
        return np.asarray(FacetedPyramid.three_sided(spec.separation).tilts)

    def synthetic_tilts(self, spec, diameter, errors):
        return BenchSensor.synthetic_tilts(self, spec, diameter, errors)

    def calibration_pushes(self, offset):
        return [(offset * np.cos(np.deg2rad(a)), offset * np.sin(np.deg2rad(a))) for a in PYRAMID3_DIRECTIONS]

    def calibration_manifest(self, offset):
        return {"pupil_frames": "pupil_calibration.fits", "pupil_directions": list(PYRAMID3_DIRECTIONS),
                "offset_lambda_over_d": float(offset), "reference": "reference.fits"}

    def recording_name(self, spec, seed):
        return BenchSensor.recording_name(self, spec, seed)


__all__ = ["FourSidedPyramid", "ThreeSidedPyramid", "PYRAMID3_DIRECTIONS"]
