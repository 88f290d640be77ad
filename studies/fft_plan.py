"""``system.fft_backend=auto``: the fastest installed FFT library per length, measured once per machine.

Which library is fastest depends on the transform length and the CPU (on
one Intel machine MKL took 0.45 ms at 432² and ducc0 0.98 ms, while at 424²
ducc0 was twice as fast as MKL). The driver times every installed CPU
backend at the lengths a study runs, on the transforms a GS iteration runs
(pruned ones included: :func:`pipeline.fft.time_backends`),
keeps the timings in ``cache_dir/fft-timings-<machine>.json`` so that the
next run on this machine measures nothing, and writes the choice into the
config (``system.fft_plan``) that every task receives. The plan is measured
where the driver runs: on a cluster of other machines, pin a backend.

Studies hand this to the engine as their plan (:func:`study_hooks`): the
engine itself knows nothing of FFTs. It is glue, not core: it writes the
config and a timings file; the core's part (timing, choosing) is
:func:`pipeline.fft.time_backends` and :func:`pipeline.fft.fastest`.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import socket
from importlib import metadata
from functools import partial
from pathlib import Path
from typing import Callable

import numpy as np
from omegaconf import open_dict

from pipeline.campaign.stamps import config_hash
from pipeline.fft import available_backends, fastest, time_backends

log = logging.getLogger(__name__)

#: Shorter transforms are not timed: they cost little whichever library runs them, and
#: timing noise there would change the plan (and the last bits of the numbers) run to run.
MIN_TIMED_LENGTH = 256


def machine() -> dict:
    """What the timings depend on: host, CPU, cores and the FFT libraries' versions."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    versions = {}
    for pkg in ("numpy", "scipy", "ducc0", "mkl_fft"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {"host": socket.gethostname(), "cpu": cpu, "cores": os.cpu_count(), "versions": versions,
            "backends": list(available_backends())}


def resolve(cfg, lengths: dict) -> dict | None:
    """Fill ``cfg.system.fft_plan`` for ``lengths`` ({role: n}) when ``system.fft_backend`` is auto.

    Returns the plan (``{n: backend}``), or None when a backend is pinned.
    Entries the config already holds are kept; lengths below
    :data:`MIN_TIMED_LENGTH` keep ``auto``'s default.
    """
    system = cfg.system
    if system.fft_backend != "auto":
        return None
    plan = {int(n): str(b) for n, b in (system.get("fft_plan") or {}).items()}
    missing = {n: b for n, b in plan.items() if b not in available_backends()}
    if missing:   # e.g. a store resumed on a machine without that library: time those lengths again
        log.warning("fft_backend=auto: %s not installed here; timing those lengths again",
                    ", ".join(f"{b} (length {n})" for n, b in sorted(missing.items())))
        plan = {n: b for n, b in plan.items() if n not in missing}
    todo = sorted({int(n) for n in lengths.values() if int(n) >= MIN_TIMED_LENGTH and int(n) not in plan})
    if todo:
        timings = _timings(cfg.get("cache_dir"), todo, str(system.dtype))
        plan.update({int(n): b for n, b in fastest({n: timings[str(n)] for n in todo}).items()})
        log.info("fft_backend=auto: %s", ", ".join(
            f"{n}: {plan[n]} ({', '.join(f'{b} {ms:.2f}' for b, ms in timings[str(n)].items())} ms)"
            for n in todo))
    with open_dict(cfg):
        cfg.system.fft_plan = plan
    return plan


def _timings(cache_dir, lengths: list, dtype: str) -> dict:
    """``{str(n): {backend: ms}}`` for ``lengths``, from the cache where measured before on this machine."""
    m = machine()
    # What is timed is in the key: timings of another set of transforms (full forward + inverse pairs, the
    # 2-D GS transforms before the separable filters joined them) are not reused.
    key = {**m, "dtype": dtype, "timed": "gs-iteration-transforms+separable-filters"}
    path = Path(cache_dir) / f"fft-timings-{config_hash(key)}.json" if cache_dir else None
    known = {}
    if path is not None and path.exists():
        try:
            known = json.loads(path.read_text())["timings_ms"]
        except (OSError, ValueError, KeyError) as exc:
            log.warning("fft_backend=auto: ignoring unreadable %s (%s)", path, exc)
    missing = [n for n in lengths if str(n) not in known]
    if missing:
        measured = time_backends(missing, dtype=np.dtype(dtype))
        known.update({str(n): v for n, v in measured.items()})
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"machine": m, "dtype": dtype, "timings_ms": known}, indent=1))
            os.replace(tmp, path)
    return known


def plan(lengths: Callable, cfg, stored: dict) -> dict:
    """A study's plan hook: resolve ``system.fft_plan`` for ``lengths(cfg)`` ({role: n}).

    A store being resumed (``stored`` its attrs) keeps the plan it was started
    with, so that one store is made by one set of libraries. Returns the attrs
    the store records: ``fft_lengths``, ``fft_plan``, ``fft_backend`` (JSON).
    """
    n = {k: int(v) for k, v in lengths(cfg).items()}
    if cfg.system.fft_backend == "auto":
        kept = json.loads(stored["fft_plan"]) if stored.get("fft_plan") else None
        if kept and not cfg.system.get("fft_plan"):
            with open_dict(cfg):
                cfg.system.fft_plan = {int(k): b for k, b in kept.items()}
        resolve(cfg, n)
    chosen = cfg.system.get("fft_plan")
    chosen = {} if chosen is None else {int(k): str(b) for k, b in chosen.items()}
    return {"fft_lengths": json.dumps(n), "fft_plan": json.dumps(chosen), "fft_backend": str(cfg.system.fft_backend)}


def study_hooks(lengths: Callable) -> dict:
    """``Study(..., **study_hooks(lengths))``: the FFT plan as a study's plan, and not hashed."""
    return {"plan": partial(plan, lengths), "unhashed": ("system.fft_plan",)}
