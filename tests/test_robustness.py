"""The measured criterion's robustness (paper.robustness, docs/reproduction.md): short
versions of the settings grid and of the 20-seed noise study, the second-order monitor
filters, and one test per mechanism of the noise-tuned configs showing the targets fail
without it.  The full studies: ``hsmc reproduce --sensitivity --noise`` (make demo)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.control.controllers import Observation
from hsmc.paper import robustness as R
from hsmc.study.metrics import rms

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "hsmc" / "configs"
NOISY = {"simulation.noise.q": 3e-3, "simulation.noise.dq": 5e-2}


def _sc(name, over=None):
    sc = hsmc.Scenario.from_toml(CONFIGS / f"{name}.toml")
    return sc.with_overrides(over) if over else sc


@pytest.fixture(scope="module")
def asmc_noisy():
    return {seed: _sc("fig3_asmc", {**NOISY, "simulation.noise.seed": seed}).run() for seed in (0, 1)}


# ---- the second-order filters ----


@pytest.mark.parametrize("order", [1, 2])
def test_monitor_is_exact_for_the_true_plant(order):
    """Closed loop on the noise-free 2-link arm: the monitor's least-squares fit R^-1 b is
    the plant's theta (the filters' identity tau_f = Yf theta + yf0 holds), for either
    filter order; a wrong second stage (e.g. W1 instead of W1_f in a (W1_f - W1_ff))
    would not give it."""
    robot = hsmc.TwoLinkPlanar()
    theta = np.array([8.0, 8.0])
    base = hsmc.AdaptiveSMC(robot, lam=2.0, kd=15.0, k=15.0, phi=0.7, gamma=0.0)
    fam = hsmc.CandidateFamily.diagonal(-10.0, 10.0, 0.5, 2, 2, k=15.0, phi=0.7)
    crit = hsmc.MeasuredCriterion((-10.0, -10.0), (10.0, 10.0), filter_bandwidth=20.0, forgetting=0.0,
                                  filter_order=order)
    ctrl = hsmc.HybridSMC(base, fam, hsmc.Instantaneous(dwell=1e6), crit)
    T = 1e-3
    ref = hsmc.Sinusoid((0.8, 0.6), (2.0, 3.1), (0.0, 0.7), (0.0, 0.0))
    q, dq = np.array([0.3, -0.2]), np.zeros(2)
    X = ctrl.init(q, dq, T)
    for k in range(3000):
        t = k * T
        qd, dqd, ddqd = (np.atleast_2d(a)[0] for a in ref.sample(np.array([t])))
        out, X = ctrl.step(X, Observation(k, t, q, dq, qd, dqd, ddqd, theta), T)
        for _ in range(10):  # the plant: RK4 at T / 10 under the held torque
            h = T / 10
            f = lambda x, v: (v, robot.forward_dynamics(x, v, out.tau, theta))  # noqa: E731
            k1 = f(q, dq)
            k2 = f(q + h / 2 * k1[0], dq + h / 2 * k1[1])
            k3 = f(q + h / 2 * k2[0], dq + h / 2 * k2[1])
            k4 = f(q + h * k3[0], dq + h * k3[1])
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            dq = dq + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    est = np.linalg.solve(X.rmat, X.bvec)
    np.testing.assert_allclose(est, theta, rtol=2e-3)


def test_filter_order_is_validated():
    with pytest.raises(ValueError, match="filter_order"):
        hsmc.MeasuredCriterion((0.0,), (1.0,), filter_order=3)
    with pytest.raises(hsmc.ConfigError, match="filter_order"):
        _sc("fig3_alg2_robust", {"controller.criterion.filter_order": 0})


def test_order_one_is_the_paper_monitor_to_the_bit():
    """filter_order = 1 (the default) leaves the paper's runs unchanged."""
    a = _sc("fig3_alg2").run()
    b = _sc("fig3_alg2", {"controller.criterion.filter_order": 1}).run()
    assert np.array_equal(a.table(), b.table())
    c = _sc("fig3_alg2", {"controller.criterion.filter_order": 2}).run()
    assert not np.array_equal(a.table(), c.table())


# ---- the noise study, short ----


def test_noise_study_short():
    """3 seeds per level (the documented study uses 20): Algorithm 2 with the measured
    criterion at least as good as adaptive SMC on every claim window, mean and worst seed,
    no more chattering (within 5 %), at most 10 resets per 40 s run."""
    study = R.noise_study(seeds=3)
    failed = [c for c in study["claims"] if not c["holds"]]
    assert not failed, failed
    assert len(study["rows"]) == 2 * 2 * 3
    assert study["holds"]


def test_noise_study_rejects_bad_seeds():
    with pytest.raises(ValueError, match="seeds"):
        R.noise_study(seeds=0)


def _noisy(over, seed=0):
    return _sc("fig3_alg2_robust", {**NOISY, "simulation.noise.seed": seed, **over}).run()


def test_without_second_order_filters_noise_wins(asmc_noisy):
    """The mechanism credited for the noise targets: with first-order filters the noise in
    q̇ enters the regressor with gain a and biases the least-squares fit toward 0."""
    for seed in (0, 1):
        good, bad = _noisy({}, seed), _noisy({"controller.criterion.filter_order": 1}, seed)
        a = asmc_noisy[seed]
        assert rms(a, 16, 30) / rms(good, 16, 30) >= 2.0 and len(good.switches) <= 10
        assert rms(a, 34, 40) / rms(bad, 34, 40) < 1.0 or len(bad.switches) > 10


def test_without_the_excitation_gate_noise_switches():
    """min_excitation = 0: decisions on noise while the arm rests (more than 10 resets)."""
    assert len(_noisy({}).switches) <= 10
    assert len(_noisy({"controller.supervisor.min_excitation": 0.0}).switches) > 10


def test_without_the_wide_dead_zone_noise_rechecks():
    """dead_zone = 0.02 (below the noise of S): the paper's inequality fires on noise."""
    rs = [len(_noisy({"controller.supervisor.dead_zone": 0.02}, seed).switches) for seed in (0, 1)]
    assert max(rs) > 10


def test_second_jump_waits_for_excitation():
    """The noise-tuned monitor re-identifies the second jump at the next edge of the square
    wave: a jump at an edge (32 s) is found within 0.1 s, one mid-plateau (30 s) not within
    0.5 s: what limits it is the excitation, not the monitor's memory."""
    def settle(t_jump):
        d = _sc("fig3_alg2_robust").to_dict()
        d["events"][1]["time"] = t_jump
        tr = hsmc.Scenario.from_dict(d, base_dir=CONFIGS).run()
        on = (tr.t >= t_jump) & (tr.candidate == 25)
        return tr.t[on][0] - t_jump
    assert settle(32.0) <= 0.1
    assert settle(30.0) > 0.5


# ---- the settings grid, short ----


SMALL = {"controller.criterion.forgetting": (0.5, 5.0), "controller.criterion.filter_bandwidth": (10.0, 50.0),
         "controller.criterion.regularization": (1e-4, 1.0), "controller.supervisor.dwell": (0.01, 0.1),
         "simulation.control_period": (0.001,)}


def test_sensitivity_corners_hold():
    """16 corners of the grid on fig3_alg2_reeval: every Fig. 3 claim holds (the full
    540-point grid: hsmc reproduce --sensitivity, docs/reproduction.md)."""
    g = R.sensitivity("fig3_alg2_reeval", axes=SMALL)
    assert g["summary"]["points"] == 16
    assert g["holds"], g["summary"]["failing"]
    assert all(c["hold"] == 16 for c in g["claims"])
    assert min(r["margin_between_jumps"] for r in g["rows"]) > 1.0


def test_change_detection_holds_the_slow_memory_corner():
    """The corner where the grid failed without change detection (forgetting 0.2 /s, a
    5 rad/s filter, 30 ms dwell): with it (the config's detect_forgetting = 20 /s) the
    [34, 40) ratio clears 10 with room; without it the ratio falls below 10 and the row
    says the claim fails there."""
    axes = {"controller.criterion.forgetting": (0.2,), "controller.criterion.filter_bandwidth": (5.0,),
            "controller.supervisor.dwell": (0.03,)}
    on = R.sensitivity("fig3_alg2_reeval", axes=axes)
    assert on["holds"] and on["rows"][0]["margin_after_second_jump"] > 3.0
    off = R.sensitivity("fig3_alg2_reeval", axes={**axes, "controller.supervisor.detect_forgetting": (0.0,)})
    (row,) = off["rows"]
    assert row["margin_after_second_jump"] < 1.0 and not row["holds"] and not off["holds"]
    assert off["summary"]["failing"] == [{"forgetting": 0.2, "filter_bandwidth": 5.0, "dwell": 0.03,
                                          "detect_forgetting": 0.0}]


def test_change_detection_makes_reidentification_independent_of_the_memory():
    """With a 1 s memory the second jump (mid-plateau) is on 25 within 0.5 s with change
    detection, and only at the next edge of the reference (> 1.5 s) without it."""
    def settle(over):
        tr = _sc("fig3_alg2_reeval", {"controller.criterion.forgetting": 1.0, **over}).run()
        on = (tr.t >= 30.0) & (tr.candidate == 25)
        return tr.t[on][0] - 30.0
    assert settle({}) <= 0.5
    assert settle({"controller.supervisor.detect_forgetting": 0.0}) > 1.5


def test_change_detection_settings_are_validated():
    with pytest.raises(hsmc.ConfigError, match="detect_ratio"):
        _sc("fig3_alg2_reeval", {"controller.supervisor.detect_ratio": 0.0})
    with pytest.raises(hsmc.ConfigError, match="detect_forgetting"):
        _sc("fig3_alg2_reeval", {"controller.supervisor.detect_forgetting": -1.0})


def test_sensitivity_files(tmp_path):
    g = R.sensitivity("fig3_alg2_reeval", axes={"controller.criterion.forgetting": (1.0, 5.0),
                                                "controller.supervisor.dwell": (0.03,)})
    written = R.write_sensitivity(g, tmp_path)
    assert {p.name for p in written} == {"sensitivity_fig3_alg2_reeval.json", "sensitivity_fig3_alg2_reeval.csv",
                                         "sensitivity_fig3_alg2_reeval_between_jumps.png",
                                         "sensitivity_fig3_alg2_reeval_after_second_jump.png",
                                         "sensitivity_fig3_alg2_reeval_final.png"}
    lines = (tmp_path / "sensitivity_fig3_alg2_reeval.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("forgetting,dwell,ratio_between_jumps")


def test_report_shows_the_studies(tmp_path):
    """hsmc report on a reproduce folder with --sensitivity/--noise outputs: their claims as
    tables (with the hold counts) and their figures, the big JSON not dumped as text."""
    from hsmc.report import write_report

    g = R.sensitivity("fig3_alg2_reeval", axes={"controller.criterion.forgetting": (0.2, 5.0),
                                                "controller.criterion.filter_bandwidth": (5.0,),
                                                "controller.supervisor.dwell": (0.03,),
                                                "controller.supervisor.detect_forgetting": (0.0,)})
    R.write_sensitivity(g, tmp_path)
    R.write_noise(R.noise_study(seeds=1, figures=("fig3",)), tmp_path)
    (tmp_path / "claims.json").write_text("[]")
    text = Path(write_report(tmp_path)).read_text()
    assert 'sensitivity:fig3_alg2_reeval' in text and '"noise"' in text
    assert "1 of 2" in text  # without change detection the [34, 40) claim fails at forgetting 0.2, 5 rad/s
    assert text.count('data-source="sensitivity_fig3_alg2_reeval_') == 3
    assert 'data-source="noise.png"' in text
    assert "<summary>sensitivity_fig3_alg2_reeval.json</summary>" not in text
