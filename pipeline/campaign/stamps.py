"""Content hashes and time stamps that stores, caches and locks record (no xarray or zarr behind them)."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json


def config_hash(payload) -> str:
    """Stable short hash of a JSON-able payload (sorted keys)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def config_differences(ours: dict, theirs: dict, skip=(), missing=None, prefix: str = "") -> list[tuple]:
    """``(dotted key, our value, their value)`` for every leaf where two plain configs differ, nested keys walked
    (a dict against a non-dict as against ``{}``), a key one side lacks given as ``missing``; keys in ``skip``
    are left out at any depth."""
    out = []
    for key in sorted(set(ours) | set(theirs), key=str):
        a, b = ours.get(key, missing), theirs.get(key, missing)
        if key in skip or a == b:
            continue
        if isinstance(a, dict) or isinstance(b, dict):
            out += config_differences(a if isinstance(a, dict) else {}, b if isinstance(b, dict) else {}, skip,
                                      missing, f"{prefix}{key}.")
        else:
            out.append((f"{prefix}{key}", a, b))
    return out


def now() -> str:
    """UTC time, ISO 8601 to the millisecond (a sweep's job on a warm machine can take under a second)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


__all__ = ["config_differences", "config_hash", "now"]
