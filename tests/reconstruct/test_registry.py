"""The reconstructor registry: names, masks, budgets, one-line refusals, and what it runs on a system."""

import numpy as np
import pytest

from pipeline.reconstruct.linear import LinearReconstructor
from pipeline.reconstruct.metrics import relative_error
from pipeline.reconstruct.registry import RECONSTRUCTORS, SOLVER_NAMES, check_names, parse, reconstruct
from pipeline.reconstruct.solvers import SOLVERS
from pipeline.reconstruct.unwrap import unwrap_phase
from tests.campaign.conftest import make_cfg  # noqa: F401  (shared fixture)


def test_every_solver_is_a_reconstructor_and_names_parse():
    # a solver added to SOLVERS is known to every study without another edit
    assert set(SOLVERS) - {"gs"} == set(SOLVER_NAMES) <= set(RECONSTRUCTORS)
    assert parse("raar_25") == ("raar", 25) and parse("gs_unwrap_200") == ("gs_unwrap", 200)
    assert parse("linear") == ("linear", None)
    for bad in ("linear_5", "gs_unwrap_0", "foo", "raar_x"):
        with pytest.raises(ValueError, match="unknown reconstructor"):
            parse(bad)
    assert RECONSTRUCTORS["analytic"].supports("zernike") and not RECONSTRUCTORS["analytic"].supports("pyramid")
    assert RECONSTRUCTORS["modulated"].supports("pyramid3") and RECONSTRUCTORS["ml"].supports("zernike")


@pytest.mark.parametrize("names, kw, match", [
    (["linear", "foo"], {}, "unknown 'foo'"),
    (["gs", "gs"], {}, "needs distinct"),
    (["analytic"], {"kind": "pyramid"}, "needs a zernike mask"),
    (["modulated"], {"kind": "zernike"}, "needs a pyramid or pyramid3 mask"),
    (["raar"], {"with_budget": True}, "unknown 'raar'"),
    (["raar_25"], {}, "unknown 'raar_25'"),
    (["linear_3"], {"with_budget": True}, "unknown 'linear_3'"),
    (["gs"], {"allowed": ["linear", "gs_unwrap"]}, "unknown 'gs'"),
])
def test_a_bad_name_is_refused_in_one_line_naming_the_key(names, kw, match):
    with pytest.raises(ValueError) as err:
        check_names(names, key="study.reconstructors", **kw)
    msg = str(err.value)
    assert msg.startswith("study.reconstructors: ") and match in msg and "\n" not in msg


def test_good_names_pass():
    check_names(["linear", "raar_25", "gs_unwrap_200"], "pyramid", with_budget=True)
    check_names(["linear", "gs", "ml", "analytic"], "zernike")
    check_names(["raar", "raar_5"], with_budget=None)


@pytest.fixture
def tiny(make_cfg):  # noqa: F811
    from pipeline.system import build_system

    cfg = make_cfg("study=convergence", "scale=smoke", "system=tiny", "system.fft_backend=scipy")
    sys = build_system(cfg.system, with_linear=False)
    sys.linear = LinearReconstructor(sys.simulator, sys.basis_fine.modes, amplitude=0.01)
    return sys


def test_reconstruct_runs_each_name_and_gs_once_for_gs_and_its_unwrapping(tiny):
    sys = tiny
    rng = np.random.default_rng(4)
    c = rng.normal(size=(2, len(sys.basis))) * np.arange(2, len(sys.basis) + 2) ** (-11 / 12)
    c *= 0.3 / np.sqrt((c**2).sum(axis=1, keepdims=True))              # 0.3 rad rms
    fine, truth = sys.basis_fine.synthesize(c.astype(np.float32)), sys.basis.synthesize(c)
    images = sys.simulator.image(fine)                                  # the finer binned simulator
    res = reconstruct(sys, ["linear", "gs", "gs_unwrap", "raar", "gs_unwrap_3"], sys.noiseless(images),
                      budgets=[5, 30])
    assert list(res) == ["linear", "gs", "gs_unwrap", "raar", "gs_unwrap_3"]
    assert res["gs"].budgets == (5, 30) and res["gs_unwrap_3"].budgets == (3,) and res["linear"].budgets is None
    # GS + unwrap is the unwrapping of GS's own phases (one GS run, budgets 3, 5, 30)
    np.testing.assert_array_equal(res["gs"].phase, sys.gs.reconstruct(images, record_at=[5, 30]))
    np.testing.assert_array_equal(res["gs_unwrap"].phase,
                                  unwrap_phase(sys.gs.reconstruct(images, record_at=[3, 5, 30]), sys.pupil,
                                               sys.unwrap)[1:])
    # the modal reconstructor's phase is its coefficients' synthesis, and back
    np.testing.assert_array_equal(res["linear"].pupil(sys.basis), sys.basis.synthesize(res["linear"].coefficients[0]))
    np.testing.assert_array_equal(res["gs_unwrap"].modal(sys.basis, 30), sys.basis.project(res["gs_unwrap"].phase[1]))
    # physics: each recovers a small phase measured by the finer simulator (not the model: no inverse crime)
    for name, budget in (("linear", None), ("gs_unwrap", 30), ("raar", 30)):
        eps = relative_error(res[name].pupil(sys.basis, budget), truth, sys.interior)
        assert np.all(eps < 0.35), (name, eps)
    # every budgeted name spends its whole budget, its certificate's propagation included, and has one per frame
    for name in ("gs", "gs_unwrap", "raar"):
        np.testing.assert_array_equal(res[name].cost, [[5, 5], [30, 30]])
        assert res[name].certificate.score.shape == (2, 2)
    np.testing.assert_array_equal(res["gs_unwrap_3"].cost, [[3, 3]])
    with pytest.raises(ValueError, match="budgets"):
        reconstruct(sys, ["gs"], sys.noiseless(images))
    with pytest.raises(ValueError, match="modulated_images"):
        reconstruct(sys, ["modulated"], sys.noiseless(images))
    with pytest.raises(ValueError, match="^measurement: "):
        reconstruct(sys, ["gs"], images, budgets=5)
