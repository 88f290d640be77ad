"""The Sensor and Mask protocols: a new Fourier-filtering mask is one class and one factory entry.

The toy mask here is a pyramid turned by 45 degrees (its pupil images lie on
the axes, not the diagonals): a mask nothing in the package knows. Given one
class and one line in :data:`pipeline.optics.mask.MASKS`, the system factory
builds it from ``system.mask``, and GS reconstructs a small phase measured by
the 4x finer binned simulator (not by the model: no inverse crime).
"""

import numpy as np
import pytest

from pipeline.optics import mask as masks
from pipeline.optics.mask import FocalMask, build_mask
from pipeline.optics.pupil import circular_pupil
from pipeline.optics.sensor import FourierFilterModel, Mask, Sensor
from pipeline.reconstruct.metrics import relative_error
from tests.campaign.conftest import make_cfg  # noqa: F401  (shared fixture)


class TurnedPyramid:
    """A four-sided pyramid turned by 45 degrees: ``Delta = -pi s (|u| + |v|)``, (u, v) the turned axes."""

    def __init__(self, separation: float):
        self.separation = float(separation)

    def field(self, n, q, offset=(0.0, 0.0), dtype=np.complex64):
        f = np.fft.fftfreq(n, d=1 / n) / q                     # lambda/D, FFT order
        fy, fx = np.meshgrid(f - offset[1], f - offset[0], indexing="ij")
        u, v = (fx + fy) / np.sqrt(2), (fx - fy) / np.sqrt(2)
        return np.exp(-1j * np.pi * self.separation * (np.abs(u) + np.abs(v))).astype(dtype)

    def at_wavelength(self, ratio):
        return self                                            # a pyramid: the same in lambda/D at every lambda


@pytest.fixture
def turned(monkeypatch):
    # The one factory line a new mask needs:
    monkeypatch.setitem(masks.MASKS, "turned", lambda spec: TurnedPyramid(spec["separation"]))


def test_the_pyramid_is_a_mask_and_its_model_a_sensor():
    mask = FocalMask.pyramid(1.2)
    model = FourierFilterModel(circular_pupil(16), mask)
    assert isinstance(mask, Mask) and isinstance(model, Sensor)
    assert not isinstance(object(), Mask)


def test_an_unknown_mask_kind_is_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"^system\.mask\.kind: unknown mask 'zwfs'"):
        build_mask({"kind": "zwfs"})
    with pytest.raises(ValueError, match=r"^system\.mask\.separation: must be > 0"):
        build_mask({"kind": "pyramid", "separation": -1.0})


def test_a_new_mask_conserves_energy_and_is_the_one_built(turned):
    p = 32
    model = FourierFilterModel(circular_pupil(p), build_mask({"kind": "turned", "separation": 1.2}))
    assert isinstance(model.mask, TurnedPyramid)
    np.testing.assert_allclose(np.abs(model.mask_field), 1, rtol=1e-6)
    phase = np.random.default_rng(0).normal(size=(3, p, p)) * circular_pupil(p)
    image = model.image(phase)
    np.testing.assert_allclose(image.sum(axis=(-2, -1)), model.pupil_energy, rtol=1e-5)
    pyramid = FourierFilterModel(circular_pupil(p), build_mask({"kind": "pyramid", "separation": 1.2}))
    assert np.abs(image - pyramid.image(phase)).max() > 0.1 * image.max()


def test_gs_reconstructs_through_a_new_mask_with_no_change_elsewhere(turned, make_cfg):
    from pipeline.system import build_system

    cfg = make_cfg("study=convergence", "scale=smoke", "system=tiny", "system.mask.kind=turned",
                   "system.oversample=4", "system.fft_backend=scipy")
    sys = build_system(cfg.system, with_linear=False)
    rng = np.random.default_rng(3)
    c = rng.normal(size=(2, len(sys.basis))) * np.arange(2, len(sys.basis) + 2) ** (-11 / 12)
    c *= 0.2 / np.sqrt((c**2).sum(axis=1, keepdims=True))              # 0.2 rad rms
    fine, truth = sys.basis_fine.synthesize(c.astype(np.float32)), sys.basis.synthesize(c)
    images = sys.simulator.image(fine)                                  # the 4x finer binned simulator
    phase = sys.gs.reconstruct(images, n_iter=50)
    eps = relative_error(phase, truth, sys.interior)
    # The pyramid's own GS on this system leaves eps ~ 0.1-0.2 (the binned edge floor); a wrong mask, ~1.
    assert np.all(eps < 0.35), eps


@pytest.mark.parametrize("mask, separable", [(FocalMask.pyramid(1.2), True), (TurnedPyramid(1.2), False)])
def test_the_models_image_by_two_1d_filters_is_its_2d_image(mask, separable):
    """A mask that is one outer product (the nominal pyramid, here with an apex offset) is imaged by two 1-D
    filters; the image equals the 2-D transforms' (focal field, mask, inverse) to 1e-12 of its largest pixel
    (complex128), and sums to the pupil's energy. The turned pyramid is not separable: the 2-D path."""
    m = FourierFilterModel(circular_pupil(16), mask, 4, dtype=np.complex128, fft_backend="scipy",
                           apex_offset=(0.1, -0.2))
    assert (m.separable_filter() is not None) == separable
    phase = np.random.default_rng(3).normal(size=(2, 16, 16)) * 0.5
    f = m.focal_field(phase) * m.mask_field
    flat = np.abs(m.fft.inverse(f)) ** 2
    got = m.image(phase)
    np.testing.assert_allclose(got, flat, atol=1e-12 * flat.max())
    np.testing.assert_allclose(got.sum(axis=(-2, -1)), m.pupil_energy, rtol=1e-12)
