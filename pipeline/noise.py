"""Detector noise: photon (Poisson) noise and Gaussian read noise."""

from __future__ import annotations

import numpy as np


def photon_noise(image: np.ndarray, photons: float, rng: np.random.Generator,
                 read_noise: float = 0.0) -> np.ndarray:
    """Noisy detector frames for a given total photon count.

    Parameters
    ----------
    image : ndarray, shape (..., H, W)
        Noise-free intensity, any linear unit, >= 0.
    photons : float
        Total photons in each frame (the image is normalised to this sum).
    rng : numpy.random.Generator
        Source of randomness (pass one seeded per case for reproducibility).
    read_noise : float
        Gaussian read noise, electrons rms per pixel.

    Returns
    -------
    ndarray, shape (..., H, W), float64, in photo-electrons.
    """
    image = np.asarray(image, dtype=float)
    if not np.all(np.isfinite(image)) or image.min() < 0:
        raise ValueError("image: must be finite and >= 0")
    if not photons > 0:
        raise ValueError(f"photons: must be > 0, got {photons}")
    if read_noise < 0:
        raise ValueError(f"read_noise: must be >= 0, got {read_noise}")
    total = image.sum(axis=(-2, -1), keepdims=True)
    if np.any(total <= 0):
        raise ValueError("image: a frame is all zeros")
    frames = rng.poisson(image * (photons / total)).astype(float)
    if read_noise > 0:
        frames += rng.normal(0.0, read_noise, size=frames.shape)
    return frames


def noisy_draws(image: np.ndarray, photons: float, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` photon-noise frames (draws, H, W) [photo-electrons] of one noise-free ``image`` at ``photons`` a
    frame: what a reconstructor's propagated noise is measured on (:func:`pipeline.reconstruct.metrics.
    modal_noise`); the same draws as ``draws`` calls of :func:`photon_noise` in turn."""
    image = np.asarray(image)
    return photon_noise(np.broadcast_to(image, (int(draws),) + image.shape), float(photons), rng)


class NoisySensor:
    """A sensor whose frames carry photon (and read) noise: ``photons`` per frame.

    Parameters
    ----------
    sensor
        Anything with ``image(phase)``.
    photons : float
        Total photons in each frame.
    rng : numpy.random.Generator
        Seeded per case: the draws follow the frames' order.
    read_noise : float
        Electrons rms per pixel.
    frames : int
        Frames averaged into each image, as a bench averages a calibration's
        frames (each of ``photons``): the noise falls as ``1 / sqrt(frames)``.
    """

    def __init__(self, sensor, photons: float, rng: np.random.Generator, read_noise: float = 0.0, frames: int = 1):
        if not photons > 0:
            raise ValueError(f"photons: must be > 0, got {photons}")
        if int(frames) != frames or frames < 1:
            raise ValueError(f"frames: must be an integer >= 1, got {frames}")
        self.sensor, self.photons, self.rng, self.read_noise = sensor, float(photons), rng, float(read_noise)
        self.frames = int(frames)

    def image(self, phase: np.ndarray) -> np.ndarray:
        """Noisy frames (photo-electrons per frame) of ``sensor.image(phase)``, averaged over ``frames``."""
        clean = self.sensor.image(phase)
        if self.frames == 1:
            return photon_noise(clean, self.photons, self.rng, self.read_noise)
        out = photon_noise(clean, self.photons, self.rng, self.read_noise)
        for _ in range(self.frames - 1):
            out += photon_noise(clean, self.photons, self.rng, self.read_noise)
        return out / self.frames
