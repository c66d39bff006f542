"""The Python API validates like the config path, never mutates its inputs, and the
simulator's sampled-data timing (substeps, events between samples) is exact."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import hsmc
from hsmc import (AdaptiveSMC, CandidateFamily, ClassicalSMC, Instantaneous, MeasuredCriterion, OracleCriterion,
                  PreRouted, Scenario, Timing, TwoLinkPlanar, run_batch, simulate)

ROBOT = TwoLinkPlanar()


def test_candidate_family_does_not_freeze_the_callers_arrays():
    th = np.array([[1.0, 1.0], [2.0, 2.0]])
    k = np.full((2, 2), 15.0)
    fam = CandidateFamily(th, k, np.full((2, 2), 0.7))
    assert th.flags.writeable and k.flags.writeable
    th[0, 0] = 99.0
    assert fam.thetas[0, 0] == 1.0 and not fam.thetas.flags.writeable
    CandidateFamily.from_list(th, 2)
    assert th.flags.writeable


@pytest.mark.parametrize("make", [
    lambda: AdaptiveSMC(ROBOT, k=-1.0),
    lambda: AdaptiveSMC(ROBOT, kd=-1.0),
    lambda: AdaptiveSMC(ROBOT, phi=float("nan")),
    lambda: AdaptiveSMC(ROBOT, lam=float("inf")),
    lambda: AdaptiveSMC(ROBOT, gamma=[1.0, 2.0, 3.0]),
    lambda: AdaptiveSMC(ROBOT, lower=[float("nan"), -10.0]),
    lambda: ClassicalSMC(ROBOT, theta_hat=[float("nan"), 0.0]),
    lambda: Instantaneous(dwell=float("nan")),
    lambda: PreRouted(dead_zone=float("nan")),
    lambda: PreRouted(max_passes=0),
    lambda: CandidateFamily.diagonal(-10, 10, 0.0, p=2, n=2),
    lambda: CandidateFamily.diagonal(10, -10, -0.5, p=2, n=2),
    lambda: CandidateFamily.grid([0, 0], [1, 1], [0.5, 0.0], n=2),
    lambda: Timing(duration=0.0015, dt=0.001, control_period=0.001),
    lambda: Timing(duration=float("inf"), dt=0.001, control_period=0.001),
    lambda: Timing(duration=1.0, dt=0.001, control_period=0.0015),
    lambda: hsmc.HybridSMC(AdaptiveSMC(ROBOT), CandidateFamily.diagonal(0, 1, 0.5, p=2, n=2),
                           Instantaneous(), OracleCriterion(weight=(1.0,))),
    lambda: hsmc.HybridSMC(AdaptiveSMC(ROBOT), CandidateFamily.diagonal(0, 1, 0.5, p=2, n=2),
                           Instantaneous(), MeasuredCriterion((-10,), (10,))),
], ids=lambda f: "")
def test_python_api_rejects_bad_values(make):
    with pytest.raises(ValueError):
        make()


@pytest.mark.parametrize("theta, q0", [([-8.0, 8.0], [2.0, 2.0]), ([8.0, 8.0, 1.0], [2.0, 2.0]),
                                       ([8.0, 8.0], [2.0])])
def test_simulate_checks_the_plant_and_the_initial_state(theta, q0):
    with pytest.raises(ValueError):
        simulate(ROBOT, theta, q0, [0.0, 0.0], hsmc.PrefilteredSquareWave(), AdaptiveSMC(ROBOT),
                 Timing(1.0, 0.001, 0.001))


def test_outputs_do_not_alias_the_controller_state():
    ctrl = AdaptiveSMC(ROBOT)
    st = ctrl.init(np.zeros(2), np.zeros(2), 0.001)
    obs = hsmc.Observation(0, 0.0, np.array([2.0, 2.0]), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    out, st2 = ctrl.step(st, obs, 0.001)
    out.theta_hat[:] = 123.0
    assert not np.any(st.theta_hat == 123.0)


def test_a_criterion_omega_other_than_the_controllers_runs_compiled_and_matters():
    """The measured criterion's own Omega (its estimate's clip box) is part of its bundle:
    it runs on the compiled path, agrees with the general path, and changes the run."""
    sc = Scenario.from_dict({"controller": {"kind": "hybrid"}, "simulation": {"duration": 2.0}})
    c = sc.components().controller
    import dataclasses
    other = sc.with_components(controller=dataclasses.replace(c, criterion=MeasuredCriterion((-5, -5), (5, 5))))
    fast, general = other.run(), other.run(path="general")
    assert fast.path == "fast"
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    assert not np.array_equal(fast.table(), sc.run().table())


def test_checkpoint_refuses_replaced_components(tmp_path):
    sc = Scenario.from_dict({"controller": {"kind": "adaptive_smc"}, "simulation": {"duration": 1.0}})
    mine = sc.with_components(controller=AdaptiveSMC(ROBOT, gamma=50.0))
    with pytest.raises(ValueError, match="checkpoint"):
        run_batch([mine], checkpoint=tmp_path / "c.jsonl")


def test_substeps_and_an_event_between_samples_are_integrated_exactly():
    """Control at 2 ms, RK4 at 0.5 ms, a jump at 0.7005 s (between samples, on the RK4 grid):
    replaying the logged (held) torques through solve_ivp at tight tolerance, with the jump
    at its time, gives the logged states to RK4 accuracy."""
    sc = Scenario.from_dict({"controller": {"kind": "adaptive_smc"},
                             "simulation": {"duration": 1.5, "dt": 0.0005, "control_period": 0.002},
                             "events": [{"time": 0.7005, "theta": [3.0, 5.0]}]})
    for path in ("fast", "general"):
        tr = sc.run(path=path)
        x = np.concatenate([tr.q[0], tr.dq[0]])
        worst = 0.0
        for k in range(tr.t.size - 1):
            t0, t1 = tr.t[k], tr.t[k] + 0.002
            pieces = [(t0, min(t1, 0.7005)), (max(t0, 0.7005), t1)] if t0 < 0.7005 < t1 else [(t0, t1)]
            for a, b in pieces:
                th = np.array([8.0, 8.0]) if a < 0.7005 - 1e-12 else np.array([3.0, 5.0])
                f = lambda t, z, th=th, u=tr.tau[k]: np.concatenate([z[2:], ROBOT.forward_dynamics(z[:2], z[2:], u, th)])
                x = solve_ivp(f, (a, b), x, rtol=1e-11, atol=1e-12).y[:, -1]
            worst = max(worst, np.abs(x - np.concatenate([tr.q[k + 1], tr.dq[k + 1]])).max())
            x = np.concatenate([tr.q[k + 1], tr.dq[k + 1]])
        assert worst < 1e-8, (path, worst)
        assert np.array_equal(tr.theta[tr.window(0.700, 0.7015)][0], [8.0, 8.0])  # the sample before the jump
        assert np.array_equal(tr.theta[tr.window(0.702, 0.7035)][0], [3.0, 5.0])


def test_sampled_reference_from_csv_runs_and_matches_its_source(tmp_path):
    """A user trajectory in a CSV (t, q1, q2) drives a run; q_des follows the samples."""
    t = np.linspace(0.0, 4.0, 401)
    q = np.column_stack([0.5 * np.sin(t), 0.3 * np.cos(2 * t)])
    np.savetxt(tmp_path / "traj.csv", np.column_stack([t, q]), delimiter=",", header="t,q1,q2", comments="")
    sc = Scenario.from_dict({"reference": {"kind": "sampled", "file": "traj.csv"}, "plant": {"q0": [0.0, 0.3]},
                             "controller": {"kind": "adaptive_smc"}, "simulation": {"duration": 4.0}},
                            base_dir=tmp_path)
    tr = sc.run()
    exact = np.column_stack([0.5 * np.sin(tr.t), 0.3 * np.cos(2 * tr.t)])
    assert np.abs(tr.q_des - exact).max() < 1e-6
    # the same run on the analytic reference: the closed loops agree to the spline's accuracy
    analytic = sc.with_overrides({"reference": {"kind": "sinusoid", "amplitude": [0.5, 0.3], "omega": [1.0, 2.0],
                                                "phase": [0.0, float(np.pi / 2)], "offset": 0.0}}).run()
    assert np.abs(analytic.q - tr.q).max() < 1e-5
    assert np.abs(analytic.q - tr.q).max() > 0  # two different reference implementations
