"""The Zernike WFS on the bench: one pupil image, a clear-pupil frame, the dot's diameter, delay and centre fitted.

Calibrated by :mod:`pipeline.bench.zernike_calibration` (the clear pupil's grey amplitude, then the dot fitted to
the reference frame); a replay of its frames also reads N'Diaye et al.'s analytic formula on the kept model.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.bench.calibration import model_grid_size
from pipeline.bench.sensors.base import BenchSensor, variable
from pipeline.rounding import rounded
from pipeline.bench.zernike_calibration import (calibrate_and_fit_zernike, calibrate_zernike, clear_pupil_image,
                                                kept_zernike_model)


class ZernikeSensor(BenchSensor):
    """The Zernike WFS: ``sensor.dot_diameter`` [lambda/D] and ``sensor.dot_phase`` [rad] nominal."""

    kind = "zernike"

    # -- reading ---------------------------------------------------------------------------------------
    def read_sensor_block(self, reader, block):
        d = reader.number(reader.get(block, "dot_diameter", "sensor.dot_diameter"), "sensor.dot_diameter",
                          positive=False)
        if not d > 0:
            reader.fail("sensor.dot_diameter", f"must be > 0 lambda/D, got {d:g}")
        theta = reader.number(reader.get(block, "dot_phase", "sensor.dot_phase"), "sensor.dot_phase", positive=False)
        if not 0 < theta < 2 * math.pi:
            reader.fail("sensor.dot_phase", f"must be in (0, 2 pi) radians, got {theta:g}")
        return {"dot_diameter": d, "dot_phase": theta}

    def read_calibration(self, reader, cal, shape):
        for key in ("pupil_frames", "pupil_quadrants", "pupil_directions"):
            if isinstance(cal, dict) and key in cal:
                reader.fail(f"calibration.{key}", "a zernike recording has no pushed pupil frames: its pupil is "
                                                  "calibration.clear_pupil")
        name = reader.get(cal, "clear_pupil", "calibration.clear_pupil")
        clear = reader.detector(reader.fits(name, "calibration.clear_pupil", 2), "calibration.clear_pupil", name,
                                shape)
        return {"pupil_frames": None, "pupil_quadrants": (), "pupil_directions": (), "clear_pupil": clear}

    # -- the procedure ---------------------------------------------------------------------------------
    def grid_size(self, recording, diameter_tolerance):
        return model_grid_size(clear_pupil_image(recording, diameter_tolerance).diameter)

    def calibrate(self, recording, n_fft, dtype, fft_backend, diameter_tolerance):
        return calibrate_zernike(recording, n_fft, dtype=dtype, fft_backend=fft_backend,
                                 diameter_tolerance=diameter_tolerance)

    def calibrate_and_fit(self, recording, n_fft, dtype, fft_backend, fit, max_nfev, diameter_tolerance, threads):
        """:func:`pipeline.bench.zernike_calibration.calibrate_and_fit_zernike` (its arrays are named there)."""
        return calibrate_and_fit_zernike(recording, n_fft, dtype=dtype, fft_backend=fft_backend, fit=fit,
                                         max_nfev=max_nfev, diameter_tolerance=diameter_tolerance, threads=threads)

    def kept_model(self, arrays, recording, n_fft, dtype, fft_backend):
        return kept_zernike_model(arrays, recording, n_fft, dtype=dtype, fft_backend=fft_backend)

    # -- the store -------------------------------------------------------------------------------------
    def calibration_variables(self):
        v = variable
        return {
            "pupil_variance": v(("y", "x"), "1", "intensity the pupil's pixels hold beyond their mean "
                                "amplitude squared (edges crossing them)"),
            "pupil_centre": v(("axis",), "px", "located centre of the clear pupil"),
            "dot_diameter": v(units="lambda/D", description="fitted dot diameter"),
            "dot_phase": v(units="rad", description="fitted phase delay of the dot"),
            "dot_offset": v(("axis",), "lambda/D", "fitted dot centre from the PSF"),
            "dot_diameter_nominal": v(units="lambda/D", description="the manifest's dot diameter"),
            "dot_phase_nominal": v(units="rad", description="the manifest's dot phase"),
        }

    def calibration_values(self, arrays, recording):
        a = arrays
        return {"pupil_variance": a["variance"], "pupil_centre": np.asarray(a["centres"])[0],
                "dot_diameter": a["dot_diameter"], "dot_phase": a["dot_phase"], "dot_offset": a["dot_offset"],
                "dot_diameter_nominal": a["dot_diameter_nominal"], "dot_phase_nominal": a["dot_phase_nominal"]}

    def stored_here(self, calibration):
        return "dot_diameter" in calibration

    def calibration_summary(self, c):
        return {"pupil_centre": [rounded(v, 3) for v in c["pupil_centre"].values],
                "dot_diameter": rounded(c["dot_diameter"]), "dot_phase": rounded(c["dot_phase"]),
                "dot_offset": [rounded(v, 4) for v in c["dot_offset"].values],
                "dot_diameter_nominal": rounded(c["dot_diameter_nominal"]),
                "dot_phase_nominal": rounded(c["dot_phase_nominal"])}

    def phase_set_variables(self, with_truth):
        v = variable
        out = {"phase_analytic": v(("frame", "y", "x"), "rad", "N'Diaye's formula"),
               "clipped_analytic": v(("frame",), description="pupil pixels beyond the formula's turning point",
                                     dtype=np.int32)}
        if with_truth:
            out.update({"error_analytic": v(("frame",), description="eps of phase_analytic, full pupil"),
                        "error_analytic_interior": v(("frame",), description="eps on the eroded pupil")})
        return out

    def ramp_set_variables(self):
        v = variable
        return {"measured_analytic": v(("amplitude",), "rad", "N'Diaye's formula, injected mode"),
                "clipped_analytic": v(("amplitude",), description="pupil pixels beyond the formula's turning "
                                      "point (root taken there)", dtype=np.int32)}

    # -- the synthesiser -------------------------------------------------------------------------------
    def check_synthesis(self, spec):
        if not (spec.dot_diameter > 0 and 0 < spec.dot_phase < 2 * np.pi):
            raise ValueError(f"dot_diameter, dot_phase: must be > 0 and in (0, 2 pi), got {spec.dot_diameter}, "
                             f"{spec.dot_phase}")
        for key in ("dot_diameter_error", "dot_phase_error"):
            if not 0 <= getattr(spec, key) < 0.5:
                raise ValueError(f"{key}: must be in [0, 0.5), got {getattr(spec, key)}")
        if spec.dot_offset < 0:
            raise ValueError(f"dot_offset: must be >= 0, got {spec.dot_offset}")

    def synthetic_dot(self, spec, rng):
        size, depth = 1 + rng.uniform(-1, 1, 2) * [spec.dot_diameter_error, spec.dot_phase_error]
        r_off, a_off = spec.dot_offset * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        return (float(spec.dot_phase * depth), float(spec.dot_diameter * size),
                (float(r_off * np.cos(a_off)), float(r_off * np.sin(a_off))))

    def span(self, spec):
        return spec.pupil_px + 8

    def calibration_manifest(self, offset):
        return {"clear_pupil": "clear_pupil.fits", "reference": "reference.fits"}

    def sensor_manifest(self, spec):
        return {"kind": self.kind, "dot_diameter": float(spec.dot_diameter), "dot_phase": float(spec.dot_phase)}


__all__ = ["ZernikeSensor"]
