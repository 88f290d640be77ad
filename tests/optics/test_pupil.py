"""Tests for pipeline.optics.pupil: sampled apertures, padding and binning.

References: the continuous areas pi/4 D^2 (disk), pi/4 D^2 (1 - e^2) (with an
obstruction e), two crossing strips of width w (spiders); exact sum
conservation of block sums; pad/crop as inverse maps; a telescope pupil's vanes, segment gaps and missing
segments against their strips' and hexagons' areas.
"""

import numpy as np
import pytest

from pipeline.optics.pupil import (PupilSpec, bin_image, circular_pupil, crop, draw_missing_segments, erode, pad,
                                   pupil_coordinates, resample_pupil, telescope_pupil)


def test_coordinates_are_centred_pixel_centres():
    x, y = pupil_coordinates(4)
    np.testing.assert_allclose(x[0], [-0.375, -0.125, 0.125, 0.375])
    np.testing.assert_allclose(y[:, 0], [-0.375, -0.125, 0.125, 0.375])
    assert np.all(x[1] == x[0]) and np.all(y[:, 1] == y[:, 0])


@pytest.mark.parametrize("p", [32, 64, 106])
def test_binary_pupil_area(p):
    """Binary disk: the pixel count approximates pi/4 P^2 to within the
    boundary pixels' share (~1/P relative; measured 1.0%, 0.34%, 0.05%)."""
    a = circular_pupil(p)
    assert a.dtype == np.float64 and set(np.unique(a)) <= {0.0, 1.0}
    assert a.sum() == pytest.approx(np.pi / 4 * p**2, rel=2.0 / p)
    np.testing.assert_array_equal(a, a[::-1, :])
    np.testing.assert_array_equal(a, a.T)


@pytest.mark.parametrize("p", [32, 106])
def test_oversampled_pupil_has_grey_edges_with_the_continuous_area(p):
    """Sub-pixel integration (8 x 8): grey edge pixels, total within 1% of the
    continuous area (measured < 1e-4), also with a central obstruction."""
    a = circular_pupil(p, oversample=8)
    assert a.min() == 0 and a.max() == 1
    grey = (a > 0) & (a < 1)
    assert grey.sum() > 2 * p          # a ring of partial pixels
    assert a.sum() == pytest.approx(np.pi / 4 * p**2, rel=0.01)
    b = circular_pupil(p, obstruction=0.3, oversample=8)
    assert b.sum() == pytest.approx(np.pi / 4 * p**2 * (1 - 0.3**2), rel=0.01)
    # the binary pupil is the oversample = 1 case, and each grey pixel is a fraction
    assert np.all(a[circular_pupil(p) == 1] > 0.3)


def test_spiders_remove_two_crossing_strips():
    """Four arms of width w from the centre: two strips of length D, w wide,
    overlapping in a w x w square. Tolerance 10%: the 1/848-D sub-pixels
    resolve a 0.02-D strip to about one sub-pixel per edge."""
    p, w = 106, 0.02
    full = circular_pupil(p, oversample=8)
    sp = circular_pupil(p, spider_width=w, n_spiders=4, oversample=8)
    removed = (full.sum() - sp.sum()) / p**2
    assert removed == pytest.approx(2 * w * 1.0 - w**2, rel=0.1)


def test_user_mask_multiplies():
    m = np.ones((16, 16))
    m[:, :8] = 0.5
    np.testing.assert_allclose(circular_pupil(16, mask=m), circular_pupil(16) * m)
    with pytest.raises(ValueError, match=r"^mask\b"):
        circular_pupil(16, mask=np.ones((8, 8)))


def test_bin_image_conserves_sums():
    rng = np.random.default_rng(0)
    im = rng.random((3, 24, 24))
    for f in (1, 2, 3, 4, 6):
        b = bin_image(im, f)
        assert b.shape == (3, 24 // f, 24 // f)
        np.testing.assert_allclose(b.sum(axis=(-2, -1)), im.sum(axis=(-2, -1)))
    np.testing.assert_allclose(bin_image(im, 2)[0, 0, 0], im[0, :2, :2].sum())
    with pytest.raises(ValueError, match=r"^factor\b"):
        bin_image(im, 5)


def test_pad_crop_round_trip_and_alignment():
    rng = np.random.default_rng(1)
    a = rng.random((2, 10, 10))
    for n in (10, 20, 33, 40):
        padded = pad(a, n)
        assert padded.shape == (2, n, n)
        assert padded.sum() == pytest.approx(a.sum())
        np.testing.assert_array_equal(crop(padded, 10), a)
    # pads at two resolutions stay aligned: a 4x finer pad bins onto the coarse pad
    fine = np.kron(a[0], np.ones((4, 4)))
    np.testing.assert_allclose(bin_image(pad(fine, 160), 4), 16 * pad(a[0], 40))
    with pytest.raises(ValueError, match=r"^n\b"):
        pad(a, 8)


def test_erode():
    p = 64
    pupil = circular_pupil(p)
    assert erode(pupil, 0).dtype == bool
    np.testing.assert_array_equal(erode(pupil, 0), pupil > 0)
    e1 = erode(pupil, 1)
    # one erosion removes exactly the pixels that touch the outside (4-connectivity)
    inside = pupil > 0
    padded = np.pad(inside, 1)
    touches = ~(padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
    np.testing.assert_array_equal(e1, inside & ~touches)
    e4 = erode(pupil, 4)
    assert np.all(e4 <= e1)
    # a disk eroded by k pixels is about a disk of radius R - k
    assert e4.sum() == pytest.approx(np.pi * (p / 2 - 4) ** 2, rel=0.05)


@pytest.mark.parametrize("kwargs, name", [
    (dict(n_px=0), "n_px"), (dict(n_px=-3), "n_px"), (dict(n_px=10.5), "n_px"),
    (dict(n_px=16, oversample=0), "oversample"), (dict(n_px=16, obstruction=1.0), "obstruction"),
    (dict(n_px=16, obstruction=-0.1), "obstruction"), (dict(n_px=16, spider_width=-0.1), "spider_width"),
])
def test_circular_pupil_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        circular_pupil(**kwargs)


# -- structured pupils (telescope_pupil): areas against their closed forms ---------------------------------

def _disk_area(d, obstruction=0.0):
    return np.pi / 4 * d**2 * (1 - obstruction**2)


def test_vanes_remove_their_strips_area():
    """N vanes of width w from the obstruction's edge to the rim remove N w (R - r_obs) of the annulus."""
    n, obs, w = 2000, 0.2, 8.0
    open_ = telescope_pupil(n, n, (0, 0), PupilSpec(segments_across=0, obstruction=obs))
    vaned = telescope_pupil(n, n, (0, 0), PupilSpec(segments_across=0, obstruction=obs, vanes=6, vane_width_px=w))
    assert open_.sum() == pytest.approx(_disk_area(n, obs), rel=2e-3)
    assert open_.sum() - vaned.sum() == pytest.approx(6 * w * (n / 2 - obs * n / 2), rel=0.02)


def test_segment_gaps_and_a_missing_segment_remove_their_area():
    """Hexagons of flat-to-flat pitch P with gaps g: a full cell transmits ((P - g) / P)^2 of its area
    sqrt(3)/2 P^2; a missing segment removes one cell."""
    n, across, g = 1800, 6, 6.0
    pitch = n / across
    spec = PupilSpec(segments_across=across, gap_px=g, missing_segments=2)
    whole = telescope_pupil(n, n, (0, 0), PupilSpec(segments_across=across, gap_px=0.0))
    gapped = telescope_pupil(n, n, (0, 0), PupilSpec(segments_across=across, gap_px=g))
    assert whole.sum() == pytest.approx(_disk_area(n), rel=2e-3)
    assert gapped.sum() / whole.sum() == pytest.approx(((pitch - g) / pitch) ** 2, rel=0.01)
    missing = draw_missing_segments(spec, n, np.random.default_rng(1))
    assert len(missing) == 2 and (0, 0) not in missing
    holed = telescope_pupil(n, n, (0, 0), spec, missing)
    cell = np.sqrt(3) / 2 * (pitch - g) ** 2          # a segment inside the disk loses its whole lit hexagon
    assert gapped.sum() - holed.sum() == pytest.approx(2 * cell, rel=0.02)
    # the lattice indices do not depend on the sampling: the same cells on a grid 3 x coarser
    assert draw_missing_segments(spec, n / 3, np.random.default_rng(1)) == missing


def test_too_many_missing_segments_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="pupil.missing_segments: at most"):
        draw_missing_segments(PupilSpec(segments_across=3, missing_segments=40), 60.0, np.random.default_rng(0))


def test_resampled_pupil_image_keeps_its_area():
    """A 1200-px binary disk image resampled to 100 px: the area fraction of every pixel, so the sum is the
    disk's area on the new grid (and a coarse image upsampled too)."""
    big = circular_pupil(1200, obstruction=0.3)
    small = resample_pupil(big, 100)
    assert small.min() >= 0 and small.max() <= 1 and 0 < small[50, 0] < 1      # a grey edge pixel
    assert small.sum() == pytest.approx(_disk_area(100, 0.3), rel=5e-3)
    up = resample_pupil(circular_pupil(50), 200)
    assert up.sum() == pytest.approx(_disk_area(200), rel=0.02)


@pytest.mark.parametrize("image, needle", [(np.ones((4, 5)), "square"), (np.zeros((8, 8)), "not all zero"),
                                           (np.full((8, 8), np.nan), "finite")])
def test_resample_refuses_a_bad_image(image, needle):
    with pytest.raises(ValueError, match=needle):
        resample_pupil(image, 16)
