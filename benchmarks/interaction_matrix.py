"""Interaction-matrix columns: the push-pull against its derivative limit, per sensor of the SEAL system.

    python benchmarks/interaction_matrix.py [--modes 6] [--repeats 5] [--pupil 106]

For the campaign's three matrix sensors (the 4x binned simulator, 1728² FFTs;
the modulated PWFS, 432² with 152 points; the model, 432²), the median ms
per mode of ``push_pull_columns`` (two images) and of ``derivative_columns``
(one propagation), interleaved in one process (:func:`pipeline.timers.time_calls`),
their ratio, and how far apart the two matrices are (max |difference| over
max |column|: the push-pull's a² term plus complex64 rounding).
"""

from __future__ import annotations

import argparse

import numpy as np
from omegaconf import OmegaConf

from pipeline.config import SystemConfig
from pipeline.reconstruct.linear import derivative_columns, push_pull_columns
from pipeline.system import build_sensors
from pipeline.timers import time_calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--pupil", type=int, default=106, help="pixels across the model's pupil (SEAL: 106)")
    a = ap.parse_args()
    system = OmegaConf.structured(SystemConfig)
    system.pupil_px = a.pupil
    system.n_modes = max(a.modes, 10)
    s = build_sensors(system, with_modulated=True)
    sensors = {"simulator": (s.simulator, s.basis_fine.modes), "modulated": (s.modulated, s.modulated_basis.modes),
               "model": (s.model, s.basis.modes)}
    print(f"{'sensor':10s} {'push-pull':>10s} {'derivative':>11s} {'ratio':>6s} {'max gap':>9s}  (ms per mode)")
    for name, (sensor, modes) in sensors.items():
        z = modes[:a.modes]
        ref = sensor.image(np.zeros(z.shape[1:]))
        runs = {"push_pull": lambda: push_pull_columns(sensor, z, 0.01),
                "derivative": lambda: derivative_columns(sensor, z, ref)}
        ms = time_calls(runs, a.repeats, per_call=len(z))
        gap = np.abs(runs["push_pull"]() - runs["derivative"]())
        scale = np.abs(runs["derivative"]()).max()
        print(f"{name:10s} {ms['push_pull']:10.1f} {ms['derivative']:11.1f} {ms['push_pull'] / ms['derivative']:6.2f} "
              f"{gap.max() / scale:9.1e}")


if __name__ == "__main__":
    main()
