"""Interaction matrices built in parallel chunks (as the engine does) equal the direct build."""

import numpy as np

from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.campaign.cache import DiskCache
from pipeline.system import build_sensors, combine_matrix_chunks
from studies.common import interaction_matrices


def test_chunked_matrices_equal_the_direct_build(make_cfg):
    cfg = make_cfg("study=linearity", "scale=smoke", "system.n_modes=12")
    for spec in interaction_matrices(cfg, modulated=True):
        parts = [spec.chunk(cfg, i, DiskCache(None)) for i in range(spec.n_chunks)]
        chunked = combine_matrix_chunks(parts)
        sensor, modes = build_sensors(cfg.system, True).matrix_sensor(spec.payload["kind"])
        direct = LinearReconstructor(sensor, modes, amplitude=cfg.system.push_pull)
        # Two FFT batchings of float32 images: rounding differs (by ~1e-4 of the matrix's scale with mkl_fft,
        # which fft_backend=auto may pick); a misplaced or wrong column differs by the scale itself.
        scale = np.abs(direct.interaction_matrix).max()
        np.testing.assert_allclose(chunked["interaction_matrix"], direct.interaction_matrix, rtol=0, atol=1e-3 * scale)
        np.testing.assert_allclose(chunked["reference"], direct.reference, rtol=1e-6)
        assert chunked["command_matrix"].shape == direct.command_matrix.shape
