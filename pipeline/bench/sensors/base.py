"""What a bench sensor kind must say: the interface of :data:`pipeline.bench.sensors.BENCH_SENSORS`' entries."""

from __future__ import annotations

import numpy as np


def variable(dims=(), units: str = "", description: str = "", dtype=None) -> dict:
    """A stored variable's declaration as plain data (the replay study makes its store's variables of them;
    ``dtype`` None: the store's default, float32)."""
    out = {"dims": tuple(dims), "units": units, "description": description}
    return out if dtype is None else {**out, "dtype": dtype}


class BenchSensor:
    """One sensor kind on the bench (``sensor.kind`` of a recording): subclass it and register an instance.

    Attributes
    ----------
    kind : str
        The recording's ``sensor.kind`` (and the ``system.mask.kind`` its model is).
    format_version : int
        The recording format the synthesiser writes for it (1: ``bench-recording/1``, a 4-sided pyramid's).
    detector_over_pupil : float
        The synthesiser's default square detector, in pupil diameters.
    n_faces : int
        Pupil images of pushed calibration frames (0: a clear-pupil frame instead).
    """

    kind = ""
    format_version = 2
    detector_over_pupil = 240 / 106
    n_faces = 0

    # -- reading and checking a recording (pipeline.bench.recording) -----------------------------------
    def read_sensor_block(self, reader, block: dict) -> dict:
        """The ``sensor`` block's keys beyond ``kind`` (the :class:`Recording`'s fields), refusing any this kind
        has not (``reader.fail(key, why)``)."""
        return {}

    def read_calibration(self, reader, cal: dict, shape) -> dict:
        """The calibration frames (``pupil_frames``, ``pupil_quadrants``, ``pupil_directions``, ``clear_pupil``
        of the :class:`Recording`), every refusal of the format's list."""
        raise NotImplementedError

    # -- locating, calibrating, fitting, keeping (pipeline.bench.procedure) -----------------------------
    def faces(self, recording) -> tuple:
        """The pushes of the calibration frames in the order the calibration stores its faces (none: ``()``)."""
        return ()

    def recording_pushes(self, recording) -> tuple:
        """The same in the recording's frame order."""
        return ()

    def grid_size(self, recording, diameter_tolerance: float) -> int:
        """Pixels across the model pupil the calibration builds."""
        raise NotImplementedError

    def calibrate(self, recording, n_fft: int, dtype, fft_backend, diameter_tolerance: float):
        """The calibrated model, without the fit (every refusal of the calibration)."""
        raise NotImplementedError

    def calibrate_and_fit(self, recording, n_fft: int, dtype, fft_backend, fit: bool, max_nfev: int,
                          diameter_tolerance: float, threads: int) -> dict:
        """The kept model (of nominal, calibrated and fitted: the lowest reference residual) and its figures of
        merit, as arrays (what the cache holds; :func:`pipeline.bench.procedure.calibrate_and_fit`)."""
        raise NotImplementedError

    def kept_model(self, arrays: dict, recording, n_fft: int, dtype, fft_backend):
        """The kept model rebuilt from :meth:`calibrate_and_fit`'s arrays."""
        raise NotImplementedError

    # -- what the replay stores of the calibration (studies/bench_replay.py) ------------------------------
    def calibration_variables(self) -> dict:
        """``{name: variable(...)}`` of this kind's calibration, beyond every kind's."""
        return {}

    def calibration_coords(self, recording) -> dict:
        """Coordinates those variables need beyond every kind's (e.g. ``face``)."""
        return {}

    def calibration_values(self, arrays: dict, recording) -> dict:
        """The values of :meth:`calibration_variables` from :meth:`calibrate_and_fit`'s arrays."""
        return {}

    def stored_here(self, calibration) -> bool:
        """Whether a stored calibration group (a Dataset) is this kind's."""
        raise NotImplementedError

    def calibration_summary(self, calibration) -> dict:
        """The summary's calibration entries of this kind, from the stored group."""
        return {}

    def phase_set_variables(self, with_truth: bool) -> dict:
        """Variables a phase set stores beyond every kind's (``{name: variable(...)}``)."""
        return {}

    def ramp_set_variables(self) -> dict:
        """Variables a Zernike-ramp set stores beyond every kind's."""
        return {}

    # -- what the synthesiser writes (pipeline.bench.synthesize) --------------------------------------------
    def check_synthesis(self, spec) -> None:
        """Refuse a :class:`~pipeline.bench.synthesize.BenchSpec` this kind cannot be synthesised at."""

    def span(self, spec) -> float:
        """Detector pixels a window centred on the optical axis needs to hold every pupil image."""
        raise NotImplementedError

    def nominal_tilts(self, spec) -> np.ndarray:
        """Per face, the image displacement in pupil diameters of a perfect mask."""
        return np.zeros((0, 2))

    def synthetic_tilts(self, spec, diameter: float, errors: np.ndarray) -> np.ndarray:
        """Per face, the true image displacement [px] of the synthesised mask, ``errors`` (n_faces, 2) the
        relative errors drawn."""
        return self.nominal_tilts(spec)[: self.n_faces] * diameter * errors

    def synthetic_dot(self, spec, rng):
        """The synthesised focal dot ``(phase [rad], diameter [lambda/D], offset (x, y) [lambda/D])`` drawn from
        ``rng`` with the spec's errors, or None: a mask without one (then nothing is drawn)."""
        return None

    def calibration_pushes(self, offset: float) -> list:
        """The calibration frames' PSF pushes (x, y) [lambda/D] at ``offset`` lambda/D, in recording order."""
        return []

    def calibration_manifest(self, offset: float) -> dict:
        """The manifest's ``calibration`` block (files as the synthesiser names them)."""
        raise NotImplementedError

    def sensor_manifest(self, spec) -> dict:
        """The manifest's ``sensor`` block (a version-2 recording's)."""
        return {"kind": self.kind}

    def recording_name(self, spec, seed: int) -> str:
        return f"synthetic-{self.kind}-{spec.simulator}-seed{seed}"


__all__ = ["BenchSensor", "variable"]
