"""Real-arm non-idealities (sim.nonideal, sim._nonideal): each acts, by how much, on both paths.

Every test here runs the paper's two-link arm (the loop compiled for it is warm in CI); the
UR5 and the Panda presets are checked on their own kernels and in test_nonideal_arms (slow).
"""


import numpy as np
import pytest

from hsmc import (Actuator, CommandTiming, ConfigError, ControlOutput, Friction, NonIdealities, Sensors, Sinusoid,
                  Timing, TwoLinkPlanar, simulate)
from hsmc.paper.experiments import paper_scenario

SHORT = {"simulation.duration": 3.0, "events": []}


def _fig3(**tables):
    """Fig. 3's hybrid controller for 3 s (no payload change), with the given plant tables."""
    over = dict(SHORT)
    over.update({f"plant.{k}": v for k, v in tables.items()})
    return paper_scenario("fig3", "alg2").with_overrides(over)


def test_every_stage_at_its_neutral_setting_is_the_ideal_run_to_the_bit():
    """The stages run (Stage.on) but act as identities: the same trajectory, bit for bit."""
    ideal = _fig3().run()
    neutral = _fig3(sensors={}, timing={}, actuator={}).run()
    cols = ideal.table().shape[1]
    assert neutral.table().shape[1] == cols + 3 * 2  # tau_applied, q_meas, dq_meas per joint
    np.testing.assert_array_equal(ideal.table(), neutral.table()[:, :cols])
    np.testing.assert_array_equal(neutral.extras["tau_applied"], ideal.tau)


def test_friction_kernel_is_the_documented_model():
    v = np.array([-0.3, -0.01, 0.0, 0.02, 0.5])
    f = Friction(viscous=2.0, coulomb=1.5, epsilon=0.05, stribeck=0.5, stribeck_velocity=0.1)
    expect = 2.0 * v + 1.5 * np.tanh(v / 0.05) + 0.5 * np.tanh(v / 0.05) * np.exp(-(v / 0.1) ** 2)
    np.testing.assert_allclose(f.torque(v), expect, rtol=1e-14, atol=1e-15)
    gaz = Friction.preset("panda_gaz2019", 7)
    phi1, phi2, phi3 = (np.array(x) for x in gaz.sigmoid)
    v7 = np.linspace(-1, 1, 7)
    expect = phi1 / (1 + np.exp(-phi2 * (v7 + phi3))) - phi1 / (1 + np.exp(-phi2 * phi3))
    np.testing.assert_allclose(gaz.torque(v7), expect, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(gaz.torque(np.zeros(7)), np.zeros(7))  # zero at rest
    ur = Friction.preset("ur_residual", 6)
    np.testing.assert_allclose(ur.torque(np.full(6, 10.0)), 0.2 * np.array([21.3, 20.2, 10.4, 3.6, 2.5, 3.0]) * 10
                               + 0.2 * np.array([12.5, 13.3, 5.0, 2.0, 2.7, 2.3]), rtol=1e-12)


class _Zero:
    """An open-loop controller: no torque at all (the arm coasts)."""

    requires_plant_truth = False

    def init(self, q0, dq0, period):
        return None

    def step(self, state, obs, period):
        n = obs.q.shape[0]
        return ControlOutput(np.zeros(n), np.zeros(2), 0, np.zeros(n), np.zeros(n)), state


def test_friction_dissipates_the_energy_it_should():
    """The coasting paper arm (no gravity): dE/dt = -q̇ᵀ tau_f(q̇) with E = q̇ᵀ M q̇ / 2;
    without friction in the dynamics E stays constant and this fails."""
    arm, theta = TwoLinkPlanar(), np.array([8.0, 8.0])
    fr = Friction(viscous=[0.8, 0.3], coulomb=[0.4, 0.2], epsilon=0.1)
    tm = Timing(1.0, 5e-4, 5e-4)
    tr = simulate(arm, theta, [0.0, 0.5], [2.0, -1.5], Sinusoid(0.0, 1.0), _Zero(), tm,
                  nonideal=NonIdealities(friction=fr))
    energy = np.array([0.5 * v @ arm.mass_matrix(q, theta) @ v for q, v in zip(tr.q, tr.dq)])
    power = np.einsum("ij,ij->i", tr.dq, tr.extras["tau_friction"])
    np.testing.assert_allclose(tr.extras["tau_friction"], np.array([fr.torque(v) for v in tr.dq]), rtol=1e-12)
    lost = energy[0] - energy[-1]
    dissipated = np.trapezoid(power, tr.t)
    assert lost > 0.05 * energy[0]  # the friction acts: 7 % of the energy is gone in 1 s
    assert abs(lost - dissipated) < 2e-3 * lost


def test_saturation_and_rate_limit_bound_the_applied_torque():
    tr = _fig3(actuator={"torque_limit": [40.0, 15.0], "rate_limit": 5000.0}).run()
    ap, T = tr.extras["tau_applied"], tr.period
    assert np.max(np.abs(tr.tau[:, 0])) > 60 and np.max(np.abs(tr.tau[:, 1])) > 20  # the controller asks for more
    np.testing.assert_array_less(np.abs(ap) - [40.0, 15.0], 1e-12)
    assert np.isclose(np.max(np.abs(ap[:, 0])), 40.0) and np.isclose(np.max(np.abs(ap[:, 1])), 15.0)
    steps = np.abs(np.diff(ap, axis=0))
    assert np.max(steps) <= 5000.0 * T + 1e-9  # 5 N m per 1 ms period
    assert np.max(np.abs(np.diff(tr.tau, axis=0))) > 5.0 * 5000.0 * T  # the command jumps more


def test_rate_limit_does_not_wind_up_beyond_the_torque_limit():
    """Limit 1 N m, rate 1 N m per period, a command from +5 to -5: the applied torque leaves
    +1 at once (two periods to -1), not after the rate limiter has unwound from +5."""
    from hsmc.sim import _nonideal as NI
    ni = NonIdealities(actuator=Actuator(torque_limit=1.0, rate_limit=1.0))
    st, c = ni.bundle(1, 1.0, 1.0), ni.new_carry(1)
    feed = next(ni.feed_segments(8, 1, 8))[1]
    applied = []
    for k, cmd in enumerate([5.0, 5.0, 5.0, -5.0, -5.0, -5.0]):
        NI.command(st, c, feed, np.array([cmd]), k, k)
        applied.append(c.u[0])
    assert applied == [1.0, 1.0, 1.0, 0.0, -1.0, -1.0]


def test_lag_is_a_first_order_actuator_with_its_time_constant():
    """The logged applied torque is the exact discretisation of x' = (u - x)/T_a of the command:
    its step response reaches 1 - 1/e of a step after T_a."""
    ta = 0.004
    tr = _fig3(actuator={"lag_ms": ta * 1000}).run()
    u, ap, h = tr.tau, tr.extras["tau_applied"], tr.period  # one integration step per period here
    alpha = np.exp(-h / ta)
    x, expect = u[0].copy(), np.empty_like(u)
    for k in range(u.shape[0]):
        expect[k] = u[k] + (x - u[k]) * (1 - alpha) * ta / h
        x = u[k] + (x - u[k]) * alpha
    np.testing.assert_allclose(ap, expect, rtol=1e-12, atol=1e-9)
    # the continuous lag's response to a unit step, sampled by the same kernel
    res = NonIdealities(actuator=Actuator(lag=ta))
    st, c = res.bundle(1, h, h), res.new_carry(1)
    from hsmc.sim import _nonideal as NI
    feed = next(res.feed_segments(10, 1, 10))[1]
    NI.command(st, c, feed, np.zeros(1), 0, 0)
    NI.command(st, c, feed, np.ones(1), 1, 1)
    x = []
    for _ in range(int(round(ta / h))):
        NI.lag_step(st, c)
        x.append(c.lag[0])
    assert abs(x[-1] - (1 - np.exp(-1))) < 1e-12


def test_delay_shifts_the_torque_by_whole_periods():
    tr = _fig3(timing={"delay": 3}).run()
    ap = tr.extras["tau_applied"]
    np.testing.assert_array_equal(ap[3:], tr.tau[:-3])
    np.testing.assert_array_equal(ap[:3], np.repeat(tr.tau[:1], 3, axis=0))  # the first command holds until then


def test_dropped_commands_keep_the_last_torque_at_the_seeded_rate():
    a = _fig3(timing={"drop_rate": 0.2}).run()
    held = np.all(a.extras["tau_applied"][1:] == a.extras["tau_applied"][:-1], axis=1)
    fresh = np.all(a.extras["tau_applied"][1:] == a.tau[1:], axis=1)
    assert 0.18 < held.mean() < 0.22  # 3000 samples: 0.2 +- 0.02
    assert np.all(held | fresh)  # every applied torque is the command or the last one
    b = _fig3(timing={"drop_rate": 0.2}).run()
    np.testing.assert_array_equal(a.table(), b.table())
    c = paper_scenario("fig3", "alg2").with_overrides({**SHORT, "plant.timing": {"drop_rate": 0.2},
                                                       "simulation.noise.seed": 5}).run()
    assert np.any(c.extras["tau_applied"] != a.extras["tau_applied"])


def test_encoder_quantizes_the_measured_position():
    counts = 4096
    tr = _fig3(sensors={"encoder_counts": counts}).run()
    step = 2 * np.pi / counts
    qm = tr.extras["q_meas"]
    np.testing.assert_allclose(qm / step, np.rint(qm / step), atol=1e-6)
    assert np.max(np.abs(qm - tr.q)) <= step / 2 + 1e-12
    assert np.max(np.abs(qm - tr.q)) > 0.4 * step
    np.testing.assert_array_equal(tr.extras["dq_meas"], tr.dq)  # the velocity stays the measured one


@pytest.mark.parametrize("cutoff", [None, 50.0])
def test_velocity_is_the_filtered_difference_of_the_measured_position(cutoff):
    sensors = {"encoder_counts": 2 ** 14, "velocity": "difference"}
    if cutoff is not None:
        sensors["velocity_cutoff"] = cutoff
    tr = _fig3(sensors=sensors).run()
    T, qm, vm = tr.period, tr.extras["q_meas"], tr.extras["dq_meas"]
    a = 0.0 if cutoff is None else np.exp(-2 * np.pi * cutoff * T)
    v, expect = tr.dq[0].copy(), [tr.dq[0].copy()]
    for k in range(1, qm.shape[0]):
        v = a * v + (1 - a) * (qm[k] - qm[k - 1]) / T
        expect.append(v)
    np.testing.assert_allclose(vm, np.array(expect), rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(vm - tr.dq)) > 1e-3  # it is not the true velocity


def test_torque_reading_reaches_the_measured_criterion():
    """Noise on the criterion's torque changes what it decides at the payload jumps (the
    switches); up to the first jump nothing differs (the criterion only decides a reset)."""
    full = paper_scenario("fig3", "alg2")
    quiet = full.run()
    noisy = full.with_overrides({"plant.sensors": {"torque_noise": 20.0}}).run()
    assert [(s.t, s.target) for s in noisy.switches] != [(s.t, s.target) for s in quiet.switches]
    first = int(round(12.0 / quiet.period))
    np.testing.assert_array_equal(noisy.tau[:first], quiet.tau[:first])


def test_both_paths_agree_with_every_stage_on():
    sc = _fig3(friction={"viscous": 0.5, "coulomb": 1.0}, actuator={"rate_limit": 4000.0, "lag_ms": 2.0,
                                                                   "torque_limit": 60.0},
               timing={"delay": 1, "drop_rate": 0.05},
               sensors={"encoder_counts": 2 ** 18, "velocity": "difference", "velocity_cutoff": 100.0,
                        "torque_noise": 0.1, "torque_feedback": "applied"}).with_overrides({"simulation.duration": 1.0})
    fast, general = sc.run(path="fast"), sc.run(path="general")
    assert (fast.path, general.path) == ("fast", "general")
    assert fast.columns() == general.columns() and "tau_friction1" in fast.columns()
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    from hsmc import Trajectory
    for path, whole in (("fast", fast), ("general", general)):  # contract 3: the stages' state crosses segments
        pieces = list(sc.run_segments(segment=333, path=path))
        np.testing.assert_array_equal(Trajectory.concatenate(pieces).table(), whole.table())


@pytest.mark.parametrize("field, value, words", [
    ("friction", {"viscous": -1.0}, "plant.friction.viscous"),
    ("friction", {"coulomb": 1.0, "epsilon": 0.0}, "plant.friction.epsilon"),
    ("timing", {"delay": 5000}, "plant.timing.delay"),
    ("sensors", {"encoder_counts": 0}, "plant.sensors.encoder_counts"),
    ("sensors", {"velocity": "difference", "velocity_cutoff": 600.0}, "plant.sensors.velocity_cutoff"),
    ("actuator", {"torque_limit": [1.0, 2.0, 3.0]}, "plant.actuator.torque_limit"),
    ("friction", {"preset": "panda_gaz2019"}, "plant.friction.preset"),
    ("timing", {"drop_rate": 1.0}, "plant.timing.drop_rate"),
    ("friction", {"sigmoid": [1.0, 2.0, [0.1, 0.2, 0.3]]}, "plant.friction.sigmoid phi3"),
    ("actuator", {"torque_limit": "urdf"}, "plant.actuator.torque_limit"),
])
def test_bad_settings_name_the_field(field, value, words):
    with pytest.raises(ConfigError) as info:
        _fig3(**{field: value})
    assert words in str(info.value) and "\n" not in str(info.value) and "constrained" not in str(info.value)


def test_validate_refuses_a_delay_longer_than_the_run(tmp_path):
    from helpers import run_cli, set_toml
    from hsmc.paper.experiments import config_path
    text = open(config_path("fig3", "alg2")).read()
    text += "\n[plant.timing]\ndelay = 50000\n"
    cfg = tmp_path / "late.toml"
    cfg.write_text(text)
    out = run_cli(["validate", cfg])
    assert out.returncode == 2
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "plant.timing.delay" in lines[0] and "Traceback" not in out.stderr
    assert set_toml  # the helper module is importable (tests/ on sys.path)


def test_python_objects_check_their_settings():
    for make, name in ((lambda: Friction(coulomb=-1.0), "coulomb"), (lambda: Friction(epsilon=0.0), "epsilon"),
                       (lambda: Actuator(lag=-1.0), "lag"), (lambda: CommandTiming(delay=1.5), "delay"),
                       (lambda: Sensors(encoder_counts=0), "encoder_counts"),
                       (lambda: Sensors(velocity="spline"), "velocity")):
        with pytest.raises(ValueError, match=name):
            make()
    for make, name in ((lambda: Friction(scale=[1.0, 2.0]), "scale"), (lambda: Actuator(lag="1"), "lag"),
                       (lambda: CommandTiming(delay="1"), "delay"), (lambda: Friction(sigmoid=(1.0, 1.0, [[0.0]])),
                                                                       "phi3")):
        with pytest.raises(ValueError, match=name):
            make()
    with pytest.raises(ValueError, match="one velocity per joint"):
        Friction(viscous=1.0).torque(np.zeros(3), 2)
    with pytest.raises(ValueError, match="Nyquist"):
        NonIdealities(sensors=Sensors(velocity="difference", velocity_cutoff=501.0)).bundle(2, 1e-3, 1e-3)
