"""What the bench replay caches: the recording's calibrated and fitted model, and its interaction matrix.

Both are the engine's shared arrays, built once before the batches (the matrix in parallel chunks of modes) and
kept in the disk cache under keys of the recording's digest and the procedure's version; this module ties the
core's procedure (:mod:`pipeline.bench.procedure`) to the config and the cache, as :mod:`studies.loop_calibration`
does for the loops.
"""

from __future__ import annotations

import os
from functools import partial

from pipeline.bench.procedure import calibrate_and_fit, calibration_key, kept_model
from pipeline.bench.recording import read_recording_once
from pipeline.bench.replay import BenchReplay
from pipeline.campaign.cache import worker_cached
from pipeline.campaign.study import SharedArrays
from pipeline.fft import fft_length
from pipeline.reconstruct.linear import interaction_chunk
from pipeline.system import DTYPES, MATRIX_CHUNKS, combine_matrix_chunks, cpu_backend


def load(cfg):
    """The recording of ``cfg``, read once per process (re-read when any of its files changes)."""
    return read_recording_once(cfg.study.recording)


def n_fft(cfg, rec) -> int:
    """The calibrated model's FFT length: the recording's pupil sampling at ``system.q``."""
    return fft_length(rec.pupil_px, cfg.system.q, cfg.system.fft_size)


def _cal_payload(cfg) -> dict:
    s = cfg.system
    return calibration_key(load(cfg).digest, s.q, s.fft_size, s.dtype, bool(cfg.study.fit), int(cfg.study.fit_max_nfev),
                           float(cfg.study.diameter_tolerance))


def _calibration_chunk(cfg, i, cache=None):
    rec = load(cfg)
    return calibrate_and_fit(rec, n_fft(cfg, rec), dtype=DTYPES[cfg.system.dtype], fft_backend=cpu_backend(cfg.system),
                             fit=bool(cfg.study.fit), max_nfev=int(cfg.study.fit_max_nfev),
                             diameter_tolerance=float(cfg.study.diameter_tolerance), threads=_cores())


def _cores() -> int:
    # The calibration is one task that the batches wait for: its fit may use every core this process has.
    return min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 16)


def calibration(cfg, cache) -> tuple:
    """(the kept :class:`Calibration` of the recording, the stored arrays)."""
    a = cache.shared(_calibration_spec(cfg), cfg)
    rec = load(cfg)
    return kept_model(a, rec, n_fft(cfg, rec), dtype=DTYPES[cfg.system.dtype], fft_backend=cpu_backend(cfg.system)), a


def _im_payload(cfg) -> dict:
    return {**_cal_payload(cfg), "kind": "bench-interaction-matrix", "n_modes": int(cfg.system.n_modes),
            "push_pull": cfg.system.push_pull}


def replay(cfg, cache) -> BenchReplay:
    """The replay of the kept model (its sensor, basis and reconstructors), built once per worker."""
    kept, _ = calibration(cfg, cache)
    rec = load(cfg)
    return worker_cached(("bench-replay", _im_payload(cfg), cfg.system.unwrap),
                         lambda: BenchReplay(kept, rec.pupil_px, int(cfg.system.n_modes), cfg.system.unwrap))


def _matrix_chunk(cfg, i, cache, n_chunks):
    rp = replay(cfg, cache)
    # A bench's linear reconstructor uses its measured reference.
    return interaction_chunk(rp.sensor(), rp.basis.modes, len(rp.basis), i, n_chunks, cfg.system.push_pull,
                             reference=rp.cal.reference)


def _calibration_spec(cfg) -> SharedArrays:
    return SharedArrays.whole("bench-calibration", _cal_payload(cfg), _calibration_chunk)


def matrix_spec(cfg) -> SharedArrays:
    """The kept model's push-pull interaction matrix, in parallel chunks of modes."""
    n = min(MATRIX_CHUNKS, int(cfg.system.n_modes))
    return SharedArrays(name="interaction-matrix", payload=_im_payload(cfg), n_chunks=n,
                        chunk=partial(_matrix_chunk, n_chunks=n), combine=combine_matrix_chunks)


def shared(cfg) -> list:
    """The calibration, then (it reads the calibration) the bench model's interaction matrix."""
    return [_calibration_spec(cfg), matrix_spec(cfg)]
