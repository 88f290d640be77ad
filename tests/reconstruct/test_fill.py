"""Tests for pipeline.reconstruct.fill: the phase on unlit pupil pixels, and what ignores it.

The fill is checked against what a harmonic continuation must satisfy (lit pixels unchanged, a tilt across an
enclosed obstruction continued exactly, the discrete Laplacian zero on every filled pixel, the maximum
principle), and the error metric and the loop's DM projection are checked to read no unlit pixel.
"""

import numpy as np

from pipeline.control.projection import CommandProjector
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil
from pipeline.reconstruct.fill import fill_unlit, footprint
from pipeline.reconstruct.metrics import relative_error

P = 40


def _tilt():
    y, x = np.mgrid[:P, :P] - (P - 1) / 2
    return 0.3 * x - 0.1 * y


def test_a_disk_pupil_is_left_as_it_is():
    pupil = circular_pupil(P)
    phase = (np.random.default_rng(0).normal(size=(3, P, P)) * pupil).astype(np.float32)
    out = fill_unlit(phase, pupil)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, phase)
    np.testing.assert_array_equal(footprint(pupil), pupil > 0)


def test_a_tilt_is_continued_across_an_obstruction_exactly():
    pupil = circular_pupil(P, obstruction=0.35)
    hole = footprint(pupil) & (pupil == 0)
    assert hole.sum() > 50
    garbage = np.where(pupil > 0, _tilt(), 7.0)            # what a solver left on the obstruction
    out = fill_unlit(garbage, pupil)
    np.testing.assert_allclose(out[hole], _tilt()[hole], atol=1e-9)
    np.testing.assert_array_equal(out[pupil > 0], _tilt()[pupil > 0])


def test_vanes_are_filled_harmonically():
    """Four vanes: lit pixels unchanged, 0 outside the footprint, each filled pixel the mean of its footprint
    neighbours (the discrete Laplace equation), within the lit values' range (the maximum principle)."""
    pupil = circular_pupil(P, spider_width=0.05, n_spiders=4)
    lit = pupil > 0
    fp = footprint(pupil)
    vane = fp & ~lit
    assert vane.sum() > 100
    rng = np.random.default_rng(1)
    phase = np.where(lit, np.cos(_tilt()) + 0.2 * rng.normal(size=(P, P)), rng.normal(size=(P, P)) * 100)
    out = fill_unlit(phase, pupil)
    np.testing.assert_array_equal(out[lit], phase[lit])
    assert np.all(out[~fp] == 0)
    padded = np.pad(np.where(fp, out, np.nan), 1, constant_values=np.nan)
    for y, x in zip(*np.nonzero(vane)):
        nb = [padded[y + 1 + dy, x + 1 + dx] for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        nb = [v for v in nb if np.isfinite(v)]
        assert abs(out[y, x] - np.mean(nb)) < 1e-9
    assert phase[lit].min() - 1e-12 <= out[vane].min() and out[vane].max() <= phase[lit].max() + 1e-12


def test_the_error_and_the_loops_projection_ignore_unlit_pixels():
    pupil = circular_pupil(P, spider_width=0.05, n_spiders=4)
    rng = np.random.default_rng(2)
    truth = np.cos(_tilt()) * pupil
    rec = truth + 0.05 * rng.normal(size=(P, P))
    other = np.where(pupil > 0, rec, 50 * rng.normal(size=(P, P)))      # the same on lit pixels only
    np.testing.assert_array_equal(relative_error(rec, truth, pupil), relative_error(other, truth, pupil))
    geom = DMGeometry(n_across=12, pitch=1 / 10)
    dm = DeformableMirror(geom, P, actuators_in_pupil(geom))
    proj = CommandProjector(dm, pupil)
    np.testing.assert_allclose(proj(rec), proj(other), rtol=0, atol=1e-9 * np.abs(proj(rec)).max())
