"""The paper's Section IV claims, as numbers on our reproduction (docs/reproduction.md).

Every run uses the bundled configs (configs/fig*_*.toml), the measured criterion unless
named oracle, 40 s at 1 kHz.  The thresholds are the issue's reading of the paper's
qualitative claims; the measured values are printed in docs/reproduction.md.
"""

import numpy as np
import pytest

from hsmc import iae, rms
from hsmc.paper.experiments import FIGURES, VARIANTS, check_claims, paper_scenario, transient_table, variant_scenario


@pytest.fixture(scope="module")
def runs():
    out = {fig: {run: paper_scenario(fig, run).run() for run in FIGURES[fig]} for fig in FIGURES}
    for fig, name in VARIANTS:
        out[fig][name] = variant_scenario(fig, name).run()
    return out


@pytest.fixture(scope="module")
def alg1_by_theta():
    """Algorithm 1 on theta = (2, 2), (5, 5), (8, 8): i* = 25, 31, 37."""
    sc = paper_scenario("fig1", "alg1")
    return {v: sc.with_overrides({"plant.theta": [v, v]}).run() for v in (2.0, 5.0, 8.0)}


def test_fig1_alg2_transient_below_alg1(runs):
    a1, a2 = runs["fig1"]["alg1"], runs["fig1"]["alg2"]
    assert iae(a2, 0, 8) < iae(a1, 0, 8)


@pytest.mark.parametrize("v, istar", [(2.0, 25), (5.0, 31), (8.0, 37)])
def test_fig1_alg1_ends_on_istar_with_bounded_switching(alg1_by_theta, v, istar):
    tr = alg1_by_theta[v]
    assert tr.candidate[-1] == istar
    assert len(tr.switches) <= istar + 5
    # pre-routed: every switch goes to the next candidate in order
    assert all(sw.target == sw.source + 1 for sw in tr.switches)


def test_fig1_alg1_iae_grows_with_istar(alg1_by_theta):
    vals = [iae(alg1_by_theta[v], 0, 8) for v in (2.0, 5.0, 8.0)]
    assert vals[0] < vals[1] < vals[2]


def test_fig1_alg2_ends_on_istar(runs):
    assert runs["fig1"]["alg2"].candidate[-1] == 37


def test_fig2_ratios(runs):
    r = {k: rms(v, 10, 40) for k, v in runs["fig2"].items()}
    assert r["smc"] >= 100 * r["alg2"]
    assert r["asmc"] >= 3 * r["alg2"]
    assert r["alg2"] <= 2 * r["asmc_gamma100"]


def test_fig2_the_paper_claim_against_gamma_100_is_inverted_and_says_so(runs):
    """The paper: Algorithm 2 beats adaptive SMC with Gamma 100.  Ours: 1.62x worse; the
    machine-readable claim says the paper's claim does not hold while our weaker one does."""
    c = next(c for c in check_claims("fig2", runs["fig2"]) if "Gamma 100" in c.tested)
    d = c.as_dict()
    assert d["paper_claim_holds"] is False and d["holds"] is True
    assert 1.4 < c.value < 1.9 and d["margin"] == pytest.approx(2.0 / c.value)


def test_fig3_between_and_after_jumps(runs):
    a, h = runs["fig3"]["asmc"], runs["fig3"]["alg2"]
    assert rms(a, 16, 30) >= 10 * rms(h, 16, 30)
    assert rms(a, 34, 40) >= 10 * rms(h, 34, 40)
    assert h.candidate[-1] == 25


def test_fig3_plant_really_jumps(runs):
    tr = runs["fig3"]["alg2"]
    np.testing.assert_array_equal(tr.theta[tr.window(11.9, 12.0)][-1], [8, 8])
    np.testing.assert_array_equal(tr.theta[tr.window(12.0, 12.001)][0], [4, 4])
    np.testing.assert_array_equal(tr.theta[-1], [2, 2])


def test_fig3_oracle_identifies_each_plant(runs):
    """The oracle resets to the exact candidate of each plant: 37, then 29 = (4, 4), then 25."""
    tr = runs["fig3"]["alg2_oracle"]
    assert tr.candidate[tr.window(11.0, 12.0)][-1] == 37
    assert tr.candidate[tr.window(29.0, 30.0)][-1] == 29
    assert tr.candidate[-1] == 25


def test_check_claims_agrees(runs):
    """experiments.check_claims (used by `hsmc reproduce`) reports every tested claim as
    holding, and each paper claim as holding except the one it says is inverted."""
    for fig in FIGURES:
        claims = check_claims(fig, runs[fig])
        assert [c.tested for c in claims if not c.holds] == []
        assert [c.paper for c in claims if not c.as_dict()["paper_claim_holds"]] == (
            ["Algorithm 2 tracks better than adaptive SMC with learning gains ten times larger"] if fig == "fig2" else [])
        for c in claims:
            d = c.as_dict()
            assert set(d) >= {"paper_claim", "paper_claim_holds", "tested_claim", "margin", "holds", "credits"}
            assert d["margin"] is None or d["margin"] > 1.0


# ----------------------------------------------------------------------------- mechanisms removed
# Every claim credits a mechanism (Claim.credits); with it removed the claim must fail.

def _without_resets(fig, run="alg2"):
    return paper_scenario(fig, run).with_overrides({"controller.supervisor.dwell": 1.0e6}).run()


def test_fig3_claims_fail_without_resets(runs):
    """Fig. 3's three claims credit the resets: with the supervisor never checking (dwell
    longer than the run) the ratios fall to 1 and the final candidate is the initial 0."""
    nr = runs["fig3"]["alg2_no_resets"]
    claims = check_claims("fig3", {**runs["fig3"], "alg2": nr, "alg2_no_resets": nr})
    assert not any(c.holds for c in claims)
    assert nr.candidate[-1] == 0 and not nr.switches


def test_fig2_claims_fail_without_resets(runs):
    nr = runs["fig2"]["alg2_no_resets"]
    claims = check_claims("fig2", {**runs["fig2"], "alg2": nr, "alg2_no_resets": nr})
    held = {c.tested: c.holds for c in claims}
    assert held["RMS error [10, 40) s: adaptive SMC (Gamma 10) / Algorithm 2 >= 3"] is False
    assert held["RMS error [10, 40) s: Algorithm 2 without resets / Algorithm 2 >= 3"] is False


def test_fig1_final_candidate_claims_fail_without_resets():
    for run in ("alg1", "alg2"):
        assert _without_resets("fig1", run).candidate[-1] == 0


def test_fig1_switch_bound_fails_when_candidates_are_judged_by_the_estimate(runs):
    """The bound i* + 5 on Algorithm 1's switches credits judging each candidate by its own
    law: judged by the adapting estimate it passes i* and wraps around (78 resets)."""
    tr = runs["fig1"]["alg1_judge_estimate"]
    c = next(c for c in check_claims("fig1", {**runs["fig1"], "alg1": tr}) if "switches" in c.tested)
    assert not c.holds and len(tr.switches) > 60


def test_fig1_transient_claims_credit_the_dwell_and_the_resets(runs):
    """Algorithm 2 over Algorithm 1 credits Algorithm 1's one-dwell-per-candidate search: with
    a 1 ms dwell Algorithm 1's IAE [0, 8) falls from 4.21 to 2.81, to within 1.4 % of
    Algorithm 2's 2.77; Algorithm 2 over adaptive SMC credits the resets: without them the
    ratio is exactly 1 (the claim < 1 fails)."""
    r = runs["fig1"]
    assert iae(r["alg1"], 0, 8) > 1.4 * iae(r["alg1_dwell_1ms"], 0, 8)
    assert iae(r["alg1_dwell_1ms"], 0, 8) / iae(r["alg2"], 0, 8) < 1.02
    no = _without_resets("fig1", "alg2")
    c = next(c for c in check_claims("fig1", {**r, "alg2": no}) if "adaptive SMC" in c.tested)
    assert not c.holds and c.value == pytest.approx(1.0, abs=1e-12)
    rows = {row["run"]: row for row in transient_table(r)}
    assert rows["alg2"]["iae_0_8"] < rows["asmc"]["iae_0_8"] < rows["alg1"]["iae_0_8"]


def test_measured_criterion_never_sees_the_plant(runs):
    """The measured runs get no true theta: requires_plant_truth is False end to end."""
    for fig, run in (("fig1", "alg1"), ("fig1", "alg2"), ("fig2", "alg2"), ("fig3", "alg2")):
        comp = paper_scenario(fig, run).components()
        assert comp.controller.requires_plant_truth is False
    assert paper_scenario("fig3", "alg2_oracle").components().controller.requires_plant_truth is True
