"""Algorithm 2's re-evaluation on the measured criterion (``Instantaneous(reevaluate=True)``).

The measured criterion alone barely decides after a jump (the resetting inequality is
checked only while max|S| > dead_zone); the re-evaluation switches by hysteresis on the
monitoring signal, gated by the excitation of the switch (control/_laws:hysteresis_target).
Short versions of the targets (Fig. 3 with its jumps brought forward, the UR5 and the
Panda picking up and dropping a payload), then one test per mechanism showing that the
claim fails without it.  Every run is on the compiled path unless said otherwise.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import hsmc

CONFIGS = Path(hsmc.__file__).parent / "configs"

#: the settings measured for the option: the defaults of Instantaneous, forgetting 5/s
REEVAL = dict(reevaluate=True)
MEMORY = dict(forgetting=5.0)
#: Fig. 3 with the same phases, shorter: (8, 8) -> (4, 4) at a reference step (as at 12 s),
#: -> (2, 2) two seconds after one (as at 30 s); windows from 2 s after each jump
FIG3_SHORT = {"simulation.duration": 16.0,
              "events": [{"time": 4.0, "theta": [4.0, 4.0]}, {"time": 10.0, "theta": [2.0, 2.0]}],
              "metrics.windows": {"between": [6.0, 10.0], "after": [12.0, 16.0]}}
#: the payload runs, shorter: 0 -> 3 kg at 2 s -> 1 kg at 5 s; windows after 1 s
PAYLOAD_SHORT = {"simulation.duration": 9.0,
                 "events": [{"time": 2.0, "theta": [3.0]}, {"time": 5.0, "theta": [1.0]}],
                 "metrics.windows": {"after_pickup": [3.0, 5.0], "after_drop": [6.0, 9.0]}}
NOISE = {"simulation.noise": {"q": 1e-4, "dq": 1e-3, "seed": 0}}


def _scenario(name, overrides):
    return hsmc.Scenario.from_toml(CONFIGS / f"{name}.toml").with_overrides(overrides)


def _with(sc, sup=None, crit=None):
    c = sc.components().controller
    kw = {}
    if sup:
        kw["supervisor"] = dataclasses.replace(c.supervisor, **sup)
    if crit:
        kw["criterion"] = dataclasses.replace(c.criterion, **crit)
    return sc.with_components(controller=dataclasses.replace(c, **kw)) if kw else sc


def _run(sc, sup=None, crit=None):
    """(trajectory, RMS error per metrics window)."""
    sc = _with(sc, sup, crit)
    tr = sc.run()
    assert tr.path == "fast"
    return tr, {k: v["rms_error"] for k, v in sc.metrics(tr)["windows"].items()}


def _asmc(sc):
    d = sc.to_dict()
    for key in ("adapt", "candidates", "supervisor", "criterion"):
        d["controller"].pop(key, None)
    d["controller"]["kind"] = "adaptive_smc"
    return hsmc.Scenario.from_dict(d)


def _settle(tr, t0, t1, target, tol=0):
    """Seconds after t0 from which |candidate - target| <= tol up to t1 (inf if not at t1)."""
    rows = (tr.t >= t0 - 1e-9) & (tr.t < t1 - 1e-9)
    ok = np.abs(tr.candidate[rows] - target) <= tol
    if not ok[-1]:
        return np.inf
    bad = np.nonzero(~ok)[0]
    return 0.0 if bad.size == 0 else float(tr.t[rows][bad[-1] + 1] - t0)


def _changes(tr):
    return [s for s in tr.switches if s.source != s.target]


@pytest.fixture(scope="module")
def fig3_baselines():
    _, oracle = _run(_scenario("fig3_alg2_oracle", FIG3_SHORT))
    _, asmc = _run(_scenario("fig3_asmc", FIG3_SHORT))
    return oracle, asmc


# ---- the targets, short versions ----


def test_fig3_reidentifies_each_jump_within_half_a_second(fig3_baselines):
    """Between the jumps on 29 = (4, 4), after the second on 25 = (2, 2), each within 0.5 s
    (measured: 0.03 s and 0.16 s); RMS error within 2x the oracle's (1.4x, 1.3x) and at
    least 10x below adaptive SMC's (84x, 155x) in both windows."""
    oracle, asmc = fig3_baselines
    tr, w = _run(_scenario("fig3_alg2", FIG3_SHORT), REEVAL, MEMORY)
    assert _settle(tr, 4.0, 10.0, 29) <= 0.5
    assert _settle(tr, 10.0, 16.0, 25) <= 0.5
    for name in ("between", "after"):
        assert w[name] <= 2.0 * oracle[name], name
        assert asmc[name] >= 10.0 * w[name], name


def test_fig3_paper_trigger_alone_misses(fig3_baselines):
    """The option off (the paper's Algorithm 2 on the measured criterion): stuck on 30
    between the jumps, 25 only after the next reference step (2.1 s); 6x the oracle's RMS."""
    oracle, _ = fig3_baselines
    tr, w = _run(_scenario("fig3_alg2", FIG3_SHORT))
    assert tr.candidate[tr.t < 10.0][-1] == 30
    assert _settle(tr, 10.0, 16.0, 25) > 1.5
    assert w["between"] > 4.0 * oracle["between"]


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_payload_within_one_candidate_in_half_a_second_and_4x_below_asmc(robot):
    """Within one candidate of the true payload (3 kg = 13, 1 kg = 5) within 0.5 s of each
    jump (measured: UR5 0.13, 0.13 s; Panda 0.15, 0.13 s) and on it at the end; RMS error
    at least 4x below adaptive SMC's in both windows (measured with the apparent-inertia
    gains: UR5 14.5x, 15.7x; Panda 4.9x, 6.9x -- with the former M_jj scaling the baseline's
    coupled joints had higher gains and the ratios were 250x/246x and 15x/34x).
    The option off (the paper's criterion) does not settle within one candidate of either
    payload within 0.5 s and is worse than adaptive SMC after the pick-up."""
    pytest.importorskip("pinocchio")
    pytest.importorskip("example_robot_data")
    sc = _scenario(f"{robot}_payload_paper", PAYLOAD_SHORT)
    _, asmc = _run(_asmc(sc))
    tr, w = _run(sc, REEVAL, MEMORY)
    assert _settle(tr, 2.0, 5.0, 13, tol=1) <= 0.5
    assert _settle(tr, 5.0, 9.0, 5, tol=1) <= 0.5
    assert tr.candidate[-1] == 5
    for name in ("after_pickup", "after_drop"):
        assert asmc[name] >= 4.0 * w[name], name
    off, w_off = _run(sc)
    assert _settle(off, 2.0, 5.0, 13, tol=1) > 0.5 and _settle(off, 5.0, 9.0, 5, tol=1) > 0.5
    assert w_off["after_pickup"] > asmc["after_pickup"]


# ---- one test per mechanism ----


def test_option_off_is_bit_identical_whatever_its_settings():
    """reevaluate=False ignores the other settings: the paper's Algorithm 2, to the bit."""
    sc = _scenario("fig3_alg2", FIG3_SHORT)
    a, _ = _run(sc)
    b, _ = _run(sc, dict(reevaluate=False, hysteresis=0.9, hysteresis_floor=3.0, min_excitation=7.0,
                         switch_discount=0.5, detect_forgetting=20.0, detect_ratio=0.5))
    assert np.array_equal(a.table(), b.table())
    assert [(s.t, s.source, s.target) for s in a.switches] == [(s.t, s.source, s.target) for s in b.switches]


def test_oracle_criterion_ignores_the_option():
    sc = _scenario("fig3_alg2_oracle", FIG3_SHORT)
    a, _ = _run(sc)
    b, _ = _run(sc, REEVAL)
    assert np.array_equal(a.table(), b.table())


def test_switch_discount_matters(fig3_baselines):
    """Without the discount (switch_discount = 1) the old plant's data, forgotten at
    e^{-rho t} only, hold the second jump back: 1.1 s to reach 25 and 4.3x the oracle's
    RMS error after it (0.16 s and 1.3x with 0.1)."""
    oracle, _ = fig3_baselines
    tr, w = _run(_scenario("fig3_alg2", FIG3_SHORT), {**REEVAL, "switch_discount": 1.0}, MEMORY)
    assert _settle(tr, 10.0, 16.0, 25) > 0.5
    assert w["after"] > 2.0 * oracle["after"]


def test_memory_bounds_reidentification():
    """With the paper's memory 1/rho = 1 s, the data after the second jump (weak excitation
    until the next reference step) never outweigh the old plant's: the new data's share of
    the information along theta_25 - theta_29 stays below 7 % until then (docs/method.md),
    so 25 comes only after the step (2.0 s); with rho = 5/s, in 0.16 s."""
    sc = _scenario("fig3_alg2", FIG3_SHORT)
    slow, _ = _run(sc, REEVAL, dict(forgetting=1.0))
    fast, _ = _run(sc, REEVAL, MEMORY)
    assert _settle(slow, 10.0, 16.0, 25) > 1.5
    assert _settle(fast, 10.0, 16.0, 25) <= 0.5
    assert all(s.t >= 12.0 for s in _changes(slow) if s.t > 10.0)


def test_hysteresis_prevents_chattering_between_neighbours():
    """A plant half-way between candidates 37 and 38, with measurement noise: h = 0 chatters
    (16 changes in the first second), h = 0.2 does not (at most 3)."""
    sc = _scenario("fig3_alg2", {"events": [], "simulation.duration": 1.5, "plant.theta": [8.25, 8.25],
                                 "metrics.windows": {}, **NOISE})
    gate = dict(min_excitation=1.0)
    chatter, _ = _run(sc, {**REEVAL, **gate, "hysteresis": 0.0}, MEMORY)
    calm, _ = _run(sc, {**REEVAL, **gate}, MEMORY)
    assert len(_changes(chatter)) >= 10
    assert len(_changes(calm)) <= 3
    assert set(calm.candidate[calm.t >= 0.5].tolist()) <= {37, 38}


def test_excitation_gate_under_noise(fig3_baselines):
    """With measurement noise (q 1e-4 rad, q̇ 1e-3 rad/s) the data at rest are noise: without
    the gate the supervisor walks down the family while the arm rests (switches away from
    37 before the first jump); with min_excitation = 1 (RMS torque per unit parameter along
    the switch) it keeps the targets."""
    oracle, asmc = fig3_baselines
    sc = _scenario("fig3_alg2", {**FIG3_SHORT, **NOISE})
    ungated, _ = _run(sc, REEVAL, MEMORY)
    assert any(s.target != 37 for s in _changes(ungated) if 1.0 < s.t < 4.0)
    tr, w = _run(sc, {**REEVAL, "min_excitation": 1.0}, MEMORY)
    assert set(tr.candidate[(tr.t > 0.5) & (tr.t < 4.0)].tolist()) == {37}
    assert _settle(tr, 4.0, 10.0, 29) <= 0.5
    assert _settle(tr, 10.0, 16.0, 25) <= 0.5
    for name in ("between", "after"):
        assert w[name] <= 2.0 * oracle[name], name
        assert asmc[name] >= 10.0 * w[name], name


# ---- contracts ----


def test_reevaluation_switches_never_increase_the_criterion():
    """A re-evaluation switch (vdot = NaN in its record) goes to another candidate that
    scores strictly lower than the model in the loop (Algorithm 2's non-increasing sequence)."""
    tr, _ = _run(_scenario("fig3_alg2", FIG3_SHORT), REEVAL, MEMORY)
    hyst = [s for s in tr.switches if np.isnan(s.vdot)]
    assert len(hyst) >= 3
    for s in hyst:
        assert s.target != s.source and np.isnan(s.v)
        assert s.score_to < s.score_from


def test_fast_equals_general_with_the_option():
    sc = _with(_scenario("fig3_alg2", {"simulation.duration": 5.0, "events": [{"time": 4.0, "theta": [4.0, 4.0]}],
                                       "metrics.windows": {}, **NOISE}),
               {**REEVAL, "min_excitation": 1.0}, MEMORY)
    fast, general = sc.run(path="fast"), sc.run(path="general")
    assert (fast.path, general.path) == ("fast", "general")
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    assert [(s.t, s.source, s.target) for s in fast.switches] == [(s.t, s.source, s.target) for s in general.switches]
    assert any(np.isnan(s.vdot) for s in fast.switches)
    for a, b in zip(fast.switches, general.switches):
        np.testing.assert_allclose([a.vdot, a.v, a.score_from, a.score_to], [b.vdot, b.v, b.score_from, b.score_to],
                                   rtol=1e-9, equal_nan=True)


@pytest.mark.parametrize("kw", [dict(reevaluate=1), dict(hysteresis=1.0), dict(hysteresis=-0.1),
                                dict(hysteresis_floor=-1.0), dict(min_excitation=float("nan")),
                                dict(switch_discount=0.0), dict(switch_discount=1.5), dict(hysteresis=True),
                                dict(detect_forgetting=-1.0), dict(detect_forgetting=float("inf")),
                                dict(detect_ratio=0.0)])
def test_settings_are_validated(kw):
    with pytest.raises(ValueError):
        hsmc.Instantaneous(**kw)
