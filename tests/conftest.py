"""Shared fixtures for the numerical-core tests.

Only one heavy object is shared: a small SEAL-like system (32-px pupil,
q = 4, separation 1.2, measurements simulated 4x finer and binned) with a
100-mode Zernike basis on both grids and a linear reconstructor whose
interaction matrix is measured on the simulator (as a bench measures its
own). Building it costs about 2 s, once per session.
"""

from types import SimpleNamespace

import numpy as np
import pytest

P_SMALL = 32          # reconstruction-model pupil, pixels across
OVERSAMPLE = 4        # the simulator's pupil is 4x finer (the paper's factor)
N_MODES = 100         # Zernike modes Noll 2-101


@pytest.fixture(scope="session")
def seal32():
    """Model, binned simulator, bases on both grids and the simulator's linear reconstructor.

    Attributes: ``model`` (PyramidModel, P = 32), ``sim`` (BinnedSensor over a
    128-px pupil), ``coarse`` / ``fine`` (ZernikeBasis on 32 / 128 px),
    ``linear`` (LinearReconstructor built on ``sim`` with the fine modes),
    ``pupil`` (the model's binary pupil).
    """
    from pipeline.basis.zernike import ZernikeBasis
    from pipeline.optics.pwfs import seal_like_models
    from pipeline.reconstruct.linear import LinearReconstructor

    model, sim = seal_like_models(P_SMALL, oversample=OVERSAMPLE)
    coarse = ZernikeBasis(N_MODES, P_SMALL)
    fine = ZernikeBasis(N_MODES, P_SMALL * OVERSAMPLE)
    linear = LinearReconstructor(sim, fine.modes)
    return SimpleNamespace(model=model, sim=sim, coarse=coarse, fine=fine, linear=linear,
                           pupil=model.pupil, P=P_SMALL, oversample=OVERSAMPLE)


@pytest.fixture(scope="session")
def modal_screen():
    """The function :func:`_modal_screen` (a fixture, so test modules need not import conftest)."""
    return _modal_screen


def _modal_screen(system, d_over_r0=None, rms=None, seed=0):
    """A phase known on both grids: a von Karman screen (or random modes scaled to ``rms``)
    projected on the system's modes, synthesized on the coarse and the fine grid.

    Returns ``(coefficients, phase_coarse, phase_fine)``.
    """
    from pipeline.atmosphere import von_karman_screen

    if d_over_r0 is not None:
        c = system.coarse.project(von_karman_screen(system.P, d_over_r0, seed=seed))
    else:
        rng = np.random.default_rng(seed)
        c = rng.normal(size=len(system.coarse)) * np.arange(2, len(system.coarse) + 2) ** (-11 / 12)
    phase = system.coarse.synthesize(c)
    if rms is not None:
        w = system.pupil
        c = c * rms / np.sqrt(np.sum(phase**2 * w) / w.sum())
        phase = system.coarse.synthesize(c)
    return c, phase, system.fine.synthesize(c)
