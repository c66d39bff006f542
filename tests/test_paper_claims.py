"""The paper's Section IV claims, as numbers on our reproduction (docs/reproduction.md).

Every run uses the bundled configs (configs/fig*_*.toml), the measured criterion unless
named oracle, 40 s at 1 kHz.  The thresholds are the issue's reading of the paper's
qualitative claims; the measured values are printed in docs/reproduction.md.
"""

import numpy as np
import pytest

from hsmc import iae, rms
from hsmc.paper.experiments import FIGURES, check_claims, paper_scenario


@pytest.fixture(scope="module")
def runs():
    return {fig: {run: paper_scenario(fig, run).run() for run in FIGURES[fig]} for fig in FIGURES}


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
    """experiments.check_claims (used by `hsmc reproduce`) reports every claim as holding."""
    for fig in FIGURES:
        failing = [c.text for c in check_claims(fig, runs[fig]) if not c.holds]
        assert failing == []


def test_measured_criterion_never_sees_the_plant(runs):
    """The measured runs get no true theta: requires_plant_truth is False end to end."""
    for fig, run in (("fig1", "alg1"), ("fig1", "alg2"), ("fig2", "alg2"), ("fig3", "alg2")):
        comp = paper_scenario(fig, run).components()
        assert comp.controller.requires_plant_truth is False
    assert paper_scenario("fig3", "alg2_oracle").components().controller.requires_plant_truth is True
