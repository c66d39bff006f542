"""Supervisor behaviour beyond the paper's three experiments.

Algorithm 1 must lock on i* for every plant of the family (not only the paper's three),
and on a plant that no candidate fits its search cycles for ever unless bounded by
``max_passes``; Algorithm 2 copes with such plants through adaptation.
"""

import pytest

from hsmc import ConfigError, rms
from hsmc.paper.experiments import paper_scenario


@pytest.mark.parametrize("criterion", ["measured", "oracle"])
@pytest.mark.parametrize("algorithm", ["alg1", "alg2"])
def test_every_positive_candidate_plant_is_identified(criterion, algorithm):
    """theta = (v, v) for each of candidates 22..41 (v = 0.5..10): both algorithms end on
    its index, Algorithm 1 with at most i* + 5 resets."""
    base = paper_scenario("fig1", "alg1").with_overrides({
        "controller.criterion.kind": criterion, "controller.supervisor.algorithm": algorithm,
        "controller.supervisor.judge": "candidate" if algorithm == "alg1" else "estimate",
        "simulation.duration": 16.0})
    wrong = []
    for i in range(22, 42):
        v = -10 + 0.5 * (i - 1)
        tr = base.with_overrides({"plant.theta": [v, v]}).run()
        if tr.candidate[-1] != i or (algorithm == "alg1" and len(tr.switches) > i + 5):
            wrong.append((v, int(tr.candidate[-1]), len(tr.switches)))
    assert wrong == []


def test_prerouted_cycles_on_a_plant_no_candidate_fits_unless_bounded():
    """(9.1, 1.3) is far from every (v, v): unbounded Algorithm 1 keeps resetting
    (measured here: 387 resets, RMS 0.16 rad over [10, 40)); max_passes = 1 stops after
    41 resets and lets adaptation track (2.6e-4 rad)."""
    sc = paper_scenario("fig1", "alg1").with_overrides({"plant.theta": [9.1, 1.3]})
    free = sc.run()
    bounded = sc.with_overrides({"controller.supervisor.max_passes": 1}).run()
    assert len(free.switches) > 200 and rms(free, 10, 40) > 0.1
    assert len(bounded.switches) == 41 and rms(bounded, 10, 40) < 1e-3
    alg2 = sc.with_overrides({"controller.supervisor.algorithm": "alg2",
                              "controller.supervisor.judge": "estimate"}).run()
    assert rms(alg2, 10, 40) < 1e-2


def test_max_passes_is_for_algorithm_1_only():
    with pytest.raises(ConfigError) as info:
        paper_scenario("fig1", "alg2").with_overrides({"controller.supervisor.max_passes": 1})
    assert info.value.field == "controller.supervisor.max_passes"
