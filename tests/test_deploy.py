"""hsmc.deploy.RealtimeController: the simulator's control sample stepped by a robot's loop.

Replay: fed the simulator's measured q, q̇ in order at t_k = k T, the real-time controller
returns the simulator's torques to the bit (Fig. 3, the UR5, the Panda; and with noise,
replaying what the controller measured).  No test here times anything."""

import tracemalloc

import numpy as np
import pytest

from hsmc.deploy import RealtimeController
from hsmc.sim.results import csv_columns
from hsmc.study.scenario import Scenario


def _replay(rt, traj, q=None, dq=None, tau_measured=None):
    """Step ``rt`` through the recorded run; the torques, estimates and candidates it gave."""
    q = traj.q if q is None else q
    dq = traj.dq if dq is None else dq
    T = rt.period
    rt.reset(q[0], dq[0])
    tau = np.empty_like(traj.tau)
    for k in range(traj.t.size):
        tm = None if tau_measured is None else tau_measured[k]
        rt.step(k * T, q[k], dq[k], out=tau[k], tau_measured=tm)
    return tau, rt.log.trajectory()


@pytest.mark.parametrize("config", ["configs/fig3_alg2.toml", "configs/ur5_payload.toml",
                                    "configs/panda_payload.toml"])
def test_replay_gives_the_simulators_torques_to_the_bit(config):
    sc = Scenario.from_toml(config)
    traj = sc.run()
    assert traj.switches, "the replay should cross estimator resets"
    rt = RealtimeController(sc)
    tau, log = _replay(rt, traj)
    assert np.array_equal(tau, traj.tau)
    assert np.array_equal(log.theta_hat, traj.theta_hat)
    assert np.array_equal(log.candidate, traj.candidate)
    assert np.array_equal(log.e, traj.e) and np.array_equal(log.s, traj.s)
    assert [(s.t, s.source, s.target) for s in log.switches] == [(s.t, s.source, s.target) for s in traj.switches]


@pytest.mark.parametrize("kind", ["pd_gravity", "super_twisting", "switching_tuning", "composite_adaptive",
                                  "concurrent_learning"])
def test_a_compiled_baseline_replays_to_the_bit(kind):
    """The baselines' compiled samples run on a robot too: the UR5 through a pick-up at 1 s, 2 s."""
    from hsmc.study.compare import load_grid
    grid = load_grid("configs/compare/ur5.toml", settings=("simulation.duration=2.0",
                                                           "events=[{time = 1.0, theta = [3.0]}]"))
    sc = next(c.scenario for c in grid.cells if (c.controller, c.condition) == (kind, "ideal"))
    traj = sc.run()
    assert traj.path == "fast"
    rt = RealtimeController(sc)
    tau, log = _replay(rt, traj)
    assert np.array_equal(tau, traj.tau)
    assert np.array_equal(log.theta_hat, traj.theta_hat) and np.array_equal(log.candidate, traj.candidate)
    assert [(s.t, s.source, s.target) for s in log.switches] == [(s.t, s.source, s.target) for s in traj.switches]


def test_replay_with_noise_replays_what_the_controller_measured():
    """With measurement noise the loop's controller saw q + n_q: replaying the measured
    values (the noise redrawn from the config's seed) gives its torques to the bit;
    replaying the true state does not."""
    sc = Scenario.from_toml("configs/ur5_payload.toml").with_overrides(
        {"simulation.duration": 6.0, "events": [{"time": 5.0, "theta": [3.0]}], "simulation.noise.q": 1e-4,
         "simulation.noise.dq": 1e-3, "simulation.noise.seed": 3})
    traj = sc.run()
    comp = sc.components()
    nq, ndq = comp.noise.draw(comp.timing.n_samples, comp.robot.n)
    rt = RealtimeController(sc)
    tau, _ = _replay(rt, traj, traj.q + nq, traj.dq + ndq)
    assert np.array_equal(tau, traj.tau)
    tau_true, _ = _replay(rt, traj)
    assert not np.array_equal(tau_true, traj.tau)


def test_measured_torque_feeds_the_monitor():
    """tau_measured replaces the commanded torque in the measured criterion's monitor: the
    torque applied over the last period (the simulator's) gives the same run to the bit,
    a biased measurement another one."""
    sc = Scenario.from_toml("configs/ur5_payload.toml").with_overrides(
        {"simulation.duration": 7.0, "events": [{"time": 5.0, "theta": [3.0]}]})
    traj = sc.run()
    rt = RealtimeController(sc)
    applied = np.vstack([np.zeros((1, traj.tau.shape[1])), traj.tau[:-1]])
    tau, _ = _replay(rt, traj, tau_measured=applied)
    assert np.array_equal(tau, traj.tau)
    biased = applied + np.array([0.0, 2.0, 1.0, 0.0, 0.0, 0.0])
    tau_b, log_b = _replay(rt, traj, tau_measured=biased)
    assert not np.array_equal(tau_b, traj.tau)
    assert not np.array_equal(log_b.candidate, traj.candidate)


def test_controllers_that_need_the_plant_are_refused_in_one_line():
    for config, what in (("configs/ur5_payload_oracle.toml", "oracle"), ("configs/fig1_alg1.toml", None)):
        sc = Scenario.from_toml(config)
        if sc.components().controller.requires_plant_truth:
            with pytest.raises(ValueError, match="cannot run on a robot") as exc:
                RealtimeController(sc)
            assert "\n" not in str(exc.value)
    from hsmc import ComputedTorque, TwoLinkPlanar
    from hsmc.sim.references import Sinusoid
    ct = ComputedTorque(TwoLinkPlanar())
    with pytest.raises(ValueError, match="ComputedTorque has no compiled control sample"):
        RealtimeController(ct, reference=Sinusoid(), period=0.001, duration=1.0)


def test_a_step_allocates_nothing_after_reset():
    """The compiled step creates no array: numba's runtime counts one allocation per call
    for each of the three array arguments (the record that wraps a NumPy array while it is
    borrowed, freed at return) and nothing else; the torque is the controller's own buffer
    (or ``out``); and nothing stays allocated from step to step."""
    from numba.core.runtime import _nrt_python, rtsys
    sc = Scenario.from_toml("configs/ur5_payload.toml")
    rt = RealtimeController(sc, log_samples=100)
    comp = sc.components()
    q, dq = comp.q0.copy(), comp.dq0.copy()
    out = np.empty(6)
    times = [k * rt.period for k in range(2100)]
    rt.reset(q, dq)
    for k in range(50):  # warm
        rt.step(times[k], q, dq, out=out)
    was = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        a0 = rtsys.get_allocation_stats()
        tracemalloc.start()
        c0, _ = tracemalloc.get_traced_memory()
        for k in range(50, 2050):
            assert rt.step(times[k], q, dq, out=out) is out
        c1, _ = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        a1 = rtsys.get_allocation_stats()
    finally:
        if not was:
            _nrt_python.memsys_disable_stats()
    assert a1.alloc - a0.alloc == 3 * 2000 and a1.free - a0.free == 3 * 2000
    assert rt.step(times[2050], q, dq) is rt.step(times[2051], q, dq)
    assert c1 - c0 < 2000, f"{c1 - c0} bytes kept over 2000 steps"
    # a list instead of an array is converted: that does allocate (and still works)
    assert np.all(np.isfinite(rt.step(times[2052], list(q), list(dq))))


@pytest.mark.parametrize("kind", ["composite_adaptive", "concurrent_learning", "switching_tuning", "super_twisting",
                                  "pd_gravity"])
def test_a_baselines_step_allocates_nothing_after_reset(kind):
    """The same for each baseline's compiled sample (control._baselines contract 6: p = 1 on
    the UR5), through a pick-up, with the concurrent learner's stack filling and full."""
    from numba.core.runtime import _nrt_python, rtsys
    from hsmc.study.compare import load_grid
    grid = load_grid("configs/compare/ur5.toml")
    sc = next(c.scenario for c in grid.cells if (c.controller, c.condition) == (kind, "ideal"))
    rt = RealtimeController(sc, log_samples=100)
    comp = sc.components()
    q, dq = comp.q0.copy(), comp.dq0.copy()
    out = np.empty(6)
    rt.reset(q, dq)
    rng = np.random.default_rng(0)
    was = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        a0 = rtsys.get_allocation_stats()
        for k in range(3000):  # the measured state moves, so the laws' branches run
            rt.step(k * rt.period, q + 0.01 * rng.standard_normal(6), dq + 0.1 * rng.standard_normal(6), out=out)
        a1 = rtsys.get_allocation_stats()
    finally:
        if not was:
            _nrt_python.memsys_disable_stats()
    assert a1.alloc - a0.alloc == 3 * 3000 and a1.free - a0.free == 3 * 3000, (a1.alloc - a0.alloc) / 3000
    if kind == "concurrent_learning":
        assert rt._X.base.count[0] == rt._X.base.stack_y.shape[0]  # the stack filled: the full-stack branch ran


def test_log_saves_the_trajectory_columns_and_a_record(tmp_path):
    sc = Scenario.from_toml("configs/fig3_alg2.toml").with_overrides(
        {"simulation.duration": 2.0, "events": [], "metrics.windows": {}})
    traj = sc.run()
    rt = RealtimeController(sc, log_samples=500)
    _replay(rt, traj)
    path, side = rt.save(tmp_path / "run.csv")
    head = path.read_text().splitlines()
    assert head[0].split(",") == csv_columns(2, 2) and len(head) == 501  # the last 500 samples
    import json
    rec = json.loads(side.read_text())
    assert rec["rows"] == 500 and rec["counters"]["steps"] == 2000 and rec["tripped"] == "none"
    last = rt.log.trajectory()
    assert np.array_equal(last.t, traj.t[-500:]) and np.array_equal(last.tau, traj.tau[-500:])
    assert np.all(np.isnan(last.theta))  # the plant's parameters: unknown on a robot
    p2, _ = rt.save(tmp_path / "run.parquet")
    import pandas as pd
    df = pd.read_parquet(p2)
    assert list(df.columns) == csv_columns(2, 2) and len(df) == 500
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.csv", "run.csv.json", "run.parquet",
                                                          "run.parquet.json"]


def test_bad_input_is_one_line():
    sc = Scenario.from_toml("configs/fig3_alg2.toml")
    rt = RealtimeController(sc)
    with pytest.raises(RuntimeError, match="reset"):
        rt.step(0.0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="q must have 2 values"):
        rt.reset(np.zeros(3), np.zeros(2))
    rt.reset(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="dq must have 2 values"):
        rt.step(0.0, np.zeros(2), np.zeros(3))


def test_the_benchmark_of_the_step_runs_in_quick_mode():
    """``hsmc bench``'s rows for the real-time step (quick: 2 s paced); the numbers are the
    benchmark's business, not a test's: only that they are measured and carry the targets."""
    from hsmc import bench
    rows = []
    bench._deploy_step(rows, lambda msg: None, True, 1)
    by = {r["name"]: r for r in rows}
    assert all(np.isfinite(r["value"]) and r["value"] > 0 for r in rows)
    p99 = [r for n, r in by.items() if n.startswith("deploy step p99 (")]
    assert len(p99) == 2 and all(r["target"] == 20.0 and r["meets"] in (True, False) for r in p99)
    assert any(n.startswith("deploy step cost: RealtimeController.step") for n in by)
