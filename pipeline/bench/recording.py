"""Reading and writing bench recordings (``bench-recording/1`` and ``/2``, ``shared/recording-format.md``).

Version 2 names the sensor (``sensor.kind``: ``pyramid``, ``pyramid3`` or
``zernike``) and its calibration frames: four pushed pupil frames for the
pyramid (as version 1), three labelled by the push's direction for the
3-sided pyramid, a clear-pupil frame for the Zernike WFS. A version-1
recording reads as a version-2 ``pyramid`` one.

A recording is a directory holding ``recording.yaml`` (the manifest, read
with YAML's safe loader only) and FITS frames (read with astropy, never
unpickled). :func:`read_recording` validates everything the format lists and
refuses a defect with :class:`RecordingError`, whose message is one line
naming the file and the manifest key. Manifest paths are relative to the
recording directory; one that leaves it is refused.
"""

from __future__ import annotations

import hashlib
import os
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from pipeline.bench.sensors import BENCH_SENSORS
from pipeline.optics.mask import QUADRANTS

FORMAT = "bench-recording/1"
FORMAT_2 = "bench-recording/2"
#: The format strings a reader takes, by version.
FORMATS = {FORMAT: 1, FORMAT_2: 2}
#: ``sensor.kind`` of a version-2 recording (the mask kinds of ``system.mask.kind`` a bench can record).
SENSORS = tuple(BENCH_SENSORS)
MANIFEST = "recording.yaml"
#: The quadrant labels of ``calibration.pupil_quadrants`` (x = columns, y = rows): the mask's face order.
QUADRANT_LABELS = QUADRANTS
KINDS = ("zernike", "phase")
_NAME = re.compile(r"^[a-z0-9_]+$")


class RecordingError(ValueError):
    """A recording that cannot be read; the message names the file and the key."""


@dataclass
class MeasurementSet:
    """One measurement set of a recording.

    Attributes
    ----------
    name, kind : str
        ``kind`` is ``"zernike"`` or ``"phase"``.
    frames : ndarray, shape (n, rows, cols)
        Detector counts (dark not subtracted).
    noll : int or None
        Noll index of the mode (``zernike`` sets).
    amplitudes : ndarray or None, shape (n,)
        Radians rms per frame (``zernike`` sets).
    truth : ndarray or None, shape (n, P, P)
        Injected phases, radians, detector orientation (``phase`` sets, optional).
    focal_frames : ndarray or None, shape (n, h, w)
        PSF-camera frames of this set (f-GS), if the recording has them.
    """

    name: str
    kind: str
    frames: np.ndarray
    noll: int | None = None
    amplitudes: np.ndarray | None = None
    truth: np.ndarray | None = None
    focal_frames: np.ndarray | None = None


@dataclass
class Recording:
    """A validated bench recording, arrays as float64.

    Attributes
    ----------
    path : pathlib.Path
        The recording directory.
    name : str
    wavelength : float
        Metres.
    detector_shape : (int, int)
    dark : ndarray or None, shape (rows, cols)
    diameter_px : float
        Nominal pupil diameter on the detector, pixels.
    pupil_frames : ndarray or None, shape (4 or 3, rows, cols)
        The pushed pupil frames (pyramids; None for a Zernike WFS).
    pupil_quadrants : tuple of str
        Per pupil frame, the direction the PSF was pushed (:data:`QUADRANT_LABELS`; pyramid only, else empty).
    offset_lambda_over_d : float
        How far it was pushed, lambda/D (20 when the manifest does not say).
    reference : ndarray, shape (rows, cols)
        The flat (best-flat) wavefront (for a Zernike WFS: dot in the beam).
    sensor : str
        :data:`SENSORS`: ``pyramid`` for every version-1 recording.
    version : int
        The manifest's format version (1 or 2).
    pupil_directions : tuple of float
        ``pyramid3``: per pupil frame, the push's direction, degrees counter-clockwise from +x towards +y.
    clear_pupil : ndarray or None, shape (rows, cols)
        ``zernike``: the pupil imaged with the dot out of the beam (any scale).
    dot_diameter, dot_phase : float or None
        ``zernike``: the dot's nominal diameter (lambda/D at ``wavelength``) and phase delay (radians).
    sets : list of MeasurementSet
    focal_sampling : float or None
        Shannon factor of the PSF camera, if any.
    digest : str
        SHA-256 of the manifest and every file it names (what a results store is tied to).
    """

    path: Path
    name: str
    wavelength: float
    detector_shape: tuple
    dark: np.ndarray | None
    diameter_px: float
    pupil_frames: np.ndarray
    pupil_quadrants: tuple
    offset_lambda_over_d: float
    reference: np.ndarray
    sets: list = field(default_factory=list)
    focal_sampling: float | None = None
    digest: str = ""
    sensor: str = "pyramid"
    version: int = 1
    pupil_directions: tuple = ()
    clear_pupil: np.ndarray | None = None
    dot_diameter: float | None = None
    dot_phase: float | None = None

    @property
    def pupil_px(self) -> int:
        """``P``: pixels across the truth and reconstruction grids (the nominal diameter, rounded)."""
        return int(round(self.diameter_px))

    def set(self, name: str) -> MeasurementSet:
        return next(s for s in self.sets if s.name == name)


class _Reader:
    """Validation state: the directory, the manifest and the files read so far."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.manifest_path = folder / MANIFEST
        self.files: list[Path] = []

    def fail(self, key: str, why: str, file: Path | None = None):
        where = file if file is not None else self.manifest_path
        raise RecordingError(f"{where}: {key}: {why}")

    # -- manifest values ----------------------------------------------------------
    def get(self, node: dict, key: str, path: str, required: bool = True):
        if not isinstance(node, dict):
            self.fail(path.rsplit(".", 1)[0] or path, "expected a mapping")
        if key not in node or node[key] is None:
            if required:
                self.fail(path, "missing required key")
            return None
        return node[key]

    def number(self, value, path: str, positive: bool = True) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(path, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            self.fail(path, f"must be > 0, got {value!r}")
        return float(value)

    # -- files -------------------------------------------------------------------
    def resolve(self, value, key: str) -> Path:
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a file name relative to the recording, got {value!r}")
        if Path(value).is_absolute():
            self.fail(key, f"{value!r} is an absolute path; manifest paths are relative to {self.folder}")
        path = (self.folder / value).resolve()
        if not path.is_relative_to(self.folder):
            self.fail(key, f"{value!r} leaves the recording directory {self.folder}")
        return path

    def fits(self, value, key: str, ndim: int, counts: bool = True) -> np.ndarray:
        """An image (ndim 2) or cube (ndim 3) from a FITS file, checked for NaN and inf.

        ``counts``: the file holds detector frames, none of which may be all
        zeros (a ``truth`` cube is phases, where a flat frame is legitimate).
        """
        from astropy.io import fits

        path = self.resolve(value, key)
        if not path.is_file():
            self.fail(key, "file does not exist", path)
        try:
            with fits.open(path, memmap=False, lazy_load_hdus=False) as hdus:
                data = next((h.data for h in hdus if getattr(h, "data", None) is not None
                             and getattr(h, "is_image", False)), None)
                data = None if data is None else np.array(data, dtype=np.float64)
        except Exception as exc:  # astropy raises OSError, ValueError, TypeError ... on bad files
            self.fail(key, f"not readable FITS ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
                      path)
        if data is None:
            self.fail(key, "FITS file holds no image data", path)
        if data.ndim != ndim:
            self.fail(key, f"expected a {'2-D image' if ndim == 2 else '3-D cube (frame, row, col)'}, "
                           f"got shape {data.shape}", path)
        if not np.all(np.isfinite(data)):
            self.fail(key, "contains NaN or infinite pixels", path)
        frames = data.reshape((-1,) + data.shape[-2:])
        empty = [i for i, f in enumerate(frames) if not np.any(f)] if counts else []
        if empty:
            what = "the frame is" if ndim == 2 else f"frame {empty[0]} is"
            self.fail(key, f"{what} all zeros", path)
        self.files.append(path)
        return data

    def detector(self, data: np.ndarray, key: str, value, shape) -> np.ndarray:
        if data.shape[-2:] != tuple(shape):
            self.fail(key, f"frame shape {data.shape[-2:]} differs from detector.shape {list(shape)}",
                      self.resolve(value, key))
        return data

    def count(self, data: np.ndarray, key: str, value, n: int, what: str) -> None:
        if data.shape[0] != n:
            self.fail(key, f"{data.shape[0]} frames, but {what} has {n}", self.resolve(value, key))


def read_recording(folder) -> Recording:
    """Read and validate a bench recording.

    Parameters
    ----------
    folder : str or Path
        The recording directory (holding ``recording.yaml``).

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        On any defect the format lists, with a one-line message naming the
        file and the manifest key.
    """
    folder = Path(folder).expanduser().resolve()
    r = _Reader(folder)
    if not folder.is_dir():
        raise RecordingError(f"{folder}: not a recording directory")
    if not r.manifest_path.is_file():
        raise RecordingError(f"{r.manifest_path}: missing manifest")
    text = r.manifest_path.read_text(errors="replace")
    try:
        m = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RecordingError(f"{r.manifest_path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(m, dict):
        raise RecordingError(f"{r.manifest_path}: expected a mapping at the top level")
    fmt = m.get("format")
    if fmt is None:
        r.fail("format", f"missing (expected one of {list(FORMATS)})")
    if fmt not in FORMATS:
        r.fail("format", f"unknown format {fmt!r} (expected one of {list(FORMATS)})")
    version = FORMATS[fmt]
    sensor = _sensor(r, m, version)

    wavelength = r.number(r.get(m, "wavelength", "wavelength"), "wavelength")
    det = r.get(m, "detector", "detector")
    shape = r.get(det, "shape", "detector.shape")
    if (not isinstance(shape, list) or len(shape) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in shape)):
        r.fail("detector.shape", f"expected [rows, cols] of positive integers, got {shape!r}")
    shape = tuple(shape)
    dark_name = r.get(det, "dark", "detector.dark", required=False)
    dark = None
    if dark_name is not None:
        dark = r.detector(r.fits(dark_name, "detector.dark", 2), "detector.dark", dark_name, shape)
    diameter = r.number(r.get(r.get(m, "pupil", "pupil"), "diameter_px", "pupil.diameter_px"), "pupil.diameter_px")

    cal = r.get(m, "calibration", "calibration")
    frames_cal = BENCH_SENSORS[sensor["kind"]].read_calibration(r, cal, shape)
    offset = r.get(cal, "offset_lambda_over_d", "calibration.offset_lambda_over_d", required=False)
    offset = 20.0 if offset is None else r.number(offset, "calibration.offset_lambda_over_d")
    ref_name = r.get(cal, "reference", "calibration.reference")
    reference = r.detector(r.fits(ref_name, "calibration.reference", 2), "calibration.reference", ref_name, shape)

    sets = _sets(r, m, int(round(diameter)), shape)
    sampling = _focal_camera(r, m, sets)

    digest = hashlib.sha256(text.encode())
    for f in r.files:
        digest.update(f.name.encode())
        digest.update(f.read_bytes())
    return Recording(path=folder, name=str(m.get("name") or folder.name), wavelength=wavelength,
                     detector_shape=shape, dark=dark, diameter_px=diameter, offset_lambda_over_d=offset,
                     reference=reference, sets=sets, focal_sampling=sampling, digest=digest.hexdigest(),
                     version=version, sensor=sensor["kind"], dot_diameter=sensor.get("dot_diameter"),
                     dot_phase=sensor.get("dot_phase"), **frames_cal)


def _sets(r: _Reader, m: dict, p: int, shape) -> list:
    """The ``sets`` list, every refusal of the format's (``p``: pixels across the truth's pupil)."""
    raw_sets = r.get(m, "sets", "sets")
    if not isinstance(raw_sets, list) or not raw_sets:
        r.fail("sets", "expected a list of one or more measurement sets")
    sets, names = [], set()
    for i, s in enumerate(raw_sets):
        key = f"sets[{i}]"
        name = r.get(s, "name", f"{key}.name")
        if not isinstance(name, str) or not _NAME.match(name):
            r.fail(f"{key}.name", f"expected a name of [a-z0-9_]+, got {name!r}")
        if name in names:
            r.fail(f"{key}.name", f"duplicate set name {name!r}")
        names.add(name)
        kind = r.get(s, "kind", f"{key}.kind")
        if kind not in KINDS:
            r.fail(f"{key}.kind", f"unknown kind {kind!r} (expected one of {list(KINDS)})")
        fname = r.get(s, "frames", f"{key}.frames")
        frames = r.detector(r.fits(fname, f"{key}.frames", 3), f"{key}.frames", fname, shape)
        ms = MeasurementSet(name=name, kind=kind, frames=frames)
        if kind == "zernike":
            noll = r.get(s, "noll", f"{key}.noll")
            if isinstance(noll, bool) or not isinstance(noll, int) or noll < 1:
                r.fail(f"{key}.noll", f"expected a Noll index >= 1, got {noll!r}")
            amps = r.get(s, "amplitudes", f"{key}.amplitudes")
            if not isinstance(amps, list) or not amps:
                r.fail(f"{key}.amplitudes", f"expected a list of amplitudes (rad rms), got {amps!r}")
            amps = np.array([r.number(a, f"{key}.amplitudes", positive=False) for a in amps])
            r.count(frames, f"{key}.frames", fname, len(amps), f"{key}.amplitudes")
            ms.noll, ms.amplitudes = int(noll), amps
        truth_name = r.get(s, "truth", f"{key}.truth", required=False)
        if truth_name is not None:
            truth = r.fits(truth_name, f"{key}.truth", 3, counts=False)
            r.count(truth, f"{key}.truth", truth_name, frames.shape[0], f"{key}.frames")
            if truth.shape[-2:] != (p, p):
                r.fail(f"{key}.truth", f"expected ({frames.shape[0]}, {p}, {p}) (P = pupil.diameter_px), "
                                       f"got {truth.shape}", r.resolve(truth_name, f"{key}.truth"))
            ms.truth = truth
        sets.append(ms)
    return sets


def _focal_camera(r: _Reader, m: dict, sets: list):
    """The ``focal_camera`` block's sampling (None: no block), its PSF cubes attached to their sets."""
    fc = m.get("focal_camera")
    if fc is None:
        return None
    sampling = r.number(r.get(fc, "sampling", "focal_camera.sampling"), "focal_camera.sampling")
    ff = r.get(fc, "frames", "focal_camera.frames")
    if not isinstance(ff, dict) or not ff:
        r.fail("focal_camera.frames", "expected a mapping set name -> PSF cube")
    by_name = {s.name: s for s in sets}
    for set_name, fname in ff.items():
        key = f"focal_camera.frames.{set_name}"
        if set_name not in by_name:
            r.fail(key, f"no set named {set_name!r} in sets")
        cube = r.fits(fname, key, 3)
        r.count(cube, key, fname, by_name[set_name].frames.shape[0], f"set {set_name!r}")
        by_name[set_name].focal_frames = cube
    return sampling


def _sensor(r: _Reader, m: dict, version: int) -> dict:
    """The ``sensor`` block: ``{"kind": ...}`` and the kind's own keys (a Zernike WFS's dot)."""
    if version == 1:
        if "sensor" in m:
            r.fail("sensor", "a bench-recording/1 has no sensor block (it is a pyramid's): use format "
                             f"{FORMAT_2!r}")
        return {"kind": "pyramid"}
    block = r.get(m, "sensor", "sensor")
    kind = r.get(block, "kind", "sensor.kind")
    if kind not in BENCH_SENSORS:
        r.fail("sensor.kind", f"unknown sensor {kind!r} (expected one of {list(BENCH_SENSORS)})")
    return {"kind": kind, **BENCH_SENSORS[kind].read_sensor_block(r, block)}


def write_recording(folder, manifest: dict, arrays: dict) -> Path:
    """Write a recording: ``recording.yaml`` from ``manifest`` and one FITS file per ``arrays`` entry.

    The directory is written under a temporary name and renamed at the end, so
    an interrupted write leaves no half recording. ``arrays`` maps file names
    (relative, as the manifest names them) to arrays.
    """
    import shutil

    from astropy.io import fits

    folder = Path(folder)
    if folder.exists():
        raise FileExistsError(f"{folder}: already exists")
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, arr in arrays.items():
        fits.PrimaryHDU(np.asarray(arr, dtype=np.float32)).writeto(tmp / name)
    (tmp / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False))
    tmp.rename(folder)
    return folder


#: The recording last read by :func:`read_recording_once`: ``(folder, stamp, Recording)``.
_LAST: list = []


def read_recording_once(folder) -> Recording:
    """:func:`read_recording`, kept in this process until any file of ``folder`` changes (name, size, mtime).

    A worker replays many batches of one recording: it reads it once.
    """
    path = Path(folder)
    try:
        stamp = sorted((e.name, e.stat().st_size, e.stat().st_mtime_ns) for e in os.scandir(path))
    except OSError:
        stamp = None
    key = (str(path), stamp)
    if not _LAST or _LAST[0] != key or stamp is None:
        _LAST[:] = [key, read_recording(path)]
    return _LAST[1]
