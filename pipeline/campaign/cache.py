"""Heavy shared objects: built once per worker process, and persisted on disk.

``worker_context`` keeps each study's context (models, bases, matrices) in the
worker's memory, keyed by the hash of the config that determines it, so tasks
never ship it. ``disk_cached`` persists arrays that are slow to build
(interaction matrices) under ``cache_dir``, so later runs, other studies and
other workers on the same filesystem load them instead of rebuilding.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from pipeline.campaign.store import config_hash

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
    """Arrays saved as ``<cache_dir>/<name>-<hash>.npz``; a ``None`` folder caches nothing."""

    def __init__(self, folder: str | None):
        self.folder = Path(folder) if folder else None

    def path(self, name: str, payload) -> Path | None:
        return None if self.folder is None else self.folder / f"{name}-{config_hash(payload)}.npz"

    def load(self, name: str, payload) -> dict | None:
        """The stored arrays, or None when absent (or unreadable: then rebuilt)."""
        path = self.path(name, payload)
        if path is None or not path.exists():
            return None
        try:
            with np.load(path) as f:
                return {k: f[k] for k in f.files}
        except (OSError, ValueError) as exc:
            log.warning("cache: ignoring unreadable %s (%s)", path, exc)
            return None

    def put(self, name: str, payload, arrays: dict) -> None:
        path = self.path(name, payload)
        if path is None:
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)  # atomic: a reader sees the whole file or none

    def get(self, name: str, payload, build):
        """Arrays ``build()`` returns (a dict), from disk when ``payload`` was built before."""
        arrays = self.load(name, payload)
        if arrays is None:
            arrays = build()
            self.put(name, payload, arrays)
        return arrays
