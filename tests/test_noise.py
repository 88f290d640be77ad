"""Tests for pipeline.noise: photon (Poisson) noise and Gaussian read noise.

References: Poisson statistics (mean = variance = expected count), the
frame total's standard deviation sqrt(photons), and variances adding for
independent read noise.
"""

import numpy as np
import pytest

from pipeline.noise import photon_noise


def test_totals_follow_the_photon_count():
    """Each frame's total is Poisson with mean = photons: over 400 frames the
    mean total is within 4 sigma of `photons` (sigma = sqrt(photons / 400))."""
    rng = np.random.default_rng(0)
    image = rng.random((400, 12, 12))
    frames = photon_noise(image, 5000.0, np.random.default_rng(1))
    totals = frames.sum(axis=(-2, -1))
    assert abs(totals.mean() - 5000) < 4 * np.sqrt(5000 / 400)
    assert totals.std() == pytest.approx(np.sqrt(5000), rel=0.15)
    assert frames.dtype == np.float64 and np.all(frames == np.round(frames)) and frames.min() >= 0


def test_variance_equals_mean():
    """A flat image of 64 pixels at 50 photons each, 2000 frames: per-pixel
    mean 50 and variance 50 (Poisson), within 5% (the sampling error of a
    variance from 2000 draws is ~3%)."""
    frames = photon_noise(np.ones((2000, 8, 8)), 64 * 50.0, np.random.default_rng(2))
    assert frames.mean() == pytest.approx(50, rel=0.01)
    var = frames.var(axis=0, ddof=1)
    assert var.mean() == pytest.approx(50, rel=0.05)
    # and proportionally for an uneven image: counts follow the image shape
    image = np.array([[1.0, 3.0], [0.0, 4.0]])
    f = photon_noise(np.broadcast_to(image, (4000, 2, 2)), 8000.0, np.random.default_rng(3))
    np.testing.assert_allclose(f.mean(axis=0), image * 1000, rtol=0.02, atol=0)
    np.testing.assert_allclose(f.var(axis=0)[image > 0], (image * 1000)[image > 0], rtol=0.1)


def test_deterministic_given_the_seed():
    image = np.random.default_rng(0).random((16, 16))
    a = photon_noise(image, 1e4, np.random.default_rng(42), read_noise=1.0)
    b = photon_noise(image, 1e4, np.random.default_rng(42), read_noise=1.0)
    c = photon_noise(image, 1e4, np.random.default_rng(43), read_noise=1.0)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0


def test_read_noise_adds_variance():
    frames = photon_noise(np.ones((2000, 8, 8)), 64 * 20.0, np.random.default_rng(4), read_noise=3.0)
    assert frames.mean() == pytest.approx(20, rel=0.02)
    assert frames.var(axis=0, ddof=1).mean() == pytest.approx(20 + 9, rel=0.05)


def test_scale_of_the_input_does_not_matter():
    image = np.random.default_rng(5).random((10, 10))
    a = photon_noise(image, 1e3, np.random.default_rng(6))
    b = photon_noise(1e6 * image, 1e3, np.random.default_rng(6))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("args, name", [
    ((np.ones((4, 4)), 0.0), "photons"), ((np.ones((4, 4)), -5.0), "photons"),
    ((np.ones((4, 4)), np.nan), "photons"),
    ((np.full((4, 4), np.nan), 10.0), "image"), ((-np.ones((4, 4)), 10.0), "image"),
    ((np.zeros((4, 4)), 10.0), "image"),
])
def test_bad_arguments(args, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        photon_noise(*args, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"^read_noise\b"):
        photon_noise(np.ones((4, 4)), 10.0, np.random.default_rng(0), read_noise=-1.0)


def test_noisy_sensor_frames_are_poisson_at_the_photon_count():
    from pipeline.noise import NoisySensor

    class Flat:
        def image(self, phase):
            return np.full((64, 64), 2.0)

    s = NoisySensor(Flat(), 4096 * 50.0, np.random.default_rng(0))
    frames = np.stack([s.image(None) for _ in range(20)])
    n = 4096 * 50
    assert abs(frames.sum(axis=(-2, -1)).mean() - n) < 4 * np.sqrt(n / 20)   # 4 sigma of a 20-frame mean
    assert abs(frames.var() / frames.mean() - 1) < 0.05          # Poisson: variance = mean
    assert not np.array_equal(frames[0], frames[1])              # fresh draws frame after frame
    with pytest.raises(ValueError, match="photons"):
        NoisySensor(Flat(), 0, np.random.default_rng(0))


def test_averaged_frames_keep_the_flux_and_divide_the_variance():
    from pipeline.noise import NoisySensor

    class Flat:
        def image(self, phase):
            return np.full((64, 64), 2.0)

    for frames in (4, 10):
        s = NoisySensor(Flat(), 4096 * 50.0, np.random.default_rng(1), frames=frames)
        img = np.stack([s.image(None) for _ in range(10)])
        assert abs(img.mean() - 50.0) < 4 * np.sqrt(50.0 / frames / img.size)   # photons per pixel per frame
        assert abs(img.var() * frames / img.mean() - 1) < 0.05                  # Poisson / frames
    with pytest.raises(ValueError, match="frames"):
        NoisySensor(Flat(), 10.0, np.random.default_rng(0), frames=0)
