"""MuJoCo as an independent plant: the same closed loops, integrated by MuJoCo.

The MJCF arm (point masses at the link ends, no gravity) has eq. (4)'s dynamics; with
MuJoCo's own inertia matrix, forward dynamics and RK4 integration the closed loops agree
with hsmc's plant to rounding, which checks our model, integrator and hold timing
against an independent simulator.
"""

import numpy as np
import pytest

from hsmc import TwoLinkPlanar
from hsmc.paper.experiments import paper_scenario
from hsmc.models.mujoco_plant import MujocoTwoLink


def test_mujoco_arm_has_the_dynamics_of_eq_4():
    mj, ours = MujocoTwoLink(), TwoLinkPlanar()
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, dq, tau = rng.uniform(-3, 3, 2), rng.normal(size=2), rng.normal(size=2) * 10
        theta = rng.uniform(0.5, 10, 2)
        np.testing.assert_allclose(mj.mass_matrix(q, theta), ours.mass_matrix(q, theta), atol=1e-10)
        np.testing.assert_allclose(mj.forward_dynamics(q, dq, tau, theta), ours.forward_dynamics(q, dq, tau, theta),
                                   rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("figure, run", [("fig3", "asmc"), ("fig3", "alg2"), ("fig1", "alg1")])
def test_closed_loop_on_mujoco_matches(figure, run):
    """20 s with a payload jump at 12 s: max |q difference| measured at ~1e-13."""
    sc = paper_scenario(figure, run).with_overrides({"simulation.duration": 20.0,
                                                     "events": [{"time": 12.0, "theta": [4.0, 4.0]}]})
    ours = sc.run()
    mj = sc.with_overrides({"plant.engine": "mujoco"}).run()
    assert mj.path == "general" and ours.path == "fast"
    assert np.abs(mj.q - ours.q).max() < 1e-9
    assert [(s.t, s.target) for s in mj.switches] == [(s.t, s.target) for s in ours.switches]
    assert len(ours.switches) > 0 or run == "asmc"


# --------------------------------------------------------------------------- URDF arms
# MujocoArm: the SerialChain's URDF loaded by MuJoCo's own importer, the payload a welded
# MuJoCo body, MuJoCo's M(q), bias forces and RK4.  Measured (mujoco 4.0.1, pin 4.1):
# M(q) and ddq agree with the chain's to ~2e-15 and ~1e-13 relative (UR5 and Panda,
# payload 0 and 2.5 kg); the closed loops below agree to ~2e-16 rad in q over 1 s (and
# over 20 s).  For scale, the smallest modelling differences one could miss give much
# more: armature 1e-3 -> 2e-5 rad, gravity 9.80665 instead of 9.81 -> 4e-5 rad, the Panda
# URDF's damping 0.003 -> 4e-5 rad, MuJoCo's Euler instead of RK4 -> 1e-4 rad, no payload
# jump -> 2e-2 rad.  So 1e-12 rad separates rounding from any physics difference.

pytest.importorskip("pinocchio")
pytest.importorskip("example_robot_data")

import hsmc  # noqa: E402
from hsmc.models.mujoco_plant import MujocoArm, example_urdf_path  # noqa: E402
from hsmc.models.serial_chain import SerialChain, example_model  # noqa: E402
from hsmc.sim.compiled import simulate_fast  # noqa: E402
from hsmc.study import Components  # noqa: E402


def _relative_max(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def _compare_dynamics(arm, chain, thetas, samples=20, seed=0):
    rng = np.random.default_rng(seed)
    worst_m = worst_a = 0.0
    for theta in thetas:
        theta = np.asarray(theta, float)
        for _ in range(samples):
            q, dq, tau = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n), rng.normal(size=chain.n) * 10
            worst_m = max(worst_m, _relative_max(arm.mass_matrix(q, theta), chain.mass_matrix(q, theta)))
            worst_a = max(worst_a, _relative_max(arm.forward_dynamics(q, dq, tau, theta),
                                                 chain.forward_dynamics(q, dq, tau, theta)))
    return worst_m, worst_a


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_mujoco_urdf_arm_has_the_serial_chains_dynamics(name):
    chain = SerialChain.example(name)
    arm = MujocoArm(chain)
    assert (arm.n, arm.p, arm.param_names, arm.compiled()) == (chain.n, 1, ["payload_mass"], None)
    worst_m, worst_a = _compare_dynamics(arm, chain, [[0.0], [2.5]])
    assert worst_m < 1e-10 and worst_a < 1e-10, (worst_m, worst_a)  # measured ~2e-15, ~1e-13
    rng = np.random.default_rng(1)
    q, dq, ddq = rng.uniform(-np.pi, np.pi, chain.n), rng.normal(size=chain.n), rng.normal(size=chain.n)
    for theta in ([0.0], [2.5]):
        tau = chain.inverse_dynamics(q, dq, ddq, theta)
        assert _relative_max(arm.inverse_dynamics(q, dq, ddq, theta), tau) < 1e-10
        assert _relative_max(arm.gravity(q, theta), chain.gravity(q, theta)) < 1e-10
    # the model side is the chain's
    Y, y0 = arm.affine_regressor(q, dq, dq, ddq)
    np.testing.assert_array_equal(Y, chain.affine_regressor(q, dq, dq, ddq)[0])


def test_mujoco_urdf_import_is_stripped_of_everything_pinocchio_does_not_model():
    """What MuJoCo's URDF import sets (recorded in urdf_import) is zero or off in the plant."""
    import mujoco

    panda = MujocoArm(SerialChain.example("panda"))
    imp = panda.urdf_import
    assert imp["panda_joint1"]["damping"] == 0.003 and imp["panda_finger_joint1"]["damping"] == 0.3
    assert imp["panda_joint4"]["limited"] and imp["panda_joint4"]["range"] == [-3.0718, -0.0698]
    assert imp["equalities"] == 1  # the finger <mimic>
    assert panda.locked_joints == ["panda_finger_joint1", "panda_finger_joint2"]
    D = mujoco.mjtDisableBit
    for arm in (panda, MujocoArm(SerialChain.example("ur5"))):
        m = arm.model
        assert (m.nq, m.nv, m.nu, m.neq, m.ngeom, m.ntendon) == (arm.n, arm.n, 0, 0, 0, 0)
        for field in ("dof_damping", "dof_dampingpoly", "dof_armature", "dof_frictionloss", "jnt_stiffness",
                      "jnt_margin"):
            assert not np.any(getattr(m, field)), field
        assert not np.any(m.jnt_limited)
        for bit in (D.mjDSBL_CONTACT, D.mjDSBL_CONSTRAINT, D.mjDSBL_SPRING, D.mjDSBL_DAMPER):
            assert m.opt.disableflags & int(bit)
        assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        np.testing.assert_array_equal(m.opt.gravity, arm.chain.pinocchio_model.gravity.linear)
        arm.advance(np.zeros(arm.n), np.zeros(arm.n), np.zeros(arm.n), np.array([0.0]), 2.5e-4)
        assert m.opt.timestep == 2.5e-4


def test_mujoco_arm_parameter_maps_beyond_a_payload_at_the_flange_origin():
    """A payload off the joint origin, on an inner joint, and whole-link parameters."""
    model = example_model("ur5")
    off = SerialChain.with_payload_mass(model, joint=3, com=(0.05, -0.02, 0.1), name="ur5")
    links = SerialChain.from_pinocchio_all(model)  # theta = pi: every link's inertial replaced
    for chain, thetas in ((off, [[0.0], [2.5]]), (links, [links.nominal_theta(), 1.2 * links.nominal_theta()])):
        arm = MujocoArm(chain)
        worst_m, worst_a = _compare_dynamics(arm, chain, thetas, samples=5)
        assert worst_m < 1e-10 and worst_a < 1e-10, (worst_m, worst_a)


def test_mujoco_arm_errors():
    chain = SerialChain.example("ur5")
    arm = MujocoArm(chain)
    with pytest.raises(ValueError, match="mass must be >= 0"):
        arm.validate_theta(np.array([-1.0]))
    with pytest.raises(ValueError, match=r"theta must have shape \(1,\)"):
        arm.validate_theta(np.zeros(2))
    with pytest.raises(ValueError, match="joint"):  # the Panda's URDF is not the UR5's
        MujocoArm(chain, urdf_path=example_urdf_path("panda"))
    import pinocchio as pin

    model = pin.Model(example_model("ur5"))
    model.name = "my_arm"  # not an example-robot-data robot: the URDF must be given
    with pytest.raises(ValueError, match="pass urdf_path"):
        MujocoArm(SerialChain.with_payload_mass(model))
    assert MujocoArm(SerialChain.with_payload_mass(model), urdf_path=example_urdf_path("ur5")).name == "my_arm_mujoco"


def _ur5_loop(kind):
    chain = SerialChain.example("ur5")
    kd = np.array([40.0, 40.0, 20.0, 5.0, 5.0, 2.0])
    ctrl = hsmc.AdaptiveSMC(chain, lam=5.0, kd=kd, k=0.2 * kd, phi=0.05, gamma=5.0, theta_hat0=0.0, lower=0.0,
                            upper=5.0, delta=0.25)
    if kind == "hybrid":
        fam = hsmc.CandidateFamily.from_list(np.linspace(0.0, 5.0, 21)[:, None], 6, k=ctrl.k, phi=ctrl.phi)
        ctrl = hsmc.HybridSMC(ctrl, fam, hsmc.Instantaneous(dwell=0.03, dead_zone=0.0), hsmc.OracleCriterion())
    ref = hsmc.Sinusoid((0.5,) * 6, (1.0, 0.8, 1.2, 1.5, 1.1, 0.9), (0.0,) * 6, (0.0, -1.0, 1.0, 0.0, 0.0, 0.0))
    q0 = np.array([0.0, -1.0, 1.0, 0.0, 0.0, 0.0])
    dq0 = ref.sample(np.zeros(1))[1][0]
    return chain, ctrl, ref, q0, dq0


@pytest.mark.parametrize("kind", ["asmc", "hybrid"])
def test_ur5_closed_loop_on_mujoco_matches_the_compiled_path(kind):
    """1 s, payload 0 -> 3 kg at 0.3 s: MuJoCo plant (general path) vs the compiled loop."""
    chain, ctrl, ref, q0, dq0 = _ur5_loop(kind)
    timing = hsmc.Timing(1.0, 1e-3, 1e-3)
    events = (hsmc.ParameterJump(0.3, (3.0,)),)
    mj = hsmc.simulate(MujocoArm(chain), np.array([0.0]), q0, dq0, ref, ctrl, timing, events)
    fast = simulate_fast(Components(chain, np.array([0.0]), q0, dq0, ref, _ur5_loop(kind)[1], timing, events, 1e3))
    assert mj.path == "general" and fast.path == "fast" and mj.status == fast.status == "ok"
    assert np.abs(mj.q - fast.q).max() < 1e-12  # measured 2.2e-16 rad (module comment above)
    np.testing.assert_allclose(mj.tau, fast.tau, rtol=0, atol=1e-9)  # measured 1.2e-13 N m
    assert [(s.t, s.target) for s in mj.switches] == [(s.t, s.target) for s in fast.switches]
    assert np.abs(fast.q - fast.q[0]).max() > 0.3 and fast.theta[-1, 0] == 3.0  # not vacuous
    if kind == "hybrid":
        assert [(s.t, s.target) for s in fast.switches] == [(0.3, 13)]  # reset to the 3 kg candidate
