"""The command matrix over the pixels the interaction matrix sees, in float32, against the full float64 one."""

import numpy as np
import pytest

from pipeline.atmosphere import scale_to_rms, von_karman_screen
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pwfs import seal_like_models
from pipeline.reconstruct.linear import LinearReconstructor


@pytest.fixture(scope="module")
def zonal():
    """A zonal push-pull matrix measured on the 4x binned simulator (not the model), 10 actuators across a
    32-px pupil, and frames of residual screens on the simulator."""
    model, sim = seal_like_models(32, oversample=4)
    g = DMGeometry(n_across=12, pitch=1 / 10)
    dm = DeformableMirror(g, sim.n_pupil, actuators_in_pupil(g))
    full = LinearReconstructor(sim, dm.influence_functions(), amplitude=0.02, batch=8)
    fine = sim.pupil
    frames = np.stack([sim.image(scale_to_rms(von_karman_screen(sim.n_pupil, 8.0, seed=s, pupil=fine), fine, 0.2))
                       for s in range(3)])
    return full, frames


def test_the_restricted_matrix_reads_fewer_pixels_and_matches_to_its_energy(zonal):
    full, frames = zonal
    want = full.reconstruct(frames)
    scale = np.abs(want).max()
    errors, kept = [], []
    for energy in (1e-3, 1e-5, 1e-7):
        fast = full.restricted(energy)
        assert fast.command_matrix.dtype == np.float32 and fast.command_matrix.shape == (want.shape[1],
                                                                                         fast.pixels.size)
        got = fast.reconstruct(frames)
        assert got.dtype == np.float32 and got.shape == want.shape
        errors.append(float(np.abs(got - want).max() / scale))
        kept.append(fast.pixels.size / full.reference.size)
    # fewer pixels for a looser energy, and the commands within about sqrt(energy) of the full matrix's
    assert kept[0] < kept[1] <= kept[2] < 1
    assert errors[0] > errors[2]
    assert errors[0] < 3 * np.sqrt(1e-3) and errors[2] < 1e-4


def test_float64_at_a_tiny_energy_is_the_full_matrix(zonal):
    full, frames = zonal
    fast = full.restricted(1e-14, dtype=np.float64)
    want = full.reconstruct(frames)
    np.testing.assert_allclose(fast.reconstruct(frames), want, atol=1e-6 * np.abs(want).max())


def test_the_frame_is_normalised_by_its_whole_flux(zonal):
    """Twice the light, the same commands: the signal divides by the sum over every pixel, not the kept ones."""
    full, frames = zonal
    fast = full.restricted(1e-4)
    np.testing.assert_allclose(fast.reconstruct(2.0 * frames[0]), fast.reconstruct(frames[0]), rtol=1e-5,
                               atol=1e-6 * np.abs(fast.reconstruct(frames[0])).max())


def test_bad_arguments(zonal):
    full, frames = zonal
    for energy in (0.0, 1.0, -1e-3):
        with pytest.raises(ValueError, match="^energy:"):
            full.restricted(energy)
    fast = full.restricted(1e-4)
    with pytest.raises(ValueError, match="^restricted:"):
        fast.restricted(1e-4)
    with pytest.raises(ValueError, match="^images: a frame has no flux"):
        fast.reconstruct(np.zeros_like(frames[0]))
    with pytest.raises(ValueError, match="^images: expected shape"):
        fast.reconstruct(frames[0, :4])
