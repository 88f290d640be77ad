"""Content hashes and time stamps that stores, caches and locks record (no xarray or zarr behind them)."""

from __future__ import annotations

import datetime as _dt
import hashlib
import json


def config_hash(payload) -> str:
    """Stable short hash of a JSON-able payload (sorted keys)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def now() -> str:
    """UTC time, ISO 8601 to the millisecond (a sweep's job on a warm machine can take under a second)."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


__all__ = ["config_hash", "now"]
