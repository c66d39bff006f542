"""Issue 15, "your own arm, trusted": the shipped defaults, gains that fit coupled arms, runs
you can reproduce, and the habits a user expects (``--set``, ``--baseline``, scalars, one
line for a kind change, candidates with units, output suffixes, lazy imports).

Runs are shortened (events moved earlier) as in tests/test_robots.py.
"""

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.study.build import apparent_inertia, design_model, gain_warnings, inertia_scale

CONFIGS = Path(hsmc.__file__).parent / "configs"
SHORT = {"simulation.duration": 2.0,
         "events": [{"time": 0.5, "theta": [3.0]}, {"time": 1.2, "theta": [1.0]}],
         "metrics.windows": {"after_pickup": [0.8, 1.2], "after_drop": [1.5, 2.0]}}


def cli(*args, cwd=None):
    from helpers import run_cli  # `hsmc ARGS` in this process, as a subprocess would report it
    return run_cli(args, timeout=600, cwd=cwd)


def _toml(name):
    return tomllib.loads((CONFIGS / f"{name}.toml").read_text())


# ----------------------------------------------------------------------------- defaults that work

def test_shipped_real_arm_configs_use_the_criterion_that_works():
    """ur5_payload, panda_payload and the MuJoCo variant re-evaluate (the criterion that
    decides on real arms); the paper's criterion keeps its *_paper configs; the paper's
    figures stay the paper's; fig3.toml (a copy of fig3_alg2.toml) is gone."""
    for name in ("ur5_payload", "panda_payload", "ur5_payload_mujoco", "xarm7_payload"):
        assert _toml(name)["controller"]["supervisor"]["reevaluate"] is True, name
    for name in ("ur5_payload_paper", "panda_payload_paper", "fig1_alg1", "fig1_alg2", "fig2_alg2", "fig3_alg2"):
        assert not _toml(name)["controller"]["supervisor"].get("reevaluate", False), name
        assert _toml(name)["name"] == name
    assert not (CONFIGS / "fig3.toml").exists() and not (CONFIGS / "ur5_payload_reeval.toml").exists()
    tracked = subprocess.run(["git", "ls-files"], capture_output=True, text=True,
                             cwd=Path(hsmc.__file__).parents[2]).stdout.split()
    if tracked:  # a git checkout
        assert "MUJOCO_LOG.TXT" not in tracked


def test_example_list_says_what_each_example_shows():
    res = cli("example", "--list")
    assert res.returncode == 0, res.stderr
    lines = {ln.split()[0]: ln for ln in res.stdout.splitlines() if ln.strip()}
    assert set(lines) == {p.stem for p in CONFIGS.glob("*.toml")}
    assert "re-evaluation" in lines["ur5_payload"] and "paper's measured criterion" in lines["ur5_payload_paper"]
    assert all(len(ln.split()) > 3 for ln in lines.values())


@pytest.mark.parametrize("robot, shorter, factor", [("ur5", SHORT, 1.5), ("panda", SHORT, 1.5), ("xarm7", {}, 3.0)])
def test_the_default_config_beats_its_baseline_after_each_jump(robot, shorter, factor):
    """The shipped default (re-evaluation) ends each jump's window below adaptive SMC with the
    same gains (Scenario.baseline, which keeps the base controller's gains), on the UR5, the
    Panda and a third arm of example-robot-data (the xArm7, its coupled joints warned about).
    The xArm7's own transient lasts longer than SHORT's first jump, so it runs its whole 20 s
    (measured: 6.1x after the pick-up, 25.9x after the drop).  (The paper's criterion on the
    full 20 s runs: docs/robots.md.)"""
    sc = hsmc.Scenario.from_toml(CONFIGS / f"{robot}_payload.toml").with_overrides(shorter)
    base = sc.baseline()
    assert base.config.controller.kind == "adaptive_smc" and base.name == f"{robot}_payload_baseline"
    for name in ("lam", "kd", "k", "phi", "gamma", "lower", "upper", "delta", "theta_hat0"):
        np.testing.assert_array_equal(getattr(base.components().controller, name),
                                      getattr(sc.components().controller.base, name))
    m, mb = sc.metrics(sc.run()), base.metrics(base.run())
    for w in ("after_pickup", "after_drop"):
        assert mb["windows"][w]["rms_error"] > factor * m["windows"][w]["rms_error"], (robot, w)



@pytest.mark.slow
def test_run_baseline_prints_the_ratio_per_window_and_says_when_the_hybrid_is_worse(tmp_path):
    cfg = tmp_path / "ur5.toml"
    cfg.write_text((CONFIGS / "ur5_payload.toml").read_text())
    sets = ["--set", "simulation.duration=2.0", "--set", "events.0.time=0.5", "--set", "events.1.time=1.2",
            "--set", "metrics.windows={after_pickup = [0.8, 1.2], after_drop = [1.5, 2.0]}"]
    res = cli("run", cfg, "--out", tmp_path / "good", "--baseline", *sets)
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "good" / "metrics.json").read_text())
    rows = {r["window"]: r for r in m["baseline"]["windows"]}
    assert set(rows) == {"whole run", "after_pickup", "after_drop"} and m["baseline"]["worse_in"] == []
    assert rows["after_pickup"]["ratio"] > 1.5 and "baseline / hybrid" in res.stdout
    assert (tmp_path / "good" / "baseline" / "metrics.json").is_file()
    # a hybrid controller held on wrong fixed candidates (4 .. 5 kg by the oracle, no adaptation) ends worse
    # after the drop to 1 kg: one line says so
    bad = cli("run", cfg, "--out", tmp_path / "bad", "--baseline", *sets, "--set", "controller.adapt=false",
              "--set", "controller.candidates.lower=4.0", "--set", "controller.candidates.upper=5.0",
              "--set", "controller.criterion.kind=oracle", "--set", "controller.supervisor.reevaluate=false")
    assert bad.returncode == 0, bad.stderr
    worse = [ln for ln in bad.stderr.splitlines() if "ends worse than its baseline" in ln]
    assert worse and "after_drop" in " ".join(worse)
    assert json.loads((tmp_path / "bad" / "metrics.json").read_text())["baseline"]["worse_in"]
    res = cli("run", CONFIGS / "fig2_asmc.toml", "--out", tmp_path / "x", "--baseline")
    assert res.returncode == 2 and "hybrid" in res.stderr and not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- gains

def test_scaled_gains_use_the_apparent_inertia_so_each_joint_decays_at_kd():
    """diag(M^-1 K_d) = kd exactly with K_d = kd / (M^-1)_jj; with M_jj scaling it is kd M_jj (M^-1)_jj,
    above kd on every coupled joint of the UR5 (up to 2.5x)."""
    sc = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml")
    comp = sc.components()
    robot, ctrl = comp.robot, comp.controller
    m = robot.mass_matrix(comp.q0, [0.0])
    np.testing.assert_allclose(np.diag(np.linalg.inv(m) @ np.diag(ctrl.base.kd)), 20.0, rtol=1e-12)
    np.testing.assert_allclose(ctrl.base.kd, 20.0 * inertia_scale(robot, comp.q0, [0.0]), rtol=1e-15)
    old = np.diag(np.linalg.inv(m) @ np.diag(20.0 * np.diag(m))) / 20.0
    assert old.max() > 2.0 and np.all(old >= 1.0 - 1e-12)
    # the fastest mode is bounded by n kd with the apparent inertia (D^1/2 M^-1 D^1/2 has a unit diagonal)
    assert np.abs(np.linalg.eigvals(np.linalg.inv(m) @ np.diag(ctrl.base.kd))).max() <= 6 * 20.0


def test_scaled_gains_never_zero_and_say_which_model_they_use():
    """theta_hat0 = 0 on the paper's arm gives M(q0) = 0: the gains are scaled with Omega's
    upper corner instead (never K_d = K = 0), and the warning says so."""
    data = tomllib.loads((CONFIGS / "fig3_alg2.toml").read_text())
    data["controller"]["gains"] = "scaled"
    data["controller"]["theta_hat0"] = [0.0, 0.0]
    sc = hsmc.Scenario.from_dict(data)
    ctrl = sc.components().controller
    assert np.all(ctrl.base.kd > 0) and np.all(ctrl.base.k > 0) and np.all(np.isfinite(ctrl.base.kd))
    m, theta, why = design_model(ctrl.model, [2.0, 2.0], [0.0, 0.0], upper=np.array([10.0, 10.0]))
    assert theta.tolist() == [10.0, 10.0] and "initial estimate" in why
    np.testing.assert_allclose(ctrl.base.kd, 15.0 * apparent_inertia(m))
    assert any("largest model of Omega" in w for w in sc.warnings())
    given = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml")
    assert not any("gains" in w for w in given.warnings())  # "given" gains: nothing is scaled


def test_the_third_arm_s_coupled_joints_are_warned_about_by_name():
    """xarm7_payload's q0 leaves joints 1 and 3 nearly coaxial: the warning names both."""
    lines = hsmc.Scenario.from_toml(CONFIGS / "xarm7_payload.toml").warnings()
    coupled = [ln for ln in lines if "strongly coupled" in ln]
    assert len(coupled) == 2 and "'joint1'" in coupled[0] and "'joint3'" in coupled[0], lines


def test_a_gain_design_too_fast_for_the_control_period_is_named():
    sc = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml").with_overrides({"controller.kd": 2.0e5})
    (w,) = [w for w in sc.warnings() if "too fast" in w]
    assert w.startswith("controller.kd:") and ("'q1'" in w or "'q2'" in w)
    ok = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml")
    assert not [w for w in ok.warnings() if "too fast" in w]
    res = cli("validate", CONFIGS / "fig3_alg2.toml", "--set", "controller.kd=2.0e5")
    assert res.returncode == 0 and "warning: controller.kd: the gain design is too fast" in res.stderr


def test_strongly_coupled_joints_are_named():
    """Two joints whose inertias are nearly dependent (M_jj (M^-1)_jj large) are named."""
    robot = hsmc.TwoLinkPlanar()
    # theta = (m1 l^2, m2 l^2) with a light first link: at q2 = 0 the joints move nearly as one
    lines = gain_warnings(robot, [0.0, 0.0], [0.05, 8.0], [20.0, 20.0], 1e-3)
    assert any("strongly coupled" in w and "'q1'" in w and "'q2'" in w for w in lines), lines
    assert not any("strongly coupled" in w for w in gain_warnings(robot, [0.0, 2.0], [8.0, 8.0], [20.0, 20.0], 1e-3))


# ----------------------------------------------------------------------------- reproducible runs

def test_a_run_folder_holds_its_config_versions_and_file_hashes_and_reproduces(tmp_path):
    ref = tmp_path / "ref.csv"
    t = np.linspace(0.0, 1.0, 101)
    ref.write_text("t,q1,q2\n" + "\n".join(f"{a:.3f},{np.sin(a):.6f},{np.cos(a):.6f}" for a in t) + "\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text((CONFIGS / "fig2_asmc.toml").read_text() + '\n')
    res = cli("run", cfg, "--out", tmp_path / "a", "--set", "simulation.duration=1.0",
              "--set", 'reference={kind = "sampled", file = "ref.csv"}')
    assert res.returncode == 0, res.stderr
    prov = json.loads((tmp_path / "a" / "provenance.json").read_text())
    assert prov["versions"]["hsmc"] == hsmc.__version__ and "numpy" in prov["versions"]
    (f,) = [f for f in prov["files"] if f["role"] == "reference"]
    assert f["path"] == str(ref.resolve()) and len(f["sha256"]) == 64
    assert prov["set"] == ["simulation.duration=1.0", 'reference={kind = "sampled", file = "ref.csv"}']
    saved = tomllib.loads((tmp_path / "a" / "config.toml").read_text())
    assert saved["reference"]["file"] == str(ref.resolve()) and saved["simulation"]["duration"] == 1.0
    again = cli("run", tmp_path / "a" / "config.toml", "--out", tmp_path / "b")  # from the folder alone
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "a" / "trajectory.csv").read_bytes() == (tmp_path / "b" / "trajectory.csv").read_bytes()
    rep = cli("report", tmp_path / "a")
    assert rep.returncode == 0, rep.stderr
    html = (tmp_path / "a" / "report.html").read_text()
    assert "records no config" not in html and "provenance.json" in html and f["sha256"][:16] in html
    assert "unchanged" in html
    ref.write_text(ref.read_text() + "1.01,0.85,0.53\n")
    cli("report", tmp_path / "a")
    assert "CHANGED since the run" in (tmp_path / "a" / "report.html").read_text()


def test_a_sweep_recomputes_its_runs_when_the_robot_file_changes(tmp_path):
    """The run id hashes every file the config names, the URDF included: after the URDF is
    edited, a rerun recomputes every run (before: 14 of 20 records of the old robot reused)."""
    import example_robot_data

    from hsmc.study.batch import run_id
    urdf = Path(example_robot_data.load("ur5").urdf)
    (tmp_path / "arm.urdf").write_text(urdf.read_text())
    data = {"plant": {"robot": {"urdf": "arm.urdf"}}, "controller": {"kind": "adaptive_smc", "lower": 0.0,
                                                                     "upper": 5.0, "gamma": 0.0},
            "simulation": {"duration": 0.05}, "reference": {"kind": "sinusoid", "amplitude": 0.1}}
    a = hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    before = run_id(a)
    text = (tmp_path / "arm.urdf").read_text()
    (tmp_path / "arm.urdf").write_text(text.replace('<mass value="3.7"/>', '<mass value="3.8"/>', 1))
    assert (tmp_path / "arm.urdf").read_text() != text
    assert run_id(hsmc.Scenario.from_dict(data, base_dir=tmp_path)) != before


def test_foreign_and_repeated_records_are_read_the_same_way_everywhere(tmp_path):
    """sweep.jsonl with a record of another sweep and a repeated index: the tables (ids),
    hsmc plot and hsmc report (no ids) take the same record per run."""
    from hsmc.study.batch import select_records
    from hsmc.study.sweep_plots import load_sweep
    (tmp_path / "sweep.json").write_text(json.dumps({"identity": {}, "hash": "mine"}))

    def rec(i, rid, rms, tag="mine"):
        r = {"index": i, "id": rid, "status": "ok", "error": None, "path": "fast", "x": {"a": float(i)},
             "metrics": {"rms_error": rms, "status": "ok"}}
        return json.dumps(r if tag is None else {"sweep": tag, **r})
    lines = [rec(0, "a0", 1.0), rec(1, "old1", 2.0), rec(1, "b1", 3.0), rec(0, "x", 9.0, tag="theirs"),
             rec(2, "c2", 4.0), rec(1, "b1", 5.0), "{not json"]
    (tmp_path / "sweep.jsonl").write_text("\n".join(lines) + "\n")
    ids = ["a0", "b1", "c2"]
    with_ids = [r["metrics"]["rms_error"] for r in select_records(tmp_path / "sweep.jsonl", ids, "mine")]
    without = [r["metrics"]["rms_error"] for r in select_records(tmp_path / "sweep.jsonl", None, "mine")]
    assert with_ids == without == [1.0, 3.0, 4.0]
    data = load_sweep(tmp_path)
    np.testing.assert_array_equal(data.columns["m.rms_error"], [1.0, 3.0, 4.0])
    assert any("skipped" in n for n in data.notes)


# ----------------------------------------------------------------------------- habits

def test_scalars_broadcast_for_the_plant_and_event_vectors():
    data = tomllib.loads((CONFIGS / "fig3_alg2.toml").read_text())
    data["plant"].update(dq0=0.0, theta=8.0, q0=2.0)
    data["events"] = [{"time": 12.0, "theta": 4.0}, {"time": 30.0, "theta": 2.0}]
    sc = hsmc.Scenario.from_dict(data)
    d = sc.to_dict()
    assert (d["plant"]["dq0"], d["plant"]["theta"], d["plant"]["q0"]) == ([0.0, 0.0], [8.0, 8.0], [2.0, 2.0])
    assert [ev["theta"] for ev in d["events"]] == [[4.0, 4.0], [2.0, 2.0]]
    ref = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml")
    assert d == ref.to_dict()


def test_a_kind_change_that_leaves_another_kind_s_tables_is_one_line_naming_them_all():
    res = cli("validate", CONFIGS / "ur5_payload.toml", "--set", "controller.kind=adaptive_smc")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    line = res.stderr.strip()
    assert "controller.kind" in line and all(k in line for k in ("candidates", "supervisor", "criterion"))
    assert "'hybrid'" in line


@pytest.mark.parametrize("setting, fragment", [("plant.theta", "KEY=VALUE"), ("=3", "KEY=VALUE"),
                                               ("plant.theta=", "needs a value"),
                                               ("events.9.time=1.0", "index it with 0 .. 1"),
                                               ("plant.theta=[1, ", "not a TOML value"),
                                               ("plant.nope=1.0", "plant.nope: unknown key")])
def test_bad_set_is_one_line_naming_it(setting, fragment):
    res = cli("validate", CONFIGS / "fig3_alg2.toml", "--set", setting)
    assert res.returncode == 2 and fragment in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_set_on_sweep_changes_the_base(tmp_path):
    res = cli("sweep", CONFIGS / "fig2_asmc.toml", "--vary", "plant.theta=uniform:4:6", "--runs", "2",
              "--out", tmp_path / "s", "--set", "simulation.duration=0.5")
    assert res.returncode == 0, res.stderr
    ident = json.loads((tmp_path / "s" / "sweep.json").read_text())["identity"]
    assert ident["base"]["simulation"]["duration"] == 0.5


def test_the_console_the_metrics_and_the_plot_count_the_same_resets(tmp_path):
    res = cli("run", CONFIGS / "fig3_alg2.toml", "--out", tmp_path / "r", "--set", "simulation.duration=16.0",
              "--set", "events=[{time = 12.0, theta = [4.0, 4.0]}]", "--set", "metrics.windows={}")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["resets"] == len(m["switch_log"]) and m["resets"] >= 2
    assert "resets" in res.stdout and "switches" not in res.stdout
    # the final candidate with its parameters and units
    assert m["final_candidate_label"].startswith(f"{m['final_candidate']} (theta = ")
    assert "kg·m²" in m["final_candidate_label"]


def test_candidates_are_shown_with_their_values_and_units():
    sc = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml")
    assert sc.candidate_label(5) == "5 (payload_mass = 1 kg)"
    assert sc.candidate_label(0) == "0 (initial estimate: payload_mass = 0 kg)"
    assert hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml").candidate_label(37) == "37 (theta = 8, 8 kg·m²)"


def test_sweep_axes_and_metrics_carry_units(tmp_path):
    res = cli("sweep", CONFIGS / "fig2_asmc.toml", "--vary", "plant.theta=uniform:4:6", "--runs", "3",
              "--out", tmp_path / "s", "--set", "simulation.duration=0.5")
    assert res.returncode == 0, res.stderr
    from hsmc.study.sweep_plots import plot_sweep
    fig = plot_sweep(tmp_path / "s", "plant.theta.0", metric="rms_error")
    assert fig.axes[0].get_xlabel() == "plant.theta.0 [kg·m²]" and fig.axes[0].get_ylabel() == "rms_error [rad]"


def test_the_sweep_report_plots_the_config_s_first_window(tmp_path):
    res = cli("sweep", CONFIGS / "fig3_asmc.toml", "--vary", "plant.theta=uniform:4:6", "--runs", "3",
              "--out", tmp_path / "s", "--set", "simulation.duration=17.0", "--set", "events.1.time=16.5")
    assert res.returncode == 0, res.stderr
    from hsmc.report import _default_metric
    from hsmc.study.sweep_plots import load_sweep
    assert _default_metric(load_sweep(tmp_path / "s")) == "windows.before_jump.rms_error"  # the first window


@pytest.mark.parametrize("cmd, out, fragment", [("plot", "o.txt", ".png, .svg, .pdf"), ("report", "r.txt", ".html")])
def test_output_suffixes_are_checked(tmp_path, cmd, out, fragment):
    res = cli("sweep", CONFIGS / "fig2_asmc.toml", "--vary", "plant.theta=uniform:4:6", "--runs", "2",
              "--out", tmp_path / "s", "--set", "simulation.duration=0.2")
    assert res.returncode == 0, res.stderr
    args = ["--x", "plant.theta.0"] if cmd == "plot" else []
    res = cli(cmd, tmp_path / "s", *args, "--out", tmp_path / out)
    assert res.returncode == 2 and fragment in res.stderr and not (tmp_path / out).exists()


def test_an_unwritable_out_is_one_line(tmp_path):
    for cmd in (["run", CONFIGS / "fig2_asmc.toml"], ["example", "fig2_asmc"]):
        res = cli(*cmd, "--out", "/proc/hsmc_cannot_be_here")
        assert res.returncode == 2 and "--out" in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


def test_the_cli_imports_lazily():
    """hsmc --help and the config layer import neither numba nor matplotlib nor scipy."""
    code = ("import sys, hsmc.cli, hsmc.study.config; "
            "print(sorted(m for m in ('numba', 'matplotlib', 'scipy', 'pinocchio') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr
    code = "import hsmc, sys; hsmc.Scenario; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "True"  # a public name still works, and brings the engine


def test_non_finite_q0_is_a_value_error_naming_it():
    robot = hsmc.TwoLinkPlanar()
    ctrl = hsmc.AdaptiveSMC(robot)
    timing = hsmc.Timing(0.01, 1e-3, 1e-3)
    for name, q0, dq0 in (("q0", [np.nan, 0.0], [0.0, 0.0]), ("dq0", [0.0, 0.0], [0.0, np.inf])):
        for run in (hsmc.simulate, _fast):
            with pytest.raises(ValueError, match=name):
                run(robot, [8.0, 8.0], q0, dq0, hsmc.PrefilteredSquareWave(), ctrl, timing)


def _fast(robot, theta, q0, dq0, ref, ctrl, timing):
    from hsmc.sim.compiled import simulate_fast
    from hsmc.study import Components
    return simulate_fast(Components(robot, np.asarray(theta, float), np.asarray(q0, float), np.asarray(dq0, float),
                                    ref, ctrl, timing, (), 1e3))


def test_the_urdf_effort_limits_are_the_default_torque_limit():
    """A URDF arm's effort limits saturate the built-in controllers' torque when the config
    gives no tau_max: talos_arm with a 3 kg payload needs more than its joint 1's 22.3 N m;
    by default the torque stays within every effort limit (no torque violation counted);
    with tau_max given beyond them it is exceeded, and counted."""
    q0 = [0.8, 0.4, -1.0, 0.0, 0.0, 0.0, -0.5]
    over = {"plant.robot": {"example": "talos_arm"}, "plant.q0": q0, "reference.offset": q0,
            "plant.theta": [3.0], "simulation.duration": 1.0, "events": [], "metrics.windows": {}}
    sc = hsmc.Scenario.from_toml(CONFIGS / "xarm7_payload.toml").with_overrides(over)
    effort = np.asarray(sc.components().robot.limits.effort)
    np.testing.assert_array_equal(sc.components().controller.base.tau_max, effort)
    m = sc.metrics(sc.run(raise_on_divergence=False))
    assert np.all(np.asarray(m["peak_torque_per_joint"]) <= effort + 1e-12)
    assert m["limit_violations"]["torque"]["samples"] == 0
    free = sc.with_overrides({"controller.tau_max": 1000.0})
    mf = free.metrics(free.run(raise_on_divergence=False))
    assert mf["peak_torque_per_joint"][0] > effort[0] and mf["limit_violations"]["torque"]["samples"] > 0
    # the paper's arm has no limits: no saturation unless the config gives one
    assert np.all(np.isinf(hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml").components().controller.base.tau_max))
