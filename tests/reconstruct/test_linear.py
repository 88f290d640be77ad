"""Tests for pipeline.reconstruct.linear: interaction matrices (push-pull and derivative) and their pseudo-inverse.

No inverse crime in the physics test: the interaction matrix is measured on
the measuring simulator (the 4x-finer binned sensor, as a bench measures its
own), and the reconstruction is compared with the true phase on the model
grid. Unit tests of the algebra may use a single small model throughout.
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import FocalMask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.pwfs import PyramidModel
from pipeline.reconstruct.linear import (LinearReconstructor, interaction_chunk, interaction_columns, normalised_signal,
                                         push_pull_columns)
from pipeline.reconstruct.metrics import relative_error


def test_small_phase_on_the_binned_simulator(seal32, modal_screen):
    """0.05 rad rms over Noll 2-101 (a -11/6 power-law spectrum), measured by
    the 128-px simulator binned to the 32-px model's detector: eps < 5% (the
    issue's threshold) on the model grid. Measured eps ~ 1%: the remaining
    error is the push-pull matrix's 0.01 rad linearisation at 0.05 rad."""
    s = seal32
    eps = []
    for seed in (0, 1):
        _, phase, fine = modal_screen(s, rms=0.05, seed=seed)
        c = s.linear.reconstruct(s.sim.image(fine))
        eps.append(relative_error(s.coarse.synthesize(c), phase, s.pupil))
    assert max(eps) < 0.05


@pytest.fixture(scope="module")
def small():
    model = PyramidModel(circular_pupil(16), FocalMask.pyramid(1.2), 4, dtype=np.complex128)
    basis = ZernikeBasis(10, 16)
    return model, basis, LinearReconstructor(model, basis.modes, amplitude=1e-3, batch=3)


def test_reference_and_shapes(small):
    model, basis, lin = small
    np.testing.assert_allclose(lin.reference, model.image(np.zeros((16, 16))))
    assert lin.interaction_matrix.shape == (model.n_det**2, 10)
    assert lin.command_matrix.shape == (10, model.n_det**2)
    np.testing.assert_allclose(lin.command_matrix @ lin.interaction_matrix, np.eye(10), atol=1e-8)


def test_interaction_matrix_is_the_derivative(small):
    """Column k = d s / d a_k: a central finite difference with a different step agrees."""
    model, basis, lin = small
    k, h = 4, 1e-4
    ref = model.image(np.zeros((16, 16)))
    d = (normalised_signal(model.image(h * basis.modes[k]), ref)
         - normalised_signal(model.image(-h * basis.modes[k]), ref)) / (2 * h)
    np.testing.assert_allclose(lin.interaction_matrix[:, k], d.ravel(), rtol=1e-4, atol=1e-9)


def test_derivative_matrix_is_the_limit_of_the_push_pull(small):
    """``method="derivative"`` against push-pulls of shrinking amplitude: the gap falls as a**2 (complex128)."""
    model, basis, lin = small
    d = LinearReconstructor(model, basis.modes, method="derivative").interaction_matrix
    scale = np.abs(d).max()
    gaps = [np.abs(push_pull_columns(model, basis.modes, a) - d).max() / scale for a in (1e-2, 1e-3)]
    assert gaps[0] < 1e-3
    assert 50 < gaps[0] / gaps[1] < 200       # a**2: 100 for a tenfold smaller step
    np.testing.assert_allclose(lin.interaction_matrix, d, rtol=0, atol=3e-6 * scale)   # lin: a = 1e-3


def test_derivative_chunks_are_the_whole_derivative_matrix(small):
    model, basis, _ = small
    whole = interaction_columns(model, basis.modes, 0.01, "derivative")
    parts = [interaction_chunk(model, basis.modes, 10, i, 3, 0.01, method="derivative") for i in range(3)]
    np.testing.assert_array_equal(np.concatenate([p["columns"] for p in parts], axis=1), whole)
    np.testing.assert_array_equal(parts[0]["reference"], model.image(np.zeros((16, 16))))
    assert "reference" not in parts[1]


def test_a_measured_sensor_has_no_derivative_matrix(small):
    model, basis, _ = small

    class Measured:   # frames only, as a bench or a noisy sensor gives them
        def image(self, phase):
            return model.image(phase)

    with pytest.raises(ValueError, match=r"^method: a Measured has no image_derivative"):
        interaction_columns(Measured(), basis.modes, 0.01, "derivative")
    with pytest.raises(ValueError, match=r"^method: unknown"):
        interaction_columns(model, basis.modes, 0.01, "secant")
    np.testing.assert_array_equal(interaction_columns(Measured(), basis.modes[:2], 1e-3, "push_pull"),
                                  push_pull_columns(model, basis.modes[:2], 1e-3))


def test_recovers_single_modes_in_the_linear_regime(small):
    model, basis, lin = small
    c = np.zeros((3, 10))
    c[0, 0], c[1, 5], c[2] = 0.01, -0.01, np.linspace(-0.005, 0.005, 10)
    rec = lin.reconstruct(model.image(basis.synthesize(c)))
    np.testing.assert_allclose(rec, c, atol=2e-4)


def test_signal_is_flux_normalised(small):
    model, basis, lin = small
    im = model.image(basis.synthesize(np.full(10, 0.01)))
    np.testing.assert_allclose(lin.reconstruct(7.5 * im), lin.reconstruct(im), rtol=1e-10)
    assert np.abs(normalised_signal(3 * lin.reference, lin.reference)).max() < 1e-15
    np.testing.assert_allclose(lin.reconstruct(lin.reference), 0, atol=1e-12)


def test_from_matrices_round_trip(small):
    model, basis, lin = small
    again = LinearReconstructor.from_matrices(lin.reference, lin.interaction_matrix)
    im = model.image(basis.synthesize(np.linspace(0, 0.01, 10)))
    np.testing.assert_allclose(again.reconstruct(im), lin.reconstruct(im), atol=1e-12)
    with pytest.raises(ValueError, match=r"^interaction_matrix\b"):
        LinearReconstructor.from_matrices(lin.reference, lin.interaction_matrix[:-1])


def test_bad_arguments(small):
    model, basis, lin = small
    with pytest.raises(ValueError, match=r"^modes\b"):
        LinearReconstructor(model, basis.modes[0])
    with pytest.raises(ValueError, match=r"^amplitude\b"):
        LinearReconstructor(model, basis.modes, amplitude=0)
    with pytest.raises(ValueError, match=r"^batch\b"):
        LinearReconstructor(model, basis.modes, batch=0)
    with pytest.raises(ValueError, match=r"^phase\b"):
        LinearReconstructor(model, ZernikeBasis(3, 20).modes)     # modes on the wrong grid
    with pytest.raises(ValueError, match=r"^images\b"):
        lin.reconstruct(np.zeros((10, 10)))
    bad = lin.reference.copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match=r"^images\b"):
        lin.reconstruct(bad)
    with pytest.raises(ValueError, match=r"^images\b"):
        lin.reconstruct(np.zeros_like(lin.reference))


def test_tall_pinv_matches_numpy_and_falls_back_when_ill_conditioned():
    from pipeline.reconstruct.linear import tall_pinv

    rng = np.random.default_rng(3)
    d = rng.standard_normal((5000, 40)) * np.linspace(1, 20, 40)          # cond ~ 20, as our matrices
    ref = np.linalg.pinv(d)
    np.testing.assert_allclose(tall_pinv(d, block=700), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    c32 = tall_pinv(d.astype(np.float32), dtype=np.float32)
    assert c32.dtype == np.float32
    np.testing.assert_allclose(c32, ref, rtol=0, atol=1e-6 * np.abs(ref).max())
    # cond 1e6: the Gram matrix would lose ~12 digits, so the SVD is used (and agrees with numpy's).
    bad = d * np.logspace(0, -6, 40)
    np.testing.assert_allclose(tall_pinv(bad), np.linalg.pinv(bad), rtol=1e-10, atol=0)
