"""The bench's sensor kinds, registered by ``sensor.kind`` as :data:`pipeline.optics.mask.MASKS` registers masks.

A :class:`~pipeline.bench.sensors.base.BenchSensor` says, for one kind, how its recording is read and checked,
how its pupil is located and its model calibrated and fitted (one fit skeleton for every kind:
:func:`pipeline.bench.fit.search_and_fit`), which model is kept, what the replay stores of its calibration, and
what the synthesiser writes for it. Everything else (the reader, the procedure, the replay study, the
synthesiser) asks :func:`bench_sensor` and decides nothing by kind. A new kind on the bench is one module
(a subclass) and one entry of :data:`BENCH_SENSORS` (``docs/extending.md``).
"""

from __future__ import annotations

from pipeline.bench.sensors.base import BenchSensor
from pipeline.bench.sensors.pyramid import FourSidedPyramid, ThreeSidedPyramid
from pipeline.bench.sensors.zernike import ZernikeSensor

#: ``sensor.kind`` -> its strategy.
BENCH_SENSORS: dict = {s.kind: s for s in (FourSidedPyramid(), ThreeSidedPyramid(), ZernikeSensor())}


def bench_sensor(kind: str, key: str = "sensor.kind") -> BenchSensor:
    """The strategy of ``kind``; a ``ValueError`` naming ``key`` for an unknown one."""
    if kind not in BENCH_SENSORS:
        raise ValueError(f"{key}: unknown sensor {kind!r} (expected one of {list(BENCH_SENSORS)})")
    return BENCH_SENSORS[kind]


def stored_sensor(calibration) -> BenchSensor:
    """The strategy whose calibration a stored ``calibration`` group (a Dataset) holds."""
    for s in BENCH_SENSORS.values():
        if s.stored_here(calibration):
            return s
    raise ValueError("calibration: no bench sensor kind stores these variables")


__all__ = ["BENCH_SENSORS", "BenchSensor", "bench_sensor", "stored_sensor"]
