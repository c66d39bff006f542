"""Real arms from a config: URDF robots, payloads in physical units, candidate gains,
scaled gains, and the errors that name their field.

The full 20 s runs of the shipped configs belong to ``make demo``/``make bench``; here
their events are moved earlier and the runs shortened (2 s).
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.study.build import inertia_scale

pytest.importorskip("pinocchio")
pytest.importorskip("example_robot_data")

CONFIGS = Path(hsmc.__file__).parent / "configs"
SHORT = {"simulation.duration": 2.0,
         "events": [{"time": 0.5, "theta": [3.0]}, {"time": 1.2, "theta": [1.0]}],
         "metrics.windows": {"after_pickup": [0.8, 1.2], "after_drop": [1.5, 2.0]}}


def _short(name, **extra):
    return hsmc.Scenario.from_toml(CONFIGS / f"{name}.toml").with_overrides({**SHORT, **extra})


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_oracle_identifies_the_payload_and_beats_adaptive_smc_5x(robot):
    """With the oracle, Algorithm 2 ends on the candidate of the true payload after each jump
    (3 kg = candidate 13, 1 kg = candidate 5: m = 0.25 (i - 1)) and its RMS error after each
    jump's transient is at least 5x below adaptive SMC's with the same gains."""
    sc = _short(f"{robot}_payload_paper", **{"controller.criterion.kind": "oracle"})
    tr = sc.run()
    assert tr.path == "fast"
    t = tr.t
    assert tr.candidate[(t > 0.8) & (t < 1.2)].tolist() == [13] * int(np.sum((t > 0.8) & (t < 1.2)))
    assert tr.candidate[-1] == 5
    d = sc.to_dict()
    for key in ("adapt", "candidates", "supervisor", "criterion"):
        d["controller"].pop(key)
    d["controller"]["kind"] = "adaptive_smc"
    asmc = hsmc.Scenario.from_dict(d)
    ma, mh = asmc.metrics(asmc.run()), sc.metrics(tr)
    for w in ("after_pickup", "after_drop"):
        ratio = ma["windows"][w]["rms_error"] / mh["windows"][w]["rms_error"]
        assert ratio >= 5.0, (robot, w, ratio)


def test_shipped_asmc_baseline_has_the_same_gains():
    a = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload_asmc.toml").components().controller
    h = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml").components().controller
    for name in ("lam", "kd", "k", "phi", "gamma", "lower", "upper", "delta", "theta_hat0"):
        np.testing.assert_array_equal(getattr(a, name), getattr(h.base, name))


def test_payload_columns_gains_and_candidate_gains():
    sc = _short("ur5_payload")
    comp = sc.components()
    robot, ctrl = comp.robot, comp.controller
    assert (robot.n, robot.p, robot.param_names) == (6, 1, ["payload_mass"])
    # gains = "scaled": K_d,j = kd M_jj(q0; theta_hat0), K_j = k M_jj(q0; theta_hat0)
    scale = inertia_scale(robot, comp.q0, [0.0])
    np.testing.assert_allclose(ctrl.base.kd, 20.0 * scale, rtol=1e-15)
    np.testing.assert_allclose(ctrl.base.k, 5.0 * scale, rtol=1e-15)
    assert scale[1] / scale[5] > 50  # shoulder against last wrist joint (apparent inertias)
    # candidates: 0 .. 5 kg in 0.25 kg, gains the base controller's (per joint), not fixed numbers
    np.testing.assert_allclose(ctrl.candidates.thetas[:, 0], np.arange(21) * 0.25)
    np.testing.assert_array_equal(ctrl.candidates.k, np.tile(ctrl.base.k, (21, 1)))
    np.testing.assert_array_equal(ctrl.candidates.phi, np.tile(ctrl.base.phi, (21, 1)))
    tr = sc.run()
    assert tr.columns()[-4:] == ["theta_hat_payload_mass", "theta_payload_mass", "candidate", "V"]
    df = tr.to_dataframe()
    assert df["theta_payload_mass"].iloc[-1] == 1.0 and df["theta_payload_mass"].iloc[0] == 0.0


def test_payload_on_a_frame_with_a_centre_of_mass_is_the_pinocchio_model_with_that_load():
    import pinocchio as pin

    from hsmc.models.serial_chain import example_model

    sc = hsmc.Scenario.from_dict({"plant": {"robot": "ur5", "payload": {"frame": "tool0", "com": [0.01, 0.0, 0.05]},
                                            "theta": [2.0]},
                                  "controller": {"kind": "adaptive_smc", "lower": 0.0, "upper": 5.0}})
    robot = sc.components().robot
    model = example_model("ur5")
    f = model.frames[model.getFrameId("tool0")]
    model.inertias[f.parentJoint] = model.inertias[f.parentJoint] + f.placement.act(
        pin.Inertia(2.0, np.array([0.01, 0.0, 0.05]), np.zeros((3, 3))))
    q = np.random.default_rng(3).uniform(-3, 3, 6)
    m_ref = pin.crba(model, model.createData(), q)
    m_ref = np.triu(m_ref) + np.triu(m_ref, 1).T
    np.testing.assert_allclose(robot.mass_matrix(q, [2.0]), m_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(robot.gravity(q, [2.0]), pin.computeGeneralizedGravity(model, model.createData(), q),
                               rtol=0, atol=1e-12)


def test_urdf_file_with_chosen_joints_and_links(tmp_path):
    """A URDF given by path (relative to the config), its joints kept or locked, and the
    paper's setting generalised: chosen links' inertial parameters uncertain."""
    import example_robot_data

    urdf = Path(example_robot_data.load("ur5").urdf)
    shutil.copy(urdf, tmp_path / "arm.urdf")
    data = {"plant": {"robot": {"urdf": "arm.urdf", "joints": ["shoulder_pan_joint", "shoulder_lift_joint",
                                                               "elbow_joint"]},
                      "links": ["forearm_link"]},
            "controller": {"kind": "adaptive_smc", "lower": -100.0, "upper": 100.0, "gamma": 0.0},
            "simulation": {"duration": 0.2}, "reference": {"kind": "sinusoid", "amplitude": 0.1}}
    sc = hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    robot = sc.components().robot
    assert (robot.n, robot.p) == (3, 10) and robot.param_names[0] == "forearm_link_m"
    tr = sc.run()
    assert tr.path == "fast" and tr.status == "ok" and tr.theta.shape == (200, 10)


@pytest.mark.parametrize("plant, field, fragment", [
    ({"robot": "ur6"}, "plant.robot", "ur5"),
    ({"robot": {"urdf": "missing.urdf"}}, "plant.robot.urdf", "no such URDF"),
    ({"robot": {"urdf": "broken.urdf"}}, "plant.robot.urdf", "not a URDF"),
    ({"robot": "ur5", "payload": {"frame": "tool9"}}, "plant.payload.frame", "no frame named 'tool9'"),
    ({"robot": "ur5", "payload": {"parameters": "volume"}}, "plant.payload.parameters", "mass"),
    ({"robot": "ur5", "links": ["no_link"]}, "plant.links", "no link named"),
    ({"robot": "ur5", "theta": [-1.0]}, "plant.theta", "mass must be >= 0"),
    ({"robot": "ur5", "theta": [1.0, 2.0]}, "plant.theta", "a scalar or 1 values"),
    ({"robot": "two_link_planar", "payload": {}}, "plant.payload", "URDF arms"),
])
def test_robot_config_errors_name_the_field(tmp_path, plant, field, fragment):
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    data = {"plant": plant, "controller": {"kind": "adaptive_smc"}}
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    assert info.value.field == field, str(info.value)
    assert fragment in info.value.problem


def test_payload_candidate_range_errors_name_the_field():
    with pytest.raises(hsmc.ConfigError) as info:
        _short("ur5_payload", **{"controller.candidates.lower": 4.0, "controller.candidates.upper": 1.0})
    assert info.value.field == "controller.candidates.lower"


def test_hsmc_example_runs_a_bundled_config(tmp_path):
    """`hsmc example NAME --out DIR` for a pip user (the configs ship inside the package)."""
    from typer.testing import CliRunner

    from hsmc.cli import app

    cfg = CONFIGS / "ur5_payload_oracle.toml"
    short = hsmc.Scenario.from_toml(cfg).with_overrides(SHORT)
    assert short.to_dict()["plant"]["robot"] == "ur5"
    res = CliRunner().invoke(app, ["example", "--list"])
    assert res.exit_code == 0 and "ur5_payload" in res.output and "panda_payload" in res.output
    res = CliRunner().invoke(app, ["example", "nonexistent", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "unknown scenario" in res.output and not (tmp_path / "x").exists()
    res = CliRunner().invoke(app, ["example", "ur5_payload_oracle", "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["final_candidate"] == 5 and m["path"] == "fast"
    assert (tmp_path / "run" / "trajectory.png").stat().st_size > 10_000


def test_mujoco_plant_and_the_compiled_plant_agree_on_the_shipped_scenario():
    """ur5_payload_mujoco: MuJoCo integrates the same URDF (armature, damping, friction and
    limits zeroed, RK4 at dt); with the oracle both plants give the same closed loop to
    rounding (measured: 2.2e-16 rad over 20 s), as they share the controller's kernels."""
    pytest.importorskip("mujoco")
    over = {"controller.criterion.kind": "oracle", "controller.supervisor.reevaluate": False,
            "simulation.duration": 1.5,
            "events": [{"time": 0.5, "theta": [3.0]}, {"time": 1.0, "theta": [1.0]}], "metrics.windows": {}}
    mj = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload_mujoco.toml").with_overrides(over)
    an = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml").with_overrides(over)
    a, b = mj.run(), an.run()
    assert (a.path, b.path) == ("general", "fast")
    assert type(mj.components().robot).__name__ == "MujocoArm"
    assert np.abs(a.q - b.q).max() < 1e-12
    assert [s.target for s in a.switches] == [s.target for s in b.switches] and 13 in {s.target for s in a.switches}
