"""Heavy shared objects: built once per worker process, and persisted on disk.

``worker_context`` keeps each study's context (models, bases, matrices) in the
worker's memory, keyed by the hash of the config that determines it, so tasks
never ship it. ``disk_cached`` persists arrays that are slow to build
(interaction matrices) under ``cache_dir``, so later runs, other studies and
other workers on the same filesystem load (memory-map) them instead of rebuilding.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign.stamps import config_hash

log = logging.getLogger(__name__)

_CONTEXTS: dict = {}


def worker_context(study, cfg):
    """The study's context for ``cfg``, built on first use in this process."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    return worker_cached(("context", study.name, {"study": plain["study"], "system": plain["system"]}),
                         lambda: study.setup(cfg, DiskCache(cfg.get("cache_dir"))))


def worker_cached(key, build):
    """``build()``, kept in this process under ``key`` (JSON-able); other keys of the same kind are dropped.

    One campaign at a time per worker: a new key of a kind frees the previous one's memory.
    """
    kind, digest = key[0], config_hash(key)
    if (kind, digest) not in _CONTEXTS:
        for k in [k for k in _CONTEXTS if k[0] == kind]:
            del _CONTEXTS[k]
        _CONTEXTS[(kind, digest)] = build()
    return _CONTEXTS[(kind, digest)]


class DiskCache:
    """Arrays saved as ``<cache_dir>/<name>-<hash>/<key>.npy``; a ``None`` folder caches nothing.

    Large arrays are memory-mapped read-only when loaded: the workers of one
    machine then share one copy in the page cache (SEAL's interaction and
    command matrices are 360 MB each), and a load costs no read up front.
    Nothing read is ever unpickled.
    """

    #: Arrays at least this large (bytes) are memory-mapped rather than read.
    MMAP_BYTES = 16 * 2**20

    def __init__(self, folder: str | None):
        self.folder = Path(folder) if folder else None

    def path(self, name: str, payload) -> Path | None:
        return None if self.folder is None else self.folder / f"{name}-{config_hash(payload)}"

    def load(self, name: str, payload) -> dict | None:
        """The stored arrays, or None when absent (or unreadable: then rebuilt)."""
        path = self.path(name, payload)
        if path is None or not path.is_dir():
            return None
        try:
            out = {}
            for f in sorted(path.glob("*.npy")):
                big = f.stat().st_size >= self.MMAP_BYTES
                out[f.stem] = np.load(f, mmap_mode="r" if big else None, allow_pickle=False)
            if not out:
                raise ValueError("no arrays")
            return out
        except (OSError, ValueError) as exc:
            log.warning("cache: removing unreadable %s (%s); it will be rebuilt", path, exc)
            shutil.rmtree(path, ignore_errors=True)   # complete folders only are renamed in: this one is bad
            return None

    def put(self, name: str, payload, arrays: dict) -> None:
        path = self.path(name, payload)
        if path is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for key, value in arrays.items():
            np.save(tmp / f"{key}.npy", np.asarray(value), allow_pickle=False)
        try:
            os.rename(tmp, path)   # atomic: a reader sees the whole folder or none
        except OSError:            # another process stored it first: same payload, same arrays
            shutil.rmtree(tmp, ignore_errors=True)

    def shared(self, spec, cfg) -> dict:
        """The arrays of shared-array set ``spec`` (:class:`~pipeline.campaign.study.SharedArrays`).

        From disk when the engine (or an earlier run) built them; otherwise
        built here, chunk by chunk, combined and stored: the same arrays
        the engine's parallel build gives.
        """
        return self.get(spec.name, spec.payload,
                        lambda: spec.combine([spec.chunk(cfg, i, self) for i in range(spec.n_chunks)]))

    def get(self, name: str, payload, build):
        """Arrays ``build()`` returns (a dict), from disk when ``payload`` was built before."""
        arrays = self.load(name, payload)
        if arrays is None:
            arrays = build()
            self.put(name, payload, arrays)
        return arrays
