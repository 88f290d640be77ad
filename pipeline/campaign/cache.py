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
    key = (study.name, config_hash({"study": plain["study"], "system": plain["system"]}))
    if key not in _CONTEXTS:
        _CONTEXTS.clear()  # one campaign at a time per worker: free the previous one's memory
        _CONTEXTS[key] = study.setup(cfg, DiskCache(cfg.get("cache_dir")))
    return _CONTEXTS[key]


class DiskCache:
    """Arrays saved as ``<cache_dir>/<name>-<hash>.npz``; a ``None`` folder caches nothing."""

    def __init__(self, folder: str | None):
        self.folder = Path(folder) if folder else None

    def get(self, name: str, payload, build):
        """Arrays ``build()`` returns (a dict), from disk when ``payload`` was built before."""
        if self.folder is None:
            return build()
        path = self.folder / f"{name}-{config_hash(payload)}.npz"
        if path.exists():
            try:
                with np.load(path) as f:
                    return {k: f[k] for k in f.files}
            except (OSError, ValueError) as exc:
                log.warning("cache: ignoring unreadable %s (%s)", path, exc)
        arrays = build()
        self.folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)  # atomic: a reader sees the whole file or none
        return arrays
