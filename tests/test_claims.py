"""Verdicts are computed from summaries: a summary that breaks a claim reads ✘, a missing number reads —."""

import copy

import pytest

from pipeline import claims as C
from studies import REGISTRY


def judge(study, summary):
    """The claims study ``study`` declares, judged on ``summary``."""
    return C.judge(REGISTRY[study].claims, summary)


def _verdicts(study, summary):
    return {r.claim: r.verdict for r in judge(study, summary)}


FGS = {"first_iteration_ratio": {"32": 3.1}, "fgs_1_vs_gs_last": {"32": -0.02}, "last_iteration": 4000}


@pytest.mark.parametrize("ratio, verdict", [(3.1, C.REPRODUCED), (2.3, C.WITHIN), (1.6, C.NOT_REPRODUCED),
                                            (5.0, C.NOT_REPRODUCED)])
def test_fgs_first_iteration_ratio_against_the_paper_three(ratio, verdict):
    s = copy.deepcopy(FGS)
    s["first_iteration_ratio"]["32"] = ratio
    rows = judge("fgs", s)
    assert rows[0].verdict == verdict and rows[0].ours == f"{ratio:g}×"
    assert rows[0].paper == "≈ 3× lower"


def test_fgs_claim_at_fewer_iterations_than_the_paper_is_at_most_within_tolerance():
    s = copy.deepcopy(FGS)
    assert judge("fgs", s)[1].verdict == C.REPRODUCED
    s["last_iteration"] = 1000
    assert judge("fgs", s)[1].verdict == C.WITHIN
    s["fgs_1_vs_gs_last"]["32"] = 0.2
    assert judge("fgs", s)[1].verdict == C.NOT_REPRODUCED


def test_missing_numbers_and_missing_studies_read_not_run():
    rows = judge("fgs", {"last_iteration": 1000})
    assert [r.verdict for r in rows] == [C.NOT_RUN, C.NOT_RUN]
    assert "first_iteration_ratio/32" in rows[0].ours
    assert all(r.verdict == C.NOT_RUN and r.ours == "not run" for r in judge("convergence", None))


def test_closed_loop_linear_loop_that_converges_breaks_the_divergence_claim():
    s = {"last_step": 50, "linear_diverges": True,
         "controllers": {"linear": {"residual_rms_0": 7.0, "residual_rms_12": 9.0, "residual_rms_last": 20.0},
                         "gs": {"residual_rms_12": 0.65, "steps_to_fitting_limit": 9}}}
    v = [r.verdict for r in judge("closed_loop", s)]
    assert v == [C.REPRODUCED, C.REPRODUCED, C.REPRODUCED]
    s["linear_diverges"] = False
    s["controllers"]["gs"]["steps_to_fitting_limit"] = None   # never reached: the summary's null
    v = [r.verdict for r in judge("closed_loop", s)]
    assert v == [C.NOT_RUN, C.REPRODUCED, C.NOT_REPRODUCED]


def test_photon_noise_ordering_by_adjacent_swaps():
    paper = ["linear", "modulated", "gs", "gs_unwrap"]
    assert C.kendall_distance(paper, paper) == 0
    assert C.kendall_distance(["modulated", "linear", "gs", "gs_unwrap"], paper) == 1
    assert C.kendall_distance(["linear", "gs", "gs_unwrap", "modulated"], paper) == 2
    assert C.kendall_distance(["linear", "gs"], paper) == 5
    s = {"flux": {"high_flux": 1e8, "low_flux": 100.0},
         "paper": {"ordering": {"flat": {"high_flux": paper, "low_flux": ["linear", "gs", "modulated", "gs_unwrap"]}}},
         "ordering": {"flat": {"high_flux": ["linear", "gs", "gs_unwrap", "modulated"],
                               "low_flux": ["gs", "linear", "modulated", "gs_unwrap"]}}}
    rows = judge("photon_noise", s)
    assert rows[0].verdict == C.NOT_REPRODUCED and rows[1].verdict == C.WITHIN
    assert rows[0].ours.startswith("linear < gs < gs_unwrap < modulated")


def test_dynamic_range_ratio_and_match_amplitudes():
    s = {"range_ratio_gs25_vs_linear": 3.2, "gs_matches_modulated_up_to": {"25": 1.5, "200": 2.75}}
    v = [r.verdict for r in judge("dynamic_range", s)]
    assert v == [C.REPRODUCED, C.REPRODUCED, C.WITHIN]
    s["range_ratio_gs25_vs_linear"] = 6.0
    assert judge("dynamic_range", s)[0].verdict == C.NOT_REPRODUCED


def test_every_study_has_claims_with_stated_tolerances():
    for study, s in REGISTRY.items():
        assert s.paper, study
        # a study beyond the paper (sensors) has no claim to judge: it shows its numbers, without verdicts
        assert s.claims or s.report is not None, study
        for c in s.claims:
            assert c.study == study and c.claim and c.paper and c.tolerance


@pytest.mark.parametrize("a, b, verdict", [(2.0, 1.0, C.REPRODUCED), (1.5, 1.0, C.WITHIN), (1.0, 1.0, C.NOT_REPRODUCED),
                                           (0.4, 0.0, C.REPRODUCED), (0.0, 0.3, C.NOT_REPRODUCED)])
def test_at_least_twice(a, b, verdict):
    assert C.at_least_twice(a, b, "x") == verdict


def test_two_zeros_are_nothing_measured_not_a_reproduced_claim():
    """``0 >= 2 × 0`` once read ✔ (a smoke replay's Z19 ranges, both 0 on its few amplitudes)."""
    with pytest.raises(C.NothingMeasured, match="x: both 0"):
        C.at_least_twice(0.0, 0.0, "x")
    s = {"low_order_noise": {"photons": 1e3, "gs": {"fraction": 0.0}, "gs_unwrap": {"fraction": 0.0}}}
    row = next(r for r in judge("photon_noise", s) if "low orders" in r.claim)
    assert row.verdict == C.NOT_RUN and row.ours.startswith("nothing measured (low_order_noise: both 0")
    s["low_order_noise"]["gs_unwrap"]["fraction"] = 0.5
    row = next(r for r in judge("photon_noise", s) if "low orders" in r.claim)
    assert row.verdict == C.REPRODUCED
