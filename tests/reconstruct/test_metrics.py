"""Tests for pipeline.reconstruct.metrics: eps = rms(rec - in) / rms(in), piston removed.

References are closed forms: a piston costs nothing, a factor s costs
|s - 1|, zero costs 1, and rms values of functions with known moments.
"""

import numpy as np
import pytest

from pipeline.optics.pupil import circular_pupil, pupil_coordinates
from pipeline.reconstruct.metrics import relative_error, residual_rms

P = 32


@pytest.fixture(scope="module")
def setup():
    pupil = circular_pupil(P)
    x, y = pupil_coordinates(P)
    phase = (np.sin(7 * x) + x * y * 5 + 2 * y) * pupil
    return pupil, phase


def test_piston_is_free(setup):
    pupil, phase = setup
    assert relative_error(phase + 3.7, phase, pupil) == pytest.approx(0, abs=1e-12)
    assert relative_error(phase, phase + 3.7 * pupil, pupil) == pytest.approx(0, abs=1e-12)


@pytest.mark.parametrize("s", [0.0, 0.5, 2.0, -1.0])
def test_scaled_estimate(setup, s):
    pupil, phase = setup
    assert relative_error(s * phase, phase, pupil) == pytest.approx(abs(s - 1), rel=1e-12)


def test_residual_rms_of_a_known_function():
    """Tip 2 rho cos(theta) (Noll Z2) has unit rms over the disk: its residual
    against 0 is 1 within the pixelation error; a flat offset gives 0."""
    p = 106
    pupil = circular_pupil(p)
    x, _ = pupil_coordinates(p)
    tip = 4 * x * pupil
    assert residual_rms(tip, 0 * tip, pupil) == pytest.approx(1, rel=0.01)
    assert residual_rms(np.full((p, p), 2.0), np.zeros((p, p)), pupil) == pytest.approx(0, abs=1e-12)


def test_only_the_pupil_counts(setup):
    pupil, phase = setup
    noisy = phase + 100 * (pupil == 0)
    assert relative_error(noisy, phase, pupil) == pytest.approx(0, abs=1e-12)
    # weights restrict the error: an interior mask ignores an edge-only error
    interior = np.zeros_like(pupil)
    interior[8:24, 8:24] = 1
    edge_err = phase + (pupil - interior) * 0.5
    assert relative_error(edge_err, phase, interior) == pytest.approx(0, abs=1e-12)
    assert relative_error(edge_err, phase, pupil) > 0.01


def test_broadcasting_and_flat_input(setup):
    pupil, phase = setup
    rec = np.stack([phase, 2 * phase, 0 * phase])
    np.testing.assert_allclose(relative_error(rec, phase, pupil), [0, 1, 1], atol=1e-12)
    assert relative_error(rec, phase, pupil).shape == (3,)
    assert np.isinf(relative_error(phase, np.zeros((P, P)), pupil))
