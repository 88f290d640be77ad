"""Shared study pieces: interaction matrices built in parallel chunks equal the direct build."""

import numpy as np

from pipeline.reconstruct.linear import LinearReconstructor
from studies.common import _combine_chunks, build_sensors, interaction_matrices


def test_chunked_matrices_equal_the_direct_build(make_cfg):
    cfg = make_cfg("study=linearity", "scale=smoke", "system.n_modes=12")
    for spec in interaction_matrices(cfg, modulated=True):
        parts = [spec.chunk(cfg, i) for i in range(spec.n_chunks)]
        chunked = _combine_chunks(parts)
        sensor, modes = build_sensors(cfg.system, True).matrix_sensor(spec.payload["kind"])
        direct = LinearReconstructor(sensor, modes, amplitude=cfg.system.push_pull)
        np.testing.assert_allclose(chunked["interaction_matrix"], direct.interaction_matrix, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(chunked["reference"], direct.reference, rtol=1e-6)
        assert chunked["command_matrix"].shape == direct.command_matrix.shape
