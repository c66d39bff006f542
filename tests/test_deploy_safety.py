"""hsmc.deploy.SafetyLayer: every trip of issue 17 §2 provoked at a chosen sample, acted on
within that sample (the step that sees the fault returns the safe action), latched until
reset, logged with its reason.  Each test also runs the same input with that one check
disabled and sees no trip for that reason (a later check may still catch the fault): the
check is what acts."""

import json

import numpy as np
import pytest

from hsmc.deploy import RealtimeController
from hsmc.deploy.safety import Reason, SafetyLayer, SafetyLimits
from hsmc.study.config import ConfigError
from hsmc.study.scenario import Scenario

T = 0.001
KD = 15.0  # fig3's controller Kd: the default damping of the safe action


@pytest.fixture(scope="module")
def fig3():
    """Fig. 3's arm (no gravity) starting on its reference, 2 s, and its simulated run."""
    sc = Scenario.from_toml("configs/fig3_alg2.toml").with_overrides(
        {"simulation.duration": 2.0, "events": [], "metrics.windows": {}, "plant.q0": [0.0, 0.0]})
    return sc, sc.run()


BASE = dict(position_lower=-3.0, position_upper=3.0, velocity=5.0, effort=500.0)


def _layer(sc, **kw):
    return SafetyLayer(RealtimeController(sc), SafetyLimits(**{**BASE, **kw}))


def _run(layer, traj, k_fault, fault):
    """Steps 0 .. k_fault - 1 on the simulated run, then the faulty step; (torque, dq used
    for the damping, the layer)."""
    layer.reset(traj.q[0], traj.dq[0])
    for k in range(k_fault):
        layer.step(k * T, traj.q[k], traj.dq[k])
    assert layer.tripped == Reason.NONE
    t, q, dq = fault(k_fault * T, traj.q[k_fault].copy(), traj.dq[k_fault].copy())
    tau = layer.step(t, q, dq).copy()
    return tau, np.where(np.isfinite(dq), dq, traj.dq[k_fault - 1])


def _nan(t, q, dq):
    q[0] = np.nan
    return t, q, dq


def _glitch(t, q, dq):
    q[1] = 40.0
    return t, q, dq


def _position(t, q, dq):
    q[0] = 2.97
    return t, q, dq


def _velocity(t, q, dq):
    dq[1] = 4.95
    return t, q, dq


def _backwards(t, q, dq):
    return t - 2 * T, q, dq


def _early(t, q, dq):
    return t - 0.7 * T, q, dq


def _late(t, q, dq):
    return t + 6 * T, q, dq


def _tracking(t, q, dq):
    q[0] += 0.6
    return t, q, dq


def _huge_velocity(t, q, dq):
    dq[:] = 1e308  # Kd S overflows
    return t, q, dq


def _spin(t, q, dq):
    dq[0] += 60.0  # Kd S jumps by about 900 N m
    return t, q, dq


# fault, its reason, the setting that disables that one check
FAULTS = [
    (_nan, Reason.NONFINITE_INPUT, None),
    (_glitch, Reason.MEASUREMENT_RANGE, dict(range_q=1e9, position_lower=-1e8, position_upper=1e8,
                                             tracking_error=1e9)),
    (_position, Reason.POSITION_LIMIT, dict(position_lower=-10.0, position_upper=10.0, tracking_error=1e9)),
    (_velocity, Reason.VELOCITY_LIMIT, dict(velocity=50.0)),
    (_backwards, Reason.TIME_BACKWARDS, "unguarded"),
    (_early, Reason.TIME_EARLY, "unguarded"),
    (_late, Reason.TIME_LATE, dict(max_period_ratio=100.0)),
    (_tracking, Reason.TRACKING_ERROR, dict(tracking_error=1.0)),
    (_huge_velocity, Reason.NONFINITE_OUTPUT, None),
    (_spin, Reason.TORQUE_LIMIT, dict(effort=1e6)),
    (_spin, Reason.TORQUE_RATE, dict(torque_rate=None)),
]
EXTRA = {Reason.NONFINITE_OUTPUT: dict(velocity=np.inf, range_dq=np.inf),
         Reason.TORQUE_LIMIT: dict(velocity=100.0),  # trips beyond 1.25 x 500 N m
         # the run's own command changes by up to 200 N m per sample in its first 0.3 s
         Reason.TORQUE_RATE: dict(velocity=100.0, effort=1e6, torque_rate=3e5, rate_trip_excess=0.0)}


@pytest.mark.parametrize("fault, reason, off", FAULTS, ids=[r.name.lower() for _, r, _ in FAULTS])
def test_each_fault_trips_within_the_sample_that_sees_it(fig3, fault, reason, off):
    sc, traj = fig3
    kw = EXTRA.get(reason, {})
    layer = _layer(sc, **kw)
    tau, dq = _run(layer, traj, 300, fault)
    assert layer.tripped == reason
    effort = kw.get("effort", BASE["effort"])
    with np.errstate(over="ignore"):
        damp = np.clip(-KD * dq, -effort, effort)
    if kw.get("torque_rate"):  # the safe action moves from the last command within the rate limit
        last = layer.controller.log.arrays()["command"][-2]
        step = kw["torque_rate"] * T
        damp = np.clip(damp, last - step, last + step)
    assert np.allclose(tau, damp), "the safe action (damp: -D dq, within the effort; no gravity here) at that sample"
    code = layer.controller.log.arrays()["code"]
    assert code.size == 301 and code[-1] == reason and np.all(code[:-1] == 0), "tripped at the faulty sample"
    assert len(layer.trips) == 1 and layer.trips[0]["reason"] == reason.name.lower()
    assert reason.name.lower() in layer.trips[0]["message"]
    if off is None:
        return
    if off == "unguarded":  # the timing checks have no setting that disables them alone
        rt = RealtimeController(sc)
        rt.reset(traj.q[0], traj.dq[0])
        for k in range(300):
            rt.step(k * T, traj.q[k], traj.dq[k])
        t, q, dq = fault(300 * T, traj.q[300].copy(), traj.dq[300].copy())
        assert rt.tripped == 0 and not np.allclose(rt.step(t, q, dq), -KD * dq)
        return
    free = _layer(sc, **{**kw, **off})
    tau_free, _ = _run(free, traj, 300, fault)
    assert free.tripped != reason, f"with the check off ({off}) it does not trip for {reason.name}"
    if free.tripped == Reason.NONE:
        assert not np.allclose(tau_free, damp)


def test_a_stale_measurement_trips_after_stale_samples(fig3):
    sc, traj = fig3
    for stale, trips in ((20, True), (0, False)):
        layer = _layer(sc, stale_samples=stale)
        layer.reset(traj.q[0], traj.dq[0])
        for k in range(100):
            layer.step(k * T, traj.q[k], traj.dq[k])
        codes = []
        for k in range(100, 125):  # the sensor froze at sample 99's values
            layer.step(k * T, traj.q[99], traj.dq[99])
            codes.append(int(layer.tripped))
        if trips:
            assert codes.index(Reason.STALE_MEASUREMENT) == 19  # the 20th identical sample after the first
            assert np.allclose(layer.step(125 * T, traj.q[125], traj.dq[125]), -KD * traj.dq[125])
        else:
            assert set(codes) == {0}


def test_the_reference_end_trips(fig3):
    sc, traj = fig3
    layer = _layer(sc)
    layer.reset(traj.q[0], traj.dq[0])
    for k in range(traj.t.size):
        layer.step(k * T, traj.q[k], traj.dq[k])
    assert layer.tripped == Reason.NONE
    tau = layer.step(traj.t.size * T, traj.q[-1], traj.dq[-1])
    assert layer.tripped == Reason.REFERENCE_END and np.allclose(tau, -KD * traj.dq[-1])


def test_torque_and_rate_below_the_trip_level_are_clipped(fig3):
    sc, traj = fig3
    ref = RealtimeController(sc)
    ref.reset(traj.q[0], traj.dq[0])
    free = np.array([ref.step(k * T, traj.q[k], traj.dq[k]).copy() for k in range(400)])
    peak = np.abs(free).max()
    layer = _layer(sc, effort=0.8 * peak, torque_trip_excess=1.0)
    layer.reset(traj.q[0], traj.dq[0])
    got = np.array([layer.step(k * T, traj.q[k], traj.dq[k]).copy() for k in range(400)])
    assert layer.tripped == Reason.NONE and np.abs(got).max() == pytest.approx(0.8 * peak)
    assert layer.controller.counters()["torque_clips"] > 0
    rate = np.abs(np.diff(free, axis=0)).max() / T
    layer = _layer(sc, torque_rate=0.5 * rate, rate_trip_excess=10.0)
    layer.reset(traj.q[0], traj.dq[0])
    got = np.array([layer.step(k * T, traj.q[k], traj.dq[k]).copy() for k in range(400)])
    assert layer.tripped == Reason.NONE and np.abs(np.diff(got, axis=0)).max() / T <= 0.5 * rate * (1 + 1e-9)
    assert layer.controller.counters()["rate_clips"] > 0


def test_a_trip_is_latched_until_reset(fig3):
    sc, traj = fig3
    layer = _layer(sc)
    _run(layer, traj, 300, _nan)
    for k in range(301, 310):  # good measurements again: still the safe action
        assert np.allclose(layer.step(k * T, traj.q[k], traj.dq[k]), -KD * traj.dq[k])
        assert layer.tripped == Reason.NONFINITE_INPUT
    layer.reset(traj.q[0], traj.dq[0])
    assert layer.tripped == Reason.NONE and not layer.trips
    assert np.array_equal(layer.step(0.0, traj.q[0], traj.dq[0]), traj.tau[0])


def test_ramp_takes_the_last_command_to_zero_over_ramp_time(fig3):
    sc, traj = fig3
    layer = _layer(sc, safe_action="ramp", ramp_time=0.1)
    layer.reset(traj.q[0], traj.dq[0])
    for k in range(300):
        last = layer.step(k * T, traj.q[k], traj.dq[k]).copy()
    layer.trip()  # stopped by the caller (Ctrl-C): acts at the next step
    assert layer.tripped == Reason.STOPPED
    got = {k: layer.step(k * T, traj.q[k], traj.dq[k]).copy() for k in range(300, 420)}
    # the trip was latched at t_prev = 0.299 s: the command at t is last * (1 - (t - 0.299) / 0.1)
    assert np.allclose(got[300], last * (1 - 0.001 / 0.1))
    assert np.allclose(got[349], last * 0.5)
    assert np.all(got[399] == 0.0) and np.all(got[419] == 0.0)
    assert layer.trips[0]["reason"] == "stopped" and layer.trips[0]["action"] == "ramp"


@pytest.fixture(scope="module")
def ur5():
    sc = Scenario.from_toml("configs/ur5_payload.toml").with_overrides(
        {"simulation.duration": 1.0, "events": [], "metrics.windows": {}})
    return sc, sc.run()


def test_damping_adds_the_models_gravity_unless_the_robot_compensates_it(ur5):
    sc, traj = ur5
    model = sc.components().controller.model
    D = SafetyLimits().bundle(RealtimeController(sc)).damping
    for compensated in (False, True):
        rt = RealtimeController(sc)
        rt.set_output(gravity_compensated=compensated, theta_robot=[0.5])
        layer = SafetyLayer(rt, SafetyLimits())
        tau, dq = _run(layer, traj, 200, _nan)
        q = traj.q[200].copy()
        q[0] = traj.q[199, 0]  # the non-finite component replaced by the last finite one
        th = rt.log.trajectory().theta_hat[-1]
        if compensated:  # the robot adds its g(q; 0.5 kg): the command is -D dq
            assert np.allclose(rt.command, -D * dq)
            assert np.allclose(tau, -D * dq + model.gravity(q, [0.5]), atol=1e-9)
        else:
            assert np.allclose(tau, -D * dq + model.gravity(q, th), atol=1e-9) and np.array_equal(rt.command, tau)


def test_the_command_excludes_the_gravity_the_robot_adds(ur5):
    sc, traj = ur5
    rt = RealtimeController(sc)
    rt.set_output(gravity_compensated=True, theta_robot=[0.0])
    model = sc.components().controller.model
    rt.reset(traj.q[0], traj.dq[0])
    for k in range(50):
        tau = rt.step(k * T, traj.q[k], traj.dq[k])
        assert np.array_equal(tau, traj.tau[k])
        assert np.allclose(rt.command, tau - model.gravity(traj.q[k], [0.0]), atol=1e-9)


def test_the_watchdog_trips_when_no_step_comes(fig3):
    import time
    sc, traj = fig3
    fired = []
    layer = SafetyLayer(RealtimeController(sc), SafetyLimits(**BASE, watchdog=0.02), on_watchdog=lambda: fired.append(1))
    with layer:
        layer.reset(traj.q[0], traj.dq[0])
        time.sleep(0.1)
        assert not fired, "not before the first step"
        for k in range(5):
            layer.step(k * T, traj.q[k], traj.dq[k])
        deadline = time.monotonic() + 2.0
        while not fired and time.monotonic() < deadline:
            time.sleep(0.005)
        assert fired == [1] and layer.tripped == Reason.WATCHDOG
        tau = layer.step(5 * T, traj.q[5], traj.dq[5])
        assert np.allclose(tau, -KD * traj.dq[5])
    assert layer.trips[0]["reason"] == "watchdog" and "no step for" in layer.trips[0]["message"]


def test_trips_are_logged_with_the_code_per_sample(fig3, tmp_path):
    sc, traj = fig3
    layer = _layer(sc)
    _run(layer, traj, 300, _position)
    for k in range(301, 305):
        layer.step(k * T, traj.q[k], traj.dq[k])
    a = layer.controller.log.arrays()
    assert np.all(a["code"][:300] == 0) and np.all(a["code"][300:] == Reason.POSITION_LIMIT)
    _, side = layer.controller.save(tmp_path / "trip.csv")
    rec = json.loads(side.read_text())
    assert rec["tripped"] == "position_limit" and len(rec["trips"]) == 1
    assert "joint 1 at q = 2.97 rad, beyond its limit 2.95" in rec["trips"][0]["message"]


def test_bad_settings_name_the_field(fig3):
    sc, _ = fig3
    rt = RealtimeController(sc)
    from hsmc.study.config import DeployConfig
    with pytest.raises(ConfigError, match="deploy.position_margin: leaves no room on joint 1"):
        SafetyLimits.from_config(DeployConfig(position_lower=-0.1, position_upper=0.1, position_margin=0.2), rt)
    with pytest.raises(ConfigError, match="deploy.velocity_margin"):
        SafetyLimits.from_config(DeployConfig(velocity=0.05), rt)
    with pytest.raises(Exception, match="safe_action"):
        SafetyLimits(safe_action="hold")
    SafetyLayer(rt)  # the defaults (no limits where the robot has none)
    with pytest.raises(ValueError, match="already has a safety layer"):
        SafetyLayer(rt)
