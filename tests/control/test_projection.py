"""The DM projection by sparse normal equations against the dense pseudo-inverse, and the DM's fitting error."""

import numpy as np
import pytest

from pipeline.atmosphere import pupil_rms, scale_to_rms, von_karman_screen
from pipeline.control.projection import CommandProjector, FittingError
from pipeline.optics.dm import DeformableMirror, DMGeometry, actuators_in_pupil
from pipeline.optics.pupil import circular_pupil


def _dense(dm, weights, rcond=1e-3):
    """The projection written independently: SVD pseudo-inverse of the piston-removed, weighted influence matrix."""
    inside = weights > 0
    sw = np.sqrt(weights[inside])
    f = dm.influence_functions()[:, inside] * sw
    f = f - np.outer(f @ sw, sw) / weights.sum()
    m = np.linalg.pinv(f.T, rcond=rcond)

    def project(phase):
        ph = phase[..., inside] * sw
        return (ph - np.outer(ph.reshape(-1, sw.size) @ sw, sw).reshape(ph.shape) / weights.sum()) @ m.T
    return project


@pytest.fixture(scope="module")
def seal_dm():
    """SEAL's DM as the loops see it: 24 actuators across a 106-px pupil, misregistered, 484 driven."""
    nominal = DMGeometry(n_across=32, pitch=1 / 24)
    g = nominal.misregistered(scale=1.015, shift_pitches=(0.3, -0.2), rotation=0.5)
    return DeformableMirror(g, 106, actuators_in_pupil(g, 0.5)), circular_pupil(106)


def test_sparse_normal_equations_match_the_dense_pseudo_inverse(seal_dm):
    dm, pupil = seal_dm
    screens = np.stack([scale_to_rms(von_karman_screen(106, 32.0, seed=s, pupil=pupil), pupil, 1.0)
                        for s in range(3)])
    want = _dense(dm, pupil)(screens)
    scale = np.abs(want).max()
    got = CommandProjector(dm, pupil)(screens)
    assert got.shape == (3, dm.n_commands)
    assert np.abs(got - want).max() < 1e-7 * scale          # the influence cut (1e-10 of the peak) and rounding
    exact = CommandProjector(dm, pupil, cut=0.0)(screens)
    assert np.abs(exact - want).max() < 1e-10 * scale       # the normal equations alone
    assert np.abs(got - want).max() > 0                     # the two paths are not the same arithmetic


def test_an_ill_conditioned_edge_actuator_is_cut_as_the_dense_pinv_cuts_it():
    """Actuators far outside the pupil are barely seen: rcond removes the same directions on both paths."""
    g = DMGeometry(n_across=12, pitch=1 / 8)
    dm, pupil = DeformableMirror(g, 48, actuators_in_pupil(g, 1.5)), circular_pupil(48)
    phase = scale_to_rms(von_karman_screen(48, 8.0, seed=1, pupil=pupil), pupil, 1.0)
    for rcond in (1e-1, 1e-2):
        want = _dense(dm, pupil, rcond)(phase)
        np.testing.assert_allclose(CommandProjector(dm, pupil, rcond=rcond, cut=0.0)(phase), want,
                                   atol=1e-8 * np.abs(want).max())


def test_projector_refuses_bad_arguments(seal_dm):
    dm, pupil = seal_dm
    for kw, key in ((dict(weights=np.ones((5, 5))), "weights"), (dict(rcond=0.0), "rcond"),
                    (dict(cut=1.0), "cut")):
        args = dict(weights=pupil) | kw
        with pytest.raises(ValueError, match=f"^{key}:"):
            CommandProjector(dm, args.pop("weights"), **args)


def test_fitting_error_is_nothing_on_a_dm_shape_and_everything_beyond_its_pitch():
    """The mirror makes its own shapes (to what fitting them on the 2x coarser grid loses: the block mean of a
    Gaussian 4 px wide is not its value at the block's centre); a checkerboard at the pixel scale it cannot make
    at all."""
    g = DMGeometry(n_across=12, pitch=1 / 8)
    fine, coarse = circular_pupil(96), circular_pupil(48)
    dm_fine = DeformableMirror(g, 96, actuators_in_pupil(g))

    def to_model(phase):   # 2 x 2 block mean, as the system's fine-to-model map on a binary pupil
        return phase.reshape(48, 2, 48, 2).mean(axis=(1, 3)) * (coarse > 0)
    fit = FittingError(dm_fine, to_model, coarse, fine)
    own = dm_fine.phase(np.random.default_rng(2).normal(size=dm_fine.n_commands)) * fine
    assert fit(own) < 0.03 * pupil_rms(own, fine)
    y, x = np.indices((96, 96))
    checker = 0.3 * (-1.0) ** ((x // 2 + y // 2) % 2) * fine
    assert fit(checker) == pytest.approx(float(pupil_rms(checker, fine)), rel=0.02)
