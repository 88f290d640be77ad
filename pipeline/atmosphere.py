"""von Kármán phase screens, generated with HCIpy: static, or frozen flow blown across the pupil.

Screens live on the pupil grid of :mod:`pipeline.optics.pupil` (pixel
centres, diameter 1), with the telescope diameter as the length unit:
``r0 = 1 / D_over_r0`` and ``L0 = L0_over_D``; a frozen-flow screen also
needs the diameter in metres, which with the wind and the frame rate sets
how far it moves between frames.
"""

from __future__ import annotations

import functools

import numpy as np

from pipeline.hcipy_import import hcipy as import_hcipy

#: Wavelength at which r0 is given and the phase returned (any value: only the ratio matters).
_WAVELENGTH = 500e-9


def von_karman_screen(n_px: int, d_over_r0: float, l0_over_d: float = 25 / 8, seed: int | np.random.SeedSequence = 0,
                      oversampling: int = 4, pupil: np.ndarray | None = None) -> np.ndarray:
    """One static von Kármán phase screen over the pupil.

    Parameters
    ----------
    n_px : int
        Pixels across the pupil.
    d_over_r0 : float
        Telescope diameter over Fried parameter, at the wavelength of the phase.
    l0_over_d : float
        Outer scale in telescope diameters (default 25 m on an 8 m telescope).
    seed : int or SeedSequence
        Random seed (the same seed gives the same screen).
    oversampling : int
        HCIpy's spectral oversampling, which sets how well scales beyond ``D``
        (tip-tilt, low orders) are represented.
    pupil : ndarray, optional
        ``(n_px, n_px)`` weights; piston is removed over it (default: disk).

    Returns
    -------
    ndarray, shape (n_px, n_px), radians, zero-mean over the pupil and zero outside it.
    """
    if not d_over_r0 > 0:
        raise ValueError(f"d_over_r0: must be > 0, got {d_over_r0}")
    if not l0_over_d > 0:
        raise ValueError(f"l0_over_d: must be > 0, got {l0_over_d}")
    if int(n_px) != n_px or n_px < 2:
        raise ValueError(f"n_px: must be an integer >= 2, got {n_px}")
    if isinstance(seed, np.random.SeedSequence):
        seed = int(seed.generate_state(1, dtype=np.uint32)[0])
    # HCIpy's FiniteAtmosphericLayer(grid, cn2, L0, oversampling, seed).phase_for(wavelength), its noise factory
    # (which depends on no seed: a third of a screen's time on a 424-px grid) built once
    noise = _noise_factory(int(n_px), float(d_over_r0), float(l0_over_d), int(oversampling)).make_random(
        np.random.default_rng(int(seed)))
    phase = np.asarray(noise.shifted(np.zeros(2))() / _WAVELENGTH).reshape(int(n_px), int(n_px))
    return remove_piston(phase, _disk(int(n_px)) if pupil is None else pupil)


@functools.lru_cache(maxsize=4)
def _noise_factory(n_px: int, d_over_r0: float, l0_over_d: float, oversampling: int):
    """The spectral-noise factory of HCIpy's ``FiniteAtmosphericLayer`` for these parameters (as it builds it)."""
    hcipy = import_hcipy()
    cn2 = hcipy.Cn_squared_from_fried_parameter(1.0 / d_over_r0, _WAVELENGTH)
    psd = hcipy.power_spectral_density_von_karman(hcipy.fried_parameter_from_Cn_squared(cn2, 1), l0_over_d)
    return hcipy.SpectralNoiseFactoryMultiscale(psd, hcipy.make_pupil_grid(n_px, 1.0), oversampling)


#: A frozen-flow layer's length, pupil diameters (:class:`FrozenFlowScreen`'s ``oversampling``): it repeats after it.
FROZEN_FLOW_OVERSAMPLING = 4


def frozen_flow_travel(wind_speed: float, frame_rate: float, diameter: float, frames: float) -> float:
    """Pupil diameters a frozen-flow layer moves in ``frames`` frames (wind m/s, frame rate Hz, diameter m)."""
    return float(wind_speed) * float(frames) / float(frame_rate) / float(diameter)


def frozen_flow_reach(oversampling: int = FROZEN_FLOW_OVERSAMPLING) -> float:
    """Pupil diameters a periodic layer of ``oversampling`` diameters may move before any of it comes back."""
    return float(oversampling) - 1.0


class FrozenFlowScreen:
    """A von Kármán layer moving across the pupil at the wind speed (Taylor's frozen flow).

    HCIpy's :class:`FiniteAtmosphericLayer` with a velocity: the screen of
    :func:`von_karman_screen` (the same generator, oversampling and seed give
    the same frame 0) translated by an exact Fourier shift, so frame ``k`` is
    frame 0 moved by ``wind_speed * k / frame_rate`` metres along the wind.
    The layer is periodic over ``oversampling`` pupil diameters: frames are
    refused once the screen has travelled ``oversampling - 1`` diameters,
    before any part of it could come back into the pupil.

    Parameters
    ----------
    n_px : int
        Pixels across the pupil.
    d_over_r0, l0_over_d : float
        Turbulence strength and outer scale, as :func:`von_karman_screen`.
    diameter : float
        Telescope diameter, m.
    wind_speed : float
        m/s (0: a static screen).
    frame_rate : float
        Frames per second, Hz.
    seed : int or SeedSequence
    direction : float
        Wind direction, degrees from +x towards +y: the pattern moves that way.
    oversampling : int
        As :func:`von_karman_screen`.
    pupil : ndarray, optional
        ``(n_px, n_px)`` weights; piston is removed over it (default: disk).

    Calling the screen with a frame index returns that frame's phase
    (radians, piston-free, zero outside the pupil).
    """

    def __init__(self, n_px: int, d_over_r0: float, l0_over_d: float, diameter: float, wind_speed: float,
                 frame_rate: float, seed: int | np.random.SeedSequence = 0, direction: float = 0.0,
                 oversampling: int = FROZEN_FLOW_OVERSAMPLING, pupil: np.ndarray | None = None):
        checks = (("d_over_r0", d_over_r0, d_over_r0 > 0, "> 0"), ("l0_over_d", l0_over_d, l0_over_d > 0, "> 0"),
                  ("diameter", diameter, diameter > 0, "> 0"), ("wind_speed", wind_speed, wind_speed >= 0, ">= 0"),
                  ("frame_rate", frame_rate, frame_rate > 0, "> 0"),
                  ("oversampling", oversampling, int(oversampling) == oversampling and oversampling >= 2,
                   "an integer >= 2"), ("n_px", n_px, int(n_px) == n_px and n_px >= 2, "an integer >= 2"))
        for key, value, ok, what in checks:
            if not ok:
                raise ValueError(f"{key}: must be {what}, got {value!r}")
        hcipy = import_hcipy()
        self.n_px, self.frame_rate, self.diameter = int(n_px), float(frame_rate), float(diameter)
        grid = hcipy.make_pupil_grid(self.n_px, 1.0)   # lengths in pupil diameters, as the static screens
        cn2 = hcipy.Cn_squared_from_fried_parameter(1.0 / d_over_r0, _WAVELENGTH)
        t = np.radians(float(direction))
        #: the pattern's velocity, pupil diameters per second (x, y)
        self.velocity = float(wind_speed) / self.diameter * np.array([np.cos(t), np.sin(t)])
        if isinstance(seed, np.random.SeedSequence):
            seed = int(seed.generate_state(1, dtype=np.uint32)[0])
        # HCIpy 0.7's FiniteAtmosphericLayer moves its screen by (v_y, v_x) along (x, y): the velocity is
        # handed over transposed, so the pattern moves along ``direction`` (checked in the tests)
        self.layer = hcipy.FiniteAtmosphericLayer(grid, cn2, L0=l0_over_d, velocity=self.velocity[::-1].copy(),
                                                  oversampling=int(oversampling), seed=int(seed))
        #: the screen's shift per frame, pixels (x, y)
        self.shift_per_frame = self.velocity / self.frame_rate * self.n_px
        self.wind_speed = float(wind_speed)
        self.max_travel = frozen_flow_reach(oversampling)
        self.pupil = _disk(self.n_px) if pupil is None else pupil
        self._k, self._phase = None, None

    def travel(self, k: int) -> float:
        """Pupil diameters the screen has moved by at frame ``k``."""
        return frozen_flow_travel(self.wind_speed, self.frame_rate, self.diameter, k)

    def __call__(self, k: int) -> np.ndarray:
        if k != self._k:
            if self.travel(k) > self.max_travel:
                raise ValueError(f"frame {k}: the screen has moved {self.travel(k):.2f} pupil diameters, beyond "
                                 f"the {self.max_travel:g} its periodic layer holds before repeating")
            self.layer.evolve_until(k / self.frame_rate)
            phase = np.asarray(self.layer.phase_for(_WAVELENGTH)).reshape(self.n_px, self.n_px)
            self._k, self._phase = k, remove_piston(phase, self.pupil)
        return self._phase


def _disk(n_px: int) -> np.ndarray:
    x = (np.arange(n_px) - (n_px - 1) / 2) / n_px
    return ((x[None, :] ** 2 + x[:, None] ** 2) <= 0.25).astype(float)


def remove_piston(phase: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """Subtract the pupil-weighted mean and zero the phase outside the pupil."""
    w = np.asarray(pupil, dtype=float)
    mean = np.sum(phase * w, axis=(-2, -1), keepdims=True) / w.sum()
    return (phase - mean) * (w > 0)


def scale_to_rms(phase: np.ndarray, pupil: np.ndarray, rms: float) -> np.ndarray:
    """Rescale phase maps (piston removed) to a target rms over the pupil (radians)."""
    phase = remove_piston(phase, pupil)
    current = pupil_rms(phase, pupil)
    scale = np.divide(rms, current, out=np.zeros_like(np.asarray(current, dtype=float)), where=current > 0)
    return phase * np.asarray(scale)[..., None, None]


def pupil_rms(phase: np.ndarray, pupil: np.ndarray) -> np.ndarray:
    """Pupil-weighted rms of phase maps after piston removal (radians)."""
    w = np.asarray(pupil, dtype=float)
    p = remove_piston(phase, w)
    return np.sqrt(np.sum(p**2 * w, axis=(-2, -1)) / w.sum())


def zernike_variances(noll, d_over_r0: float, l0_over_d: float = np.inf) -> np.ndarray:
    """Variance [rad^2] of each Zernike coefficient (Noll's normalisation: unit rms over the pupil) of von
    Kármán turbulence at ``D / r0`` and outer scale ``L0 / D`` (``inf``: Kolmogorov).

    The phase spectrum ``0.023 r0^(-5/3) (k^2 + L0^-2)^(-11/6)`` against a mode
    of radial order ``n``, whose transform is ``sqrt(n + 1) 2 J_{n+1}(pi D k) / (pi D k)``
    (Noll 1976), integrated over the spatial frequencies::

        <a_j^2> = 2 pi (n + 1) 0.023 pi^(5/3) (D/r0)^(5/3) int x (x^2 + x0^2)^(-11/6) (2 J_{n+1}(x) / x)^2 dx

    with ``x0 = pi D / L0``: the same for every mode of one radial order.
    Kolmogorov's tilt is 0.449 (D/r0)^(5/3) per axis; a finite outer scale
    lowers the low orders most (tilt halves at L0 = 20 D). Piston (``n = 0``)
    is infinite without an outer scale.
    """
    if not d_over_r0 > 0:
        raise ValueError(f"d_over_r0: must be > 0, got {d_over_r0}")
    if not l0_over_d > 0:
        raise ValueError(f"l0_over_d: must be > 0, got {l0_over_d}")
    from pipeline.basis.zernike import radial_order

    n = radial_order(np.ravel(noll))
    x0 = 0.0 if np.isinf(l0_over_d) else float(np.pi / l0_over_d)
    per_order = {k: _order_variance(int(k), x0) for k in np.unique(n)}
    return float(d_over_r0) ** (5 / 3) * np.array([per_order[k] for k in n]).reshape(np.shape(noll))


@functools.lru_cache(maxsize=4096)
def _order_variance(n: int, x0: float) -> float:
    """``<a_j^2>`` of radial order ``n`` at ``D = r0`` (see :func:`zernike_variances`)."""
    from scipy import integrate, special

    if n == 0 and x0 == 0:
        return np.inf

    def f(x):
        return x * (x * x + x0 * x0) ** (-11 / 6) * (2 * special.jv(n + 1, x) / x) ** 2 if x > 0 else (
            0.0 if n > 0 else x * (x * x + x0 * x0) ** (-11 / 6))

    # The Bessel function peaks near x ~ n and oscillates beyond: pieces of about a period up to top, relative
    # tolerances (high orders' variances are ~1e-6 of tilt's); beyond, J^2 averages 1 / (pi x), so the tail is
    # (4 / pi) int x^(-17/3) dx.
    top = max(100.0, 10.0 * n)
    edges = np.linspace(0.0, top, int(top / 4) + 1)
    total = sum(integrate.quad(f, a, b, limit=200, epsabs=0, epsrel=1e-10)[0] for a, b in zip(edges[:-1], edges[1:]))
    total += 4 / np.pi * top ** (-14 / 3) / (14 / 3)
    return 2 * np.pi * (n + 1) * 0.023 * np.pi ** (5 / 3) * total
