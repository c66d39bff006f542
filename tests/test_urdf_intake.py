"""Issue 15, items 2 and 3: a URDF intake that models the arm or refuses it in one line
naming the link or joint, and joint limits read from the URDF.

* every refusal through the Python API (``make_robot`` / ``Scenario.from_dict``: a
  RobotSpecError / ConfigError with the field and the link or joint named) and through
  ``hsmc validate`` (exit 2, one line on stderr, no traceback, no urdfdom lines);
* continuous joints: rnea/crba/aba agree with Pinocchio (through cos/sin) to 1e-10, and the
  arm runs on the compiled loop and on MuJoCo (a hinge);
* robots of example-robot-data by name; a branching one refused naming the joint;
* ``robot.limits`` from the URDF: q0 beyond a UR5 limit is exit 2 naming the joint in
  validate and run; "warn" gives a warning line; metrics.json counts the violations.

Runs are 0.05 s long on the loop specialisations the other URDF tests use.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.models.catalog import RobotSpecError, make_robot

pin = pytest.importorskip("pinocchio")



# ----------------------------------------------------------------------------- tiny URDFs
def _link(name, mass="1.0", xyz="0 0 0.1", ixx="0.01", iyy="0.01", izz="0.01"):
    return (f'<link name="{name}"><inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial></link>')


def _joint(name, parent, child, kind="revolute", axis="0 0 1", mimic=None):
    lim = ('<limit velocity="4" effort="40"/>' if kind == "continuous" else
           '<limit lower="-2" upper="2" velocity="3" effort="50"/>')
    mim = f'<mimic joint="{mimic}"/>' if mimic else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0.05 0.02 0.2" rpy="0.1 0.2 0.3"/><axis xyz="{axis}"/>{lim}{mim}</joint>')


def arm3(kinds=("revolute",) * 3, mimic3=False, **links):
    """base -> l1 -> l2 -> l3 on joints j1 (about z), j2 (y), j3 (x); ``links``: l2 = dict(mass="nan")."""
    parts = [_link("base")] + [_link(f"l{i}", **links.get(f"l{i}", {})) for i in (1, 2, 3)]
    axes = ("0 0 1", "0 1 0", "1 0 0")
    joints = [_joint(f"j{i}", "base" if i == 1 else f"l{i - 1}", f"l{i}", kinds[i - 1], axes[i - 1],
                     mimic="j2" if (mimic3 and i == 3) else None) for i in (1, 2, 3)]
    return '<?xml version="1.0"?><robot name="arm">' + "".join(parts) + "".join(joints) + "</robot>"


FIXED_ONLY = ('<?xml version="1.0"?><robot name="arm">' + _link("a") + _link("b") +
              '<joint name="weld" type="fixed"><parent link="a"/><child link="b"/></joint></robot>')
BAD_JOINT = ('<?xml version="1.0"?><robot name="arm">' + _link("a") + _link("b") +
             '<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint></robot>')  # no <limit>


def _config(tmp_path, robot, **plant):
    return {"plant": {"robot": robot, **plant},
            "controller": {"kind": "adaptive_smc", "lower": 0.0, "upper": 5.0, "gamma": 0.0},
            "simulation": {"duration": 0.05}, "reference": {"kind": "sinusoid", "amplitude": 0.1}}


def _write_config(tmp_path, data) -> Path:
    def val(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        return json.dumps(v)
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {val(v)}" for k, v in table.items()]
    path = tmp_path / "arm.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def cli(*args, cwd=None):
    from helpers import run_cli  # `hsmc ARGS` in this process, as a subprocess would report it
    return run_cli(args, timeout=300, cwd=cwd)


def assert_one_line(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "urdf_parser" not in proc.stderr, proc.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])


# ----------------------------------------------------------------------------- refusals
REFUSALS = {
    # name: (URDF text, joints, field, fragments of the message)
    "nan_mass": (arm3(l2=dict(mass="nan")), None, "robot.urdf", ("link 'l2'", "<mass value> is not finite")),
    "inf_inertia": (arm3(l2=dict(ixx="inf")), None, "robot.urdf", ("link 'l2'", "<inertia ixx> is not finite")),
    "nan_origin": (arm3(l3=dict(xyz="nan 0 0")), None, "robot.urdf", ("link 'l3'", "origin xyz> is not finite")),
    "negative_mass": (arm3(l2=dict(mass="-1")), None, "robot.urdf", ("link 'l2'", "negative mass")),
    "not_psd": (arm3(l1=dict(ixx="-0.01")), None, "robot.urdf", ("link 'l1'", "not positive semi-definite")),
    "triangle": (arm3(l2=dict(izz="0.05")), None, "robot.urdf", ("link 'l2'", "triangle inequality")),
    "massless_tip": (arm3(l3=dict(mass="0", ixx="0", iyy="0", izz="0")), None, "robot.urdf",
                     ("link 'l3'", "joint 'j3'", "M(q) is singular")),
    "urdfdom_error": (BAD_JOINT, None, "robot.urdf", ("not a URDF Pinocchio can read", "does not specify limits")),
    "fixed_only": (FIXED_ONLY, None, "robot.urdf", ("no movable joint",)),
    "all_locked": (arm3(), [], "robot.joints", ("no movable joint",)),
    "out_of_order": (arm3(), ["j3", "j1"], "robot.joints", ("['j3', 'j1']", "['j1', 'j3']", "chain's order")),
    "duplicate": (arm3(), ["j1", "j1", "j2"], "robot.joints", ("joint 'j1' is named twice",)),
    "unknown": (arm3(), ["j1", "j9"], "robot.joints", ("no joint named 'j9'",)),
    "mimic": (arm3(mimic3=True), None, "robot.joints", ("joint 'j3' is a <mimic> joint",)),
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_a_refused_urdf_is_one_line_naming_the_link_or_joint(tmp_path, case):
    text, joints, field, fragments = REFUSALS[case]
    (tmp_path / "arm.urdf").write_text(text)
    robot = {"urdf": "arm.urdf"} if joints is None else {"urdf": "arm.urdf", "joints": joints}
    with pytest.raises(RobotSpecError) as err:
        make_robot(robot, base_dir=tmp_path)
    assert err.value.field == field
    for f in fragments:
        assert f in str(err.value), (f, str(err.value))
    with pytest.raises(hsmc.ConfigError) as cerr:
        hsmc.Scenario.from_dict(_config(tmp_path, robot), base_dir=tmp_path)
    assert cerr.value.field == f"plant.{field}"
    assert_one_line(cli("validate", _write_config(tmp_path, _config(tmp_path, robot))), f"plant.{field}", *fragments)


def test_a_bad_inertial_on_a_link_welded_to_the_base_is_let_through(tmp_path):
    """A link fixed to the base does not move, so it does not enter the dynamics (tiago's antenna)."""
    weld = '<joint name="weld" type="fixed"><parent link="base"/><child link="antenna"/></joint></robot>'
    text = arm3().replace("</robot>", _link("antenna", ixx="-0.01") + weld)
    (tmp_path / "arm.urdf").write_text(text)
    assert make_robot({"urdf": "arm.urdf"}, base_dir=tmp_path).n == 3
    moving = arm3().replace("</robot>", _link("tool", ixx="-0.01") +
                            '<joint name="weld" type="fixed"><parent link="l3"/><child link="tool"/></joint></robot>')
    (tmp_path / "arm.urdf").write_text(moving)
    with pytest.raises(RobotSpecError, match="link 'tool'"):
        make_robot({"urdf": "arm.urdf"}, base_dir=tmp_path)


def test_a_floating_base_is_refused_naming_the_joint():
    with pytest.raises(RobotSpecError) as err:
        make_robot({"example": "so100"})
    assert err.value.field == "robot.joints" and "joint 'root_joint' is a free-flyer" in str(err.value)


def test_mimic_joint_locked_through_joints_loads(tmp_path):
    (tmp_path / "arm.urdf").write_text(arm3(mimic3=True))
    robot = make_robot({"urdf": "arm.urdf", "joints": ["j1", "j2"]}, base_dir=tmp_path)
    assert robot.joint_names == ["j1", "j2"]


def test_a_refused_urdf_on_mujoco_is_the_same_line_not_a_traceback(tmp_path):
    (tmp_path / "arm.urdf").write_text(arm3(l2=dict(ixx="-0.01")))
    data = _config(tmp_path, {"urdf": "arm.urdf"}, engine="mujoco")
    proc = cli("run", _write_config(tmp_path, data), "--out", tmp_path / "out")
    assert_one_line(proc, "plant.robot.urdf", "link 'l2'", "not positive semi-definite")
    assert not (tmp_path / "out").exists()


def test_armature_is_modelled_and_agrees_with_pinocchio_and_mujoco():
    """talos_arm: armature 0.1 on six joints (Pinocchio's model.armature): M + diag(armature) in
    every kernel; Pinocchio's crba/rnea/aba include it; MuJoCo gets it as dof_armature."""
    chain = make_robot({"example": "talos_arm"})
    assert chain.armature.tolist() == [0.1] * 6 + [0.0] and chain.ints[6] == 1
    assert _pinocchio_error(chain) < 1e-10
    q, th = np.full(7, 0.3), chain.nominal_theta()
    x = np.arange(1.0, 8.0)
    W, w0 = chain.momentum_regressor(q, x)
    assert np.abs(W @ th + w0 - chain.mass_matrix(q, th) @ x).max() < 1e-12
    bare = pin.Model(chain.pinocchio_model)
    bare.armature[:] = 0.0
    from hsmc.models.serial_chain import SerialChain
    M0 = SerialChain.with_payload_mass(bare).mass_matrix(q, th)
    assert np.abs(chain.mass_matrix(q, th) - M0 - np.diag(chain.armature)).max() < 1e-14
    from hsmc.models.mujoco_plant import MujocoArm
    mj = MujocoArm(chain, urdf_path=chain.urdf_path)  # checks M and ddq against the chain (1e-8)
    assert mj.model.dof_armature.tolist() == chain.armature.tolist()
    assert np.abs(mj.mass_matrix(q, th) - chain.mass_matrix(q, th)).max() < 1e-12


def test_a_chain_without_armature_keeps_its_layout():
    chain = make_robot("ur5")
    assert chain.ints[6] == 0 and not chain.armature.any()
    assert chain.reals.shape == (6 + 25 * 6 + 10 * int(chain.ints[2]),)  # gravity, joints, pi0, blocks


def test_check_robot_fails_a_chain_with_a_negative_inertia(tmp_path):
    from hsmc.models.serial_chain import SerialChain, load_urdf
    from hsmc.testing import ConformanceError, check_robot

    (tmp_path / "arm.urdf").write_text(arm3())
    model = load_urdf(tmp_path / "arm.urdf")
    good = check_robot(SerialChain.from_pinocchio_all(model))
    assert "physical_inertias" in good.checks_run
    pi = model.inertias[2].toDynamicParameters().copy()
    pi[4] -= 0.05  # Ixx about the joint origin: below what the mass at its centre needs
    model.inertias[2] = pin.Inertia.FromDynamicParameters(pi)
    with pytest.raises(ConformanceError) as err:
        check_robot(SerialChain.from_pinocchio_all(model))
    line = [s for s in str(err.value).splitlines() if "physical_inertias" in s][0]
    assert "link 'l2'" in line and "not positive semi-definite" in line
    assert check_robot(hsmc.TwoLinkPlanar())["physical_inertias"].skipped.startswith("not a SerialChain")


@pytest.mark.parametrize("name", ["kinova", "talos_arm"])
def test_continuous_and_armature_chains_pass_check_robot(name):
    """The Robot contract on every kernel (the compiled ones too) with continuous joints (kinova)
    and armature (talos_arm, a known part y0 = armature * a even with every parameter uncertain)."""
    from hsmc.models.serial_chain import SerialChain
    from hsmc.testing import check_robot

    chain = make_robot({"example": name})
    report = check_robot(SerialChain.from_pinocchio_all(chain.pinocchio_model, name=name))
    assert report.passed and "physical_inertias" in report.checks_run and "compiled.forward" in report.checks_run
    assert report["slotine_li"].max_error < 1e-12 and report["forward_dynamics"].max_error < 1e-10


# ----------------------------------------------------------------------------- continuous joints
def _pinocchio_error(chain, seed=0, states=6):
    """The largest relative difference of rnea, crba and aba from Pinocchio's at random states."""
    theta = chain.nominal_theta()
    model = chain.to_pinocchio_model(theta)
    data = model.createData()
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(states):
        q, dq, a = rng.uniform(-np.pi, np.pi, chain.n), rng.standard_normal(chain.n), rng.standard_normal(chain.n)
        qp = chain.pinocchio_q(q)
        tau, tau_p = chain.inverse_dynamics(q, dq, a, theta), pin.rnea(model, data, qp, dq, a)
        M, Mp = chain.mass_matrix(q, theta), pin.crba(model, data, qp)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        f, fp = chain.forward_dynamics(q, dq, tau, theta), pin.aba(model, data, qp, dq, tau)
        for x, y in ((tau, tau_p), (M, Mp), (f, fp)):
            worst = max(worst, float(np.abs(x - y).max() / max(1.0, np.abs(y).max())))
    return worst


def test_continuous_joints_agree_with_pinocchio_through_cos_sin(tmp_path):
    (tmp_path / "arm.urdf").write_text(arm3(kinds=("continuous", "revolute", "continuous")))
    chain = make_robot({"urdf": "arm.urdf"}, base_dir=tmp_path)
    model = chain.pinocchio_model
    assert (model.nq, model.nv, chain.n) == (5, 3, 3)
    assert [model.joints[i].shortname() for i in (1, 3)] == ["JointModelRUBZ", "JointModelRUBX"]
    assert _pinocchio_error(chain) < 1e-10
    lim = chain.limits
    assert lim.lower.tolist() == [-np.inf, -2.0, -np.inf] and lim.upper.tolist() == [np.inf, 2.0, np.inf]
    assert lim.velocity.tolist() == [4.0, 3.0, 4.0] and lim.effort.tolist() == [40.0, 50.0, 40.0]
    assert all(a.dtype == np.float64 for a in lim)


def test_continuous_joints_run_on_the_compiled_loop_and_on_mujoco(tmp_path):
    (tmp_path / "arm.urdf").write_text(arm3(kinds=("continuous", "revolute", "continuous")))
    data = _config(tmp_path, {"urdf": "arm.urdf"}, q0=[4.0, 0.0, -4.0])  # beyond +-pi: an angle, not a limit
    sc = hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    fast = sc.run()
    assert not fast.diverged and np.all(np.isfinite(fast.q)) and fast.q[0, 0] == 4.0
    from hsmc.models.mujoco_plant import MujocoArm
    mj = MujocoArm(sc.components().robot, urdf_path=tmp_path / "arm.urdf")  # checks M and ddq against the chain
    import mujoco
    assert list(mj.model.jnt_type) == [mujoco.mjtJoint.mjJNT_HINGE] * 3
    traj = sc.with_overrides({"plant.engine": "mujoco"}).run()
    assert not traj.diverged
    assert np.abs(traj.q - fast.q).max() < 1e-10  # measured 2.6e-18


# ----------------------------------------------------------------------------- example-robot-data
TESTED_EXAMPLES = {"xarm7": 7, "kinova": 6, "z1": 7, "talos_arm": 7, "ur3": 6, "ur10": 6, "bravo7_no_ee": 6,
                   "double_pendulum_continuous": 2}


@pytest.mark.parametrize("name", sorted(TESTED_EXAMPLES))
def test_serial_example_robots_load_and_agree_with_pinocchio(name):
    chain = make_robot({"example": name})
    assert chain.n == TESTED_EXAMPLES[name]
    assert _pinocchio_error(chain, states=3) < 1e-10


def test_a_branching_example_robot_is_refused_naming_the_joint_and_loads_with_joints(tmp_path):
    with pytest.raises(RobotSpecError) as err:
        make_robot({"example": "panda"})
    assert err.value.field == "robot.joints"
    assert "branches at joint 'panda_joint7'" in str(err.value) and "joints = [...]" in str(err.value)
    arm = [f"panda_joint{i}" for i in range(1, 8)]
    chain = make_robot({"example": "panda", "joints": arm})
    assert chain.joint_names == arm
    proc = cli("validate", _write_config(tmp_path, _config(tmp_path, {"example": "talos"})))
    assert_one_line(proc, "plant.robot.joints", "branches at joint 'root_joint'")


def test_example_robot_runs_with_a_gripper_locked_on_both_engines():
    """panda_payload.toml with { example = "panda", joints = the arm's } (the bundled "panda" is
    the same arm): the same run on the compiled loop and on MuJoCo."""
    import tomllib
    data = tomllib.loads((Path(hsmc.__file__).parent / "configs" / "panda_payload.toml").read_text())
    data["plant"]["robot"] = {"example": "panda", "joints": [f"panda_joint{i}" for i in range(1, 8)]}
    data["simulation"]["duration"] = 0.05
    data["events"] = []
    data["metrics"] = {"transient": 0.0, "windows": {}}
    sc = hsmc.Scenario.from_dict(data)
    fast = sc.run()
    bundled = sc.with_overrides({"plant.robot": "panda"}).run()
    mj = sc.with_overrides({"plant.engine": "mujoco"}).run()
    assert not fast.diverged and not mj.diverged
    assert np.array_equal(fast.q, bundled.q)
    assert np.abs(mj.q - fast.q).max() < 1e-9


def test_an_unknown_example_robot_is_one_line():
    with pytest.raises(RobotSpecError) as err:
        make_robot({"example": "no_such_arm"})
    assert err.value.field == "robot.example" and "'no_such_arm'" in str(err.value)


# ----------------------------------------------------------------------------- limits
def _ur5_config(tmp_path, **plant):
    return {"plant": {"robot": "ur5", **plant},
            "controller": {"kind": "adaptive_smc", "lower": 0.0, "upper": 5.0, "gamma": 0.0},
            "simulation": {"duration": 0.05}, "reference": {"kind": "sinusoid", "amplitude": 0.1}}


def test_ur5_limits_come_from_its_urdf():
    lim = make_robot("ur5").limits
    assert np.allclose(lim.lower, [-2 * np.pi] * 2 + [-np.pi] + [-2 * np.pi] * 3, rtol=1e-10, atol=0)
    assert np.array_equal(lim.upper, -lim.lower)
    assert lim.velocity.tolist() == [3.15, 3.15, 3.15, 3.2, 3.2, 3.2]
    assert lim.effort.tolist() == [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]


def test_q0_beyond_a_ur5_limit_is_exit_2_naming_the_joint_in_validate_and_run(tmp_path):
    q0 = [0.0, 0.0, 3.5, 0.0, 0.0, 0.0]
    cfg = _write_config(tmp_path, _ur5_config(tmp_path, q0=q0))
    for args in (("validate", cfg), ("run", cfg, "--out", tmp_path / "out")):
        assert_one_line(cli(*args), "plant.q0", "joint 3 ('elbow_joint')", "position limits [-3.14159, 3.14159]")
    assert not (tmp_path / "out").exists()
    with pytest.raises(hsmc.ConfigError, match="elbow_joint"):
        hsmc.Scenario.from_dict(_ur5_config(tmp_path, q0=q0))


def test_limits_warn_is_a_warning_line_and_the_metrics_count_the_violations(tmp_path):
    q0 = [0.0, 0.0, 3.5, 0.0, 0.0, 0.0]
    data = _ur5_config(tmp_path, q0=q0, limits="warn")
    data["reference"]["offset"] = q0
    cfg = _write_config(tmp_path, data)
    proc = cli("validate", cfg)
    assert proc.returncode == 0, proc.stderr
    warn = [s for s in proc.stderr.splitlines() if s.startswith("warning: plant.q0")]
    assert len(warn) == 1 and "elbow_joint" in warn[0], proc.stderr
    proc = cli("run", cfg, "--out", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert any(s.startswith("warning: plant.q0") for s in proc.stderr.splitlines()), proc.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    pos = metrics["limit_violations"]["position"]
    assert pos["per_joint"][2] > 0 and sum(pos["per_joint"]) == pos["per_joint"][2] == pos["samples"], pos


def test_deploy_safety_limits_take_the_urdf_limits():
    """SafetyLimits' defaults are the UR5's URDF limits (the margins taken off), its effort the torque clip."""
    from hsmc.deploy.realtime import RealtimeController
    from hsmc.deploy.safety import SafetyLimits

    sc = hsmc.Scenario.from_toml(Path(hsmc.__file__).parent / "configs" / "ur5_payload.toml").with_overrides(
        {"simulation.duration": 0.05, "events": [], "metrics.windows": {}})
    lim = make_robot("ur5").limits
    b = SafetyLimits().bundle(RealtimeController(sc))
    assert np.allclose(b.q_lo, lim.lower + 0.05, rtol=0, atol=1e-15) and np.allclose(b.q_hi, lim.upper - 0.05, rtol=0,
                                                                                    atol=1e-15)
    assert np.allclose(b.dq_max, lim.velocity - 0.1, rtol=0, atol=1e-15)
    assert np.array_equal(b.tau_max, [150.0] * 3 + [28.0] * 3)
