"""The one engine on URDF arms: compiled and general paths agree, an independent Pinocchio
implementation agrees, and no size mismatch reaches compiled code.

* UR5 and Panda (payload mass uncertain, Algorithm 2 with either criterion, payload jumps):
  the compiled loop (``sim._loop``) and the general Python loop (``hsmc.simulate``, whose
  plant steps through Python RK4 of ``forward_dynamics``) give the same trajectory to 1e-9.
* The serial-chain engine against ``PinocchioRobot`` (every dynamics call through
  Pinocchio's C++, general path) on the same closed loop: 1e-8.
* A robot, controller, theta or candidate table of the wrong size is a ValueError naming
  the mismatch, from Python and from a scenario, never a crash.
"""

import numpy as np
import pytest

import hsmc
from hsmc.sim import compiled
from hsmc.study.scenario import Components

pin = pytest.importorskip("pinocchio")
pytest.importorskip("example_robot_data")

from hsmc.models.serial_chain import SerialChain  # noqa: E402

GAINS = {"ur5": np.array([40.0, 40.0, 20.0, 5.0, 5.0, 2.0]), "panda": np.array([30.0, 30.0, 20.0, 20.0, 5.0, 5.0, 2.0])}


def _arm(name):
    robot = SerialChain.example(name)
    n = robot.n
    kd = GAINS[name]
    base = hsmc.AdaptiveSMC(robot, lam=5.0, kd=kd, k=0.2 * kd, phi=0.05, gamma=5.0, theta_hat0=0.0, lower=0.0,
                            upper=5.0, delta=0.25)
    q0 = np.array([0.1, -1.0, 1.0, -0.5, 0.3, 0.2, 0.1][:n])
    ref = hsmc.Sinusoid(tuple([0.3] * n), tuple(np.linspace(0.8, 1.5, n)), tuple([0.0] * n), tuple(q0))
    return robot, base, ref, q0


def _hybrid(base, criterion):
    n = base.model.n
    fam = hsmc.CandidateFamily.from_list(np.linspace(0.0, 5.0, 21)[:, None], n, k=base.k, phi=base.phi)
    crit = hsmc.MeasuredCriterion((0.0,), (5.0,)) if criterion == "measured" else hsmc.OracleCriterion()
    return hsmc.HybridSMC(base, fam, hsmc.Instantaneous(dwell=0.01, dead_zone=0.0), crit)


def _components(robot, ctrl, ref, q0, duration, events):
    dq0 = ref.sample(np.zeros(1))[1][0]
    return Components(robot, np.array([0.0]), q0, dq0, ref, ctrl, hsmc.Timing(duration, 1e-3, 1e-3), events, 1e3)


@pytest.mark.parametrize("name", ["ur5", "panda"])
@pytest.mark.parametrize("criterion", ["oracle", "measured"])
def test_compiled_and_general_paths_agree_on_urdf_arms(name, criterion):
    robot, base, ref, q0 = _arm(name)
    events = (hsmc.ParameterJump(0.2, (3.0,)), hsmc.ParameterJump(0.5, (1.0,)))
    comp = _components(robot, _hybrid(base, criterion), ref, q0, 0.7, events)
    assert compiled.unsupported_reason(comp) is None
    fast = compiled.simulate_fast(comp)
    general = hsmc.simulate(comp.robot, comp.theta, comp.q0, comp.dq0, comp.reference, comp.controller, comp.timing,
                            comp.events)
    assert fast.path == "fast" and general.path == "general"
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    assert [(s.t, s.source, s.target) for s in fast.switches] == [(s.t, s.source, s.target) for s in general.switches]
    if criterion == "oracle":  # not vacuous: the oracle resets to 3 kg (candidate 1 + m / 0.25) after the jump
        assert 13 in {s.target for s in fast.switches}


def test_serial_chain_engine_agrees_with_pinocchio_robot():
    """Every parameter uncertain (p = 60) on the UR5: our compiled recursive algorithms in
    the compiled loop against PinocchioRobot (Pinocchio's joint-torque regressor and its
    dynamics, general path), adaptive SMC, 0.1 s."""
    from hsmc.models.pinocchio_robot import PinocchioRobot

    ours = SerialChain.example("ur5", uncertain="all")
    theirs = PinocchioRobot(ours.pinocchio_model)
    theta = ours.nominal_theta()
    np.testing.assert_allclose(theta, theirs.nominal_theta(), rtol=0, atol=1e-12)
    n = ours.n
    kd = GAINS["ur5"]
    q0 = np.array([0.1, -1.0, 1.0, -0.5, 0.3, 0.2])
    ref = hsmc.Sinusoid(tuple([0.3] * n), tuple(np.linspace(0.8, 1.5, n)), tuple([0.0] * n), tuple(q0))
    dq0 = ref.sample(np.zeros(1))[1][0]
    runs = []
    for robot in (ours, theirs):
        ctrl = hsmc.AdaptiveSMC(robot, lam=5.0, kd=kd, k=0.2 * kd, phi=0.05, gamma=0.01, theta_hat0=0.9 * theta,
                                lower=theta - 5.0, upper=theta + 5.0)
        comp = Components(robot, theta, q0, dq0, ref, ctrl, hsmc.Timing(0.1, 1e-3, 1e-3), (), 1e3)
        runs.append(compiled.simulate_fast(comp) if robot is ours else
                    hsmc.simulate(robot, theta, q0, dq0, ref, ctrl, comp.timing))
    assert runs[0].path == "fast" and runs[1].path == "general"
    np.testing.assert_allclose(runs[0].q, runs[1].q, rtol=0, atol=1e-8)
    np.testing.assert_allclose(runs[0].tau, runs[1].tau, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(runs[0].theta_hat, runs[1].theta_hat, rtol=0, atol=1e-8)
    assert np.abs(runs[0].theta_hat[-1] - runs[0].theta_hat[0]).max() > 1e-6  # the estimate moved


def test_a_six_joint_robot_in_a_two_link_scenario_is_a_clear_error():
    """The crash of the old fast path (a 6-joint robot reaching kernels sized for 2)."""
    sc = hsmc.Scenario.from_dict({"controller": {"kind": "hybrid"}, "simulation": {"duration": 0.1}})
    ur5 = SerialChain.example("ur5")
    for path in ("auto", "general"):
        with pytest.raises(ValueError, match="controller's model has n = 2 joints, the plant n = 6"):
            sc.with_components(robot=ur5).run(path=path)
    with pytest.raises(ValueError, match="different robots"):
        compiled.simulate_fast(sc.with_components(robot=ur5, theta=np.zeros(1), q0=np.zeros(6),
                                                  dq0=np.zeros(6)).components())


def test_mismatched_sizes_from_python_are_value_errors():
    robot, base, ref, q0 = _arm("ur5")
    comp = _components(robot, base, ref, q0, 0.05, ())
    with pytest.raises(ValueError, match=r"theta must have shape \(1,\)"):
        compiled.simulate_fast(Components(**{**comp.__dict__, "theta": np.zeros(2)}))
    with pytest.raises(ValueError, match=r"q0 must have shape \(6,\)"):
        compiled.simulate_fast(Components(**{**comp.__dict__, "q0": np.zeros(2)}))
    with pytest.raises(ValueError, match="reference q_d"):
        compiled.simulate_fast(Components(**{**comp.__dict__, "reference": hsmc.Sinusoid()}))
    with pytest.raises(ValueError, match="event thetas"):
        compiled.simulate_fast(Components(**{**comp.__dict__, "events": (hsmc.ParameterJump(0.01, (1.0, 2.0)),)}))
    with pytest.raises(ValueError, match="parameters per candidate"):
        hsmc.HybridSMC(base, hsmc.CandidateFamily.diagonal(0, 1, 0.5, p=2, n=6), hsmc.Instantaneous(),
                       hsmc.OracleCriterion())
    with pytest.raises(ValueError, match="gains for 2 joints"):
        hsmc.HybridSMC(base, hsmc.CandidateFamily.diagonal(0, 1, 0.5, p=1, n=2), hsmc.Instantaneous(),
                       hsmc.OracleCriterion())
    with pytest.raises(ValueError, match="lower must have 1 values"):
        hsmc.HybridSMC(base, hsmc.CandidateFamily.diagonal(0, 1, 0.5, p=1, n=6), hsmc.Instantaneous(),
                       hsmc.MeasuredCriterion((0.0, 0.0), (1.0, 1.0)))
    with pytest.raises(ValueError, match="kd must be a scalar or 6 values"):
        hsmc.AdaptiveSMC(robot, kd=[1.0, 2.0])
    state = base.init(q0, np.zeros(6), 1e-3)
    obs = hsmc.Observation(0, 0.0, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="observation q must have 6 values"):
        base.step(state, obs, 1e-3)


def test_panda_runs_compiled_and_tracks():
    """7 joints, payload picked up: the compiled loop tracks (a smoke test of the n = 7 form)."""
    robot, base, ref, q0 = _arm("panda")
    comp = _components(robot, _hybrid(base, "oracle"), ref, q0, 1.0, (hsmc.ParameterJump(0.3, (2.0,)),))
    tr = compiled.simulate_fast(comp)
    assert tr.status == "ok" and tr.q.shape == (1000, 7)
    assert np.abs(tr.e[500:]).max() < 0.05
    assert tr.candidate[-1] == 9  # 2 kg = candidate 1 + 2 / 0.25
