"""DM model: actuator geometry and Gaussian influence functions against direct formulas."""

import math

import numpy as np
import pytest

from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil, waffle
from pipeline.optics.pupil import pupil_coordinates


def test_positions_follow_pitch_shift_and_rotation():
    g = DMGeometry(n_across=4, pitch=0.1, shift=(0.02, -0.01), rotation=30.0)
    pos = g.positions()
    # neighbours along a row are one pitch apart, along the rotated x axis
    d = pos[1] - pos[0]
    np.testing.assert_allclose(d, 0.1 * np.array([math.cos(math.pi / 6), math.sin(math.pi / 6)]), atol=1e-12)
    d = pos[4] - pos[0]      # next row: the rotated y axis
    np.testing.assert_allclose(d, 0.1 * np.array([-math.sin(math.pi / 6), math.cos(math.pi / 6)]), atol=1e-12)
    np.testing.assert_allclose(pos.mean(axis=0), [0.02, -0.01], atol=1e-12)   # grid centre = shift
    assert g.central_actuator() == 2 * 4 + 2


def test_influence_is_the_gaussian_with_the_stated_coupling():
    n = 64
    x = pupil_coordinates(n)[0][0]
    pitch = 8 / n
    # centre the actuator on a pixel centre, its neighbour one pitch (8 px) away on another
    g = DMGeometry(n_across=3, pitch=pitch, shift=(x[32] + pitch, x[32] + pitch), coupling=0.2, gain=0.7)
    dm = DeformableMirror(g, n, actuators=[0])
    ph = dm.phase(np.array([1.5]))
    assert ph[32, 32] == pytest.approx(1.5 * 0.7, rel=1e-12)
    assert ph[32, 40] == pytest.approx(1.5 * 0.7 * 0.2, rel=1e-12)
    assert ph[40, 40] == pytest.approx(1.5 * 0.7 * 0.2**2, rel=1e-12)   # diagonal: coupling squared


def test_separable_phase_equals_the_sum_of_influence_functions():
    n = 40
    g = DMGeometry(n_across=6, pitch=0.17, shift=(0.03, 0.01), rotation=7.0, coupling=0.15, gain=-1.2)
    dm = DeformableMirror(g, n)
    c = np.random.default_rng(0).normal(size=(2, g.n_actuators))
    x, y = pupil_coordinates(n)
    direct = np.zeros((2, n, n))
    for k, (px, py) in enumerate(g.positions()):
        f = g.gain * np.exp(-((x - px) ** 2 + (y - py) ** 2) / (2 * g.sigma**2))
        direct += c[:, k, None, None] * f
    np.testing.assert_allclose(dm.phase(c), direct, atol=1e-12)
    np.testing.assert_allclose(np.tensordot(c, dm.influence_functions(), axes=1), direct, atol=1e-12)


def test_waffle_and_actuators_in_pupil():
    w = waffle(4).reshape(4, 4)
    assert w[0, 0] == 1 and w[0, 1] == -1 and w[1, 0] == -1 and w[1, 1] == 1
    g = DMGeometry(n_across=32, pitch=1 / 24)
    act = actuators_in_pupil(g, margin=0.0)
    assert abs(act.size - math.pi * 12**2) < 0.05 * act.size         # ~ area of the pupil in actuators
    assert np.all(np.hypot(*g.positions()[act].T) <= 0.5 + 1e-12)


@pytest.mark.parametrize("kw, key", [({"pitch": 0}, "pitch"), ({"coupling": 1.0}, "coupling"),
                                     ({"gain": 0.0}, "gain"), ({"n_across": 0}, "n_across")])
def test_bad_geometry_names_the_key(kw, key):
    with pytest.raises(ValueError, match=key):
        DMGeometry(**kw)


def test_bad_commands_refused():
    dm = DeformableMirror(DMGeometry(n_across=3, pitch=0.3), 16)
    with pytest.raises(ValueError, match="commands"):
        dm.phase(np.zeros(4))
    with pytest.raises(ValueError, match="actuators"):
        DeformableMirror(DMGeometry(n_across=3, pitch=0.3), 16, actuators=[9])
