"""GS on every mask of the family: the same loop, only the mask differs.

Measurements come from each mask's 4x finer binned simulator (not from the
reconstruction model: no inverse crime); errors are on the pupil eroded by
two pixels, where the binned edge's floor (see test_gs.py) does not dominate.
"""

import numpy as np
import pytest

from pipeline.basis.zernike import ZernikeBasis
from pipeline.optics.mask import build_mask
from pipeline.optics.pupil import circular_pupil, erode
from pipeline.optics.pwfs import BinnedSensor
from pipeline.optics.sensor import FourierFilterModel
from pipeline.reconstruct.gs import GerchbergSaxton
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.zernike_analytic import ZernikeAnalytic
from pipeline.optics.pupil import bin_image

P, O = 32, 4
SPECS = {"pyramid": {"kind": "pyramid", "separation": 1.2},
         "pyramid3": {"kind": "pyramid3", "separation": 1.2},
         "zernike": {"kind": "zernike", "theta": np.pi / 2, "dot_diameter": 1.06}}


def _system(kind):
    mask = build_mask(SPECS[kind])
    model = FourierFilterModel(circular_pupil(P), mask, 4, dtype=np.complex128)
    fine = FourierFilterModel(circular_pupil(P * O), mask, 4, dtype=np.complex128)
    return model, BinnedSensor(fine, O)


def _phases(rms, first_mode=0, n=3, seed=0):
    """Modal phases (50 Zernike modes, amplitudes ~ 1/k) at ``rms`` on both grids."""
    basis, fine = ZernikeBasis(50, P), ZernikeBasis(50, P * O)
    c = np.random.default_rng(seed).normal(size=(n, 50)) / np.arange(2, 52)
    c[:, :first_mode] = 0
    c *= rms / np.sqrt((c**2).sum(axis=1, keepdims=True))
    return fine.synthesize(c), basis.synthesize(c)


@pytest.mark.parametrize("kind, tol", [("pyramid", 0.1), ("pyramid3", 0.15), ("zernike", 0.03)])
def test_gs_reaches_the_truth_on_a_small_phase_for_every_mask(kind, tol):
    """0.1 rad rms, 100 iterations, P = 32. Measured interior eps (max of 3): pyramid 0.053, pyramid3
    0.096, zernike 0.012 (the pyramids' binned-edge floor, see test_gs.py, is larger: their pupil
    images' edges carry the ridges' diffraction); the same images through another mask's model: 1.3-6."""
    model, sim = _system(kind)
    fine, truth = _phases(0.1)
    images = sim.image(fine)
    interior = erode(model.pupil, 2)
    eps = relative_error(GerchbergSaxton(model).reconstruct(images, n_iter=100), truth, interior)
    assert np.all(eps < tol), eps
    other = "zernike" if kind != "zernike" else "pyramid"
    wrong, _ = _system(other)
    eps_wrong = relative_error(GerchbergSaxton(wrong).reconstruct(images, n_iter=100), truth, interior)
    assert np.all(eps_wrong > 0.4), eps_wrong


def test_analytic_zwfs_reconstruction_on_small_high_order_phases():
    """N'Diaye's formula is exact to second order where the reference wave does not change: modes from
    Z12 on (outside the dot) at 0.05 rad rms, measured by the simulator, the clear pupil as the detector
    records it. Measured interior eps 0.03-0.05 (tip-tilt and focus included: 0.04-0.17, the formula's
    known low-order bias). A flat wavefront reads 0.0026 rad at most inside (0.2 rad on the edge pixels:
    the binned simulator's edge is not the model's)."""
    model, sim = _system("zernike")
    analytic = ZernikeAnalytic(model, clear_pupil=bin_image(sim.sensor.pupil**2, O))
    interior = erode(model.pupil, 2)
    flat = analytic.reconstruct(sim.image(np.zeros((P * O, P * O))))
    assert np.abs(flat[interior > 0]).max() < 0.01
    fine, truth = _phases(0.05, first_mode=10)
    eps = relative_error(analytic.reconstruct(sim.image(fine)), truth, interior)
    assert np.all(eps < 0.08), eps
    # ... its second order shows at 0.2 rad rms (measured eps 0.065-0.078), where GS is still at its
    # small-phase floor (0.019-0.024)
    fine, truth = _phases(0.2, first_mode=10)
    images = sim.image(fine)
    eps_analytic = relative_error(analytic.reconstruct(images), truth, interior)
    eps_gs = relative_error(GerchbergSaxton(model).reconstruct(images, n_iter=100), truth, interior)
    assert np.all(eps_gs < 0.5 * eps_analytic), (eps_gs, eps_analytic)


def test_analytic_needs_a_zernike_model():
    model, _ = _system("pyramid")
    with pytest.raises(ValueError, match="^model: the analytic reconstructor needs a Zernike WFS model"):
        ZernikeAnalytic(model)
