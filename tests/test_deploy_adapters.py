"""The UR and Franka adapters against in-process fakes of ur_rtde, pylibfranka and franky
(hsmc.deploy.fakes: the libraries' names and semantics over a simulated arm): gravity
excluded from the command, the robot's rate, the watchdog, a late command, a refused
command, the way out.  The fakes' arm runs in virtual time (franky's in wall-clock time)."""

import numpy as np
import pytest

from hsmc.deploy import RealtimeController
from hsmc.deploy.fakes import SimulatedArm, fake_franky, fake_pylibfranka, fake_ur_rtde
from hsmc.deploy.franka import FrankaLink, FrankyLink
from hsmc.deploy.link import LinkError, MissingLibrary, run
from hsmc.deploy.safety import Reason, SafetyLayer, SafetyLimits
from hsmc.deploy.ur import URLink
from hsmc.study.scenario import Scenario


def _scenario(config, period, duration):
    return Scenario.from_toml(config).with_overrides(
        {"simulation.duration": duration, "simulation.control_period": period, "events": [],
         "metrics.windows": {}})


@pytest.fixture(scope="module")
def ur5():
    sc = _scenario("configs/ur5_payload.toml", 0.002, 0.4)
    return sc, sc.run()


@pytest.fixture(scope="module")
def panda():
    sc = _scenario("configs/panda_payload.toml", 0.001, 0.3)
    return sc, sc.run()


def _arm(sc, theta_robot=(0.0,)):
    comp = sc.components()
    return SimulatedArm(comp.robot, comp.theta, comp.q0, comp.dq0, comp.timing.control_period,
                        comp.timing.substeps, theta_robot=theta_robot)


def _layer(sc, **kw):
    return SafetyLayer(RealtimeController(sc), SafetyLimits(**kw))


def _assert_tracks_like_offline(layer, offline, tol):
    """Before the guard took over (the run's end), the arm moved as in the offline run."""
    log = layer.controller.log.trajectory()
    code = layer.controller.log.arrays()["code"]
    n = min(int(np.argmax(code != 0)) if np.any(code != 0) else code.size, offline.t.size)
    assert n > 50
    assert np.abs(log.q[:n] - offline.q[:n]).max() < tol
    return log


# ----------------------------------------------------------------------------- UR

def test_ur_sends_the_torque_minus_the_gravity_ur_adds(ur5):
    sc, offline = ur5
    arm = _arm(sc)
    mods = fake_ur_rtde(arm)
    layer = _layer(sc)
    res = run(URLink("ur-fake", modules=mods), layer, duration=0.3)
    assert res.error is None and res.ended == "stopped" and res.samples >= 150
    # the arm felt the controller's torque, but with gravity compensated at every integration
    # step's q (as the robot does) instead of held at q_k: a few microradians apart
    _assert_tracks_like_offline(layer, offline, 1e-5)
    assert mods["rtde_control"].state.scales == ([0.9, 0.9, 0.8, 0.9, 0.9, 0.9], [0.8, 0.8, 0.7, 0.8, 0.8, 0.8])
    assert not mods["rtde_control"].state.running and arm.stopped  # zero torque, then stopScript
    assert np.all(arm.cmd == 0.0)
    # without the subtraction the arm gets gravity twice: the mechanism is what makes it track
    arm2 = _arm(sc)
    link = URLink("ur-fake", modules=fake_ur_rtde(arm2))
    link.gravity_compensated = False
    layer2 = _layer(sc, tracking_error=1e9)
    run(link, layer2, duration=0.3)
    log2 = layer2.controller.log.trajectory()
    assert np.abs(log2.q[:100] - offline.q[:100]).max() > 1e-2


def test_ur_refuses_an_old_polyscope_in_one_line(ur5):
    sc, _ = ur5
    with pytest.raises(LinkError, match=r"needs >= 5\.23") as exc:
        run(URLink("ur-fake", modules=fake_ur_rtde(_arm(sc), polyscope="5.20.0")), _layer(sc), duration=0.1)
    assert "\n" not in str(exc.value)
    said = []
    res = run(URLink("ur-fake", modules=fake_ur_rtde(_arm(sc), polyscope="5.24.1"), warn=said.append),
              _layer(sc), duration=0.05)
    assert res.error is None and "friction scales only for >= 5.26" in said[0]


def test_ur_late_commands_hold_the_last_torque_and_trip_when_too_late(ur5):
    sc, _ = ur5
    for stall, reason in ((2, Reason.STOPPED), (12, Reason.TIME_LATE)):
        arm = _arm(sc)
        mods = fake_ur_rtde(arm)
        link = URLink("ur-fake", modules=mods)
        layer = _layer(sc)
        held = []

        def late(k):
            if k == 50:  # the loop stalls: the robot's cycles go on with the last torque
                cmd = arm.cmd.copy()
                for _ in range(stall):
                    link.control.waitPeriod(None)
                    held.append(np.array_equal(arm.cmd, cmd))
        res = run(link, layer, duration=0.2, on_sample=late)
        assert all(held) and len(held) == stall
        assert layer.tripped == reason
        if reason == Reason.STOPPED:
            assert res.counters["skipped_samples"] == stall
        else:
            assert layer.trips[0]["k"] == 50 + stall  # acted on at the first sample after the stall


def test_ur_watchdog_stops_a_silent_loop(ur5):
    sc, _ = ur5
    arm = _arm(sc)
    mods = fake_ur_rtde(arm)
    link = URLink("ur-fake", modules=mods, watchdog_frequency=100.0)

    def silent(k):
        if k == 40:
            for _ in range(6):  # 12 ms without a kick at 500 Hz: beyond 1 / 100 Hz
                mods["rtde_control"].RTDEControlInterface.waitPeriod(link.control, None)
    res = run(link, _layer(sc, max_period_ratio=10.0), duration=0.2, on_sample=silent)
    assert res.ended == "link_error" and "directTorque was refused" in res.error
    assert mods["rtde_control"].state.protective_stop.startswith("RTDE watchdog")
    assert arm.stopped


def test_ur_falls_back_to_the_old_direct_torque(ur5):
    sc, offline = ur5
    arm = _arm(sc)
    mods = fake_ur_rtde(arm)
    ctl = mods["rtde_control"].RTDEControlInterface
    new = ctl.directTorque

    def old(self, torque, friction_comp=True):  # ur_rtde 1.6.2 / 1.6.3
        if not isinstance(friction_comp, bool):
            raise TypeError("directTorque(): incompatible function arguments")
        return new(self, torque)
    ctl.directTorque = old
    said = []
    layer = _layer(sc)
    res = run(URLink("ur-fake", modules=mods, warn=said.append), layer, duration=0.1)
    assert res.error is None and any("ur-rtde >= 1.6.4" in s for s in said)
    _assert_tracks_like_offline(layer, offline, 1e-5)


def test_missing_libraries_name_the_extra(ur5):
    sc, _ = ur5
    for link, extra in ((URLink("x"), "ur"), (FrankaLink("x"), "franka"), (FrankyLink("x"), "franka")):
        try:
            import importlib
            importlib.import_module({"ur": "rtde_control", "franka": "pylibfranka"}[extra])
            continue  # installed here: nothing to check
        except ImportError:
            pass
        with pytest.raises(MissingLibrary, match=rf"pip install 'hsmc\[{extra}\]'") as exc:
            link.connect()
        assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- Franka (pylibfranka)

def test_franka_sends_the_torque_without_gravity_and_feeds_tau_j_to_the_monitor(panda):
    sc, offline = panda
    arm = _arm(sc)
    link = FrankaLink("panda-fake", modules=fake_pylibfranka(arm))
    layer = _layer(sc, torque_rate=950.0, rate_trip_excess=1e3)
    seen = []
    res = run(link, layer, duration=0.25, on_sample=lambda k: seen.append(link.read.__self__._last))
    assert res.error is None and res.ended == "stopped"
    # the first 70 ms ramp the torque in at 950 N m/s (the offline run has no such limit): mm apart
    assert res.counters["rate_clips"] > 0
    _assert_tracks_like_offline(layer, offline, 1e-2)
    assert arm.stopped  # the last command with motion_finished, then stop()
    t, q, dq, tau_j = link.read.__func__(type("L", (), {"active": fake_pylibfranka(arm)["pylibfranka"].Robot(
        "x").start_torque_control(), "_t": None})())
    assert np.array_equal(tau_j, arm.tau)  # tau_J: the torque acting, the controller's tau_measured
    # without the subtraction the arm gets gravity twice
    arm2 = _arm(sc)
    link2 = FrankaLink("panda-fake", modules=fake_pylibfranka(arm2))
    link2.gravity_compensated = False
    layer2 = _layer(sc, torque_rate=950.0, rate_trip_excess=1e3, tracking_error=1e9)
    run(link2, layer2, duration=0.25)
    assert np.abs(layer2.controller.log.trajectory().q[:200] - offline.q[:200]).max() > 0.05


def test_franka_needs_a_guard_within_its_torque_rate(panda):
    sc, _ = panda
    with pytest.raises(ValueError, match="deploy.torque_rate: .* at most 999.999 N m/s"):
        run(FrankaLink("panda-fake", modules=fake_pylibfranka(_arm(sc))), _layer(sc), duration=0.1)


def _push(arm, at, dq_kick):
    def hook(k):
        if k == at:
            arm.dq[3] += dq_kick  # a push on joint 4: the controller's torque jumps
    return hook


def test_franka_rate_reflex_and_the_guards_clip(panda):
    sc, _ = panda
    # the guard's rate limit keeps the command within the robot's 1000 N m/s
    arm = _arm(sc)
    layer = _layer(sc, torque_rate=950.0, rate_trip_excess=100.0, tracking_error=1e9, velocity=100.0)
    res = run(FrankaLink("panda-fake", modules=fake_pylibfranka(arm)), layer, duration=0.2,
              on_sample=_push(arm, 100, 3.0))
    assert res.error is None and res.counters["rate_clips"] > 0
    # without it (a link that claims no bound), the robot's reflex stops the arm
    arm = _arm(sc)
    link = FrankaLink("panda-fake", modules=fake_pylibfranka(arm))
    link.max_torque_rate = np.inf
    res = run(link, _layer(sc, tracking_error=1e9, velocity=100.0), duration=0.2, on_sample=_push(arm, 100, 3.0))
    assert res.ended == "link_error" and "controller_torque_discontinuity" in res.error and arm.stopped


def test_franka_missed_cycles_hold_the_command_then_violate_the_constraints(panda):
    sc, _ = panda
    for missed, ended in ((3, "stopped"), (25, "link_error")):
        arm = _arm(sc)
        link = FrankaLink("panda-fake", modules=fake_pylibfranka(arm))

        def late(k):
            if k == 60:
                for _ in range(missed):  # the robot's cycles go on while the loop is late
                    arm.advance()
        res = run(link, _layer(sc, torque_rate=950.0, rate_trip_excess=1e3, max_period_ratio=30.0), duration=0.15,
                  on_sample=late)
        assert res.ended == ended
        if ended == "link_error":
            assert "communication_constraints_violation" in res.error
        else:
            assert res.counters["skipped_samples"] == missed


def test_franka_fake_refuses_a_non_finite_command(panda):
    sc, _ = panda
    pl = fake_pylibfranka(_arm(sc))["pylibfranka"]
    ctl = pl.Robot("x").start_torque_control()
    ctl.readOnce()
    with pytest.raises(pl.ControlException, match="infinite or NaN"):
        ctl.writeOnce(pl.Torques([np.nan] + [0.0] * 6))


# ----------------------------------------------------------------------------- franky

def test_franky_tracks_and_its_signal_timeout_ends_the_motion(panda):
    sc, offline = panda
    arm = _arm(sc)
    layer = _layer(sc, max_period_ratio=50.0)  # the fake's thread is paced by this busy machine, not a robot
    res = run(FrankyLink("panda-fake", modules=fake_franky(arm)), layer, duration=0.15)
    assert res.error is None, res.error
    log = layer.controller.log.trajectory()
    before = layer.controller.log.arrays()["code"] == 0
    # it tracks, through franky's 1 N m per cycle and 100 Hz low-pass, in a fake paced by a busy machine
    # (offline: 0.04 rad at most over these 0.15 s, the start's transient)
    assert before.sum() > 50 and np.abs(log.e[before]).max() < 0.1
    assert arm.stopped  # TorqueStopMotion at the end

    import time
    arm = _arm(sc)

    def silent(k):
        if k == 50:
            time.sleep(0.12)  # no set_torque for longer than signal_timeout (0.05 s)
    res = run(FrankyLink("panda-fake", modules=fake_franky(arm)), _layer(sc, max_period_ratio=500.0), duration=0.3,
              on_sample=silent)
    assert res.ended == "link_error" and "TorqueSignalTimeoutException" in res.error and arm.stopped
