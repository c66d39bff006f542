"""Compiled serial-chain dynamics (hsmc.models._chain, SerialChain) against Pinocchio.

UR5, Panda (arm only) and a hand-built chain with prismatic and unaligned joints and a
skewed gravity; parameters near (not at) the URDF's, so non-nominal inertias are tested:
M (CRBA), ABA, RNEA, the Christoffel C, g, the joint-torque regressor, the Slotine-Li
identity with v != dq, M x, -C^T dq + g, skew-symmetry of dM/dt - 2C, the payload map,
region K surviving chain_forward, and the input errors.
"""

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
erd = pytest.importorskip("example_robot_data")

from hsmc.models import _chain  # noqa: E402
from hsmc.models.serial_chain import SerialChain  # noqa: E402

SEEDS = (0, 1, 2)
RTOL = 1e-10


# ----------------------------------------------------------------------------- models

def _ur5():
    return erd.load("ur5").model


def _panda():
    model = erd.load("panda").model
    lock = [model.getJointId("panda_finger_joint1"), model.getJointId("panda_finger_joint2")]
    return pin.buildReducedModel(model, lock, pin.neutral(model))


def _random_inertia(rng):
    mass = rng.uniform(0.5, 3.0)
    com = rng.normal(scale=0.1, size=3)
    b = rng.normal(scale=0.1, size=(3, 3))
    return pin.Inertia(mass, com, b @ b.T + 0.01 * np.eye(3))


def _random_placement(rng):
    return pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.3, size=3))


def _unit(rng):
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def _prismatic_chain():
    """RZ, PX, revolute (unaligned), prismatic (unaligned), RX, PY; random placements and
    inertias; gravity not along z."""
    rng = np.random.default_rng(42)
    model = pin.Model()
    joints = [pin.JointModelRZ(), pin.JointModelPX(), pin.JointModelRevoluteUnaligned(_unit(rng)),
              pin.JointModelPrismaticUnaligned(_unit(rng)), pin.JointModelRX(), pin.JointModelPY()]
    parent = 0
    for k, joint in enumerate(joints):
        parent = model.addJoint(parent, joint, _random_placement(rng), f"j{k}")
        model.appendBodyToJoint(parent, _random_inertia(rng), pin.SE3.Identity())
    model.gravity = pin.Motion(np.array([1.0, -2.0, -9.0]), np.zeros(3))
    return model


MODELS = {"ur5": _ur5, "panda": _panda, "prismatic": _prismatic_chain}


@pytest.fixture(scope="module", params=sorted(MODELS))
def chain(request):
    return SerialChain.from_pinocchio_all(MODELS[request.param](), name=request.param)


def _perturbed_theta(model, rng):
    """Physical inertias near the model's: mass +-10 %, com +-1 cm, extra rotational inertia."""
    out = []
    for i in range(1, model.njoints):
        I = model.inertias[i]
        b = rng.normal(scale=0.02, size=(3, 3))
        J = pin.Inertia(I.mass * (1.0 + 0.1 * rng.uniform(-1, 1)), I.lever + rng.normal(scale=0.01, size=3),
                        I.inertia + b @ b.T)
        out.append(J.toDynamicParameters())
    return np.concatenate(out)


def _state(rng, n):
    q = rng.uniform(-np.pi, np.pi, n)
    dq, v, a, tau = rng.normal(size=(4, n))
    return q, dq, v, a, tau


def _sym(M):
    return np.triu(M) + np.triu(M, 1).T


def _close(actual, expected, what):
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def _pin_all(model, q, dq):
    data = model.createData()
    M = _sym(pin.crba(model, data, q).copy())
    C = pin.computeCoriolisMatrix(model, data, q, dq).copy()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    return data, M, C, g


# ----------------------------------------------------------------------------- all parameters

@pytest.mark.parametrize("seed", SEEDS)
def test_all_parameters_against_pinocchio(chain, seed):
    rng = np.random.default_rng(seed)
    theta = _perturbed_theta(chain.pinocchio_model, rng)
    pm = chain.to_pinocchio_model(theta)
    q, dq, v, a, tau = _state(rng, chain.n)
    data, M, C, g = _pin_all(pm, q, dq)

    _close(chain.mass_matrix(q, theta), M, "M vs crba")
    _close(chain.forward_dynamics(q, dq, tau, theta), pin.aba(pm, data, q, dq, tau), "ABA")
    _close(chain.inverse_dynamics(q, dq, a, theta), pin.rnea(pm, data, q, dq, a), "RNEA")
    _close(chain.coriolis_matrix(q, dq, theta), C, "Coriolis matrix")
    _close(chain.gravity(q, theta), g, "gravity")

    Y, y0 = chain.affine_regressor(q, dq, dq, a)
    _close(Y, pin.computeJointTorqueRegressor(pm, data, q, dq, a), "joint torque regressor")
    assert np.all(y0 == 0.0)

    Y, y0 = chain.affine_regressor(q, dq, v, a)
    _close(Y @ theta + y0, M @ a + C @ v + g, "Slotine-Li identity")

    W, w0 = chain.momentum_regressor(q, v)
    _close(W @ theta + w0, M @ v, "M x")

    W2, w20 = chain.filter_bias(q, dq)
    _close(W2 @ theta + w20, -C.T @ dq + g, "-C^T dq + g")


@pytest.mark.parametrize("seed", SEEDS)
def test_dm_dt_minus_2c_is_skew(chain, seed):
    rng = np.random.default_rng(100 + seed)
    theta = _perturbed_theta(chain.pinocchio_model, rng)
    q, dq, _, _, _ = _state(rng, chain.n)
    h = 1e-5
    Mdot = (chain.mass_matrix(q + h * dq, theta) - chain.mass_matrix(q - h * dq, theta)) / (2 * h)
    C = chain.coriolis_matrix(q, dq, theta)
    scale = np.abs(Mdot).max()
    for x in rng.normal(size=(5, chain.n)):
        assert abs(x @ (Mdot - 2 * C) @ x) <= 1e-6 * scale * (x @ x)
    np.testing.assert_allclose(C + C.T, Mdot, atol=1e-6 * scale)  # Christoffel: dM/dt = C + C^T


def test_kinematics_region_survives_forward(chain):
    rng = np.random.default_rng(7)
    theta = chain.nominal_theta()
    q1, dq, v, a, tau = _state(rng, chain.n)
    q2 = rng.uniform(-np.pi, np.pi, chain.n)
    ws = chain.new_workspace()
    Y, y0 = np.zeros((chain.n, chain.p)), np.zeros(chain.n)
    _chain.chain_kinematics(chain.ints, chain.reals, ws, q1)
    ddq = np.zeros(chain.n)
    _chain.chain_forward(chain.ints, chain.reals, ws, q2, dq, tau, theta, ddq)
    _chain.chain_regressor(chain.ints, chain.reals, ws, dq, v, a, Y, y0)
    Yref, y0ref = chain.affine_regressor(q1, dq, v, a)
    np.testing.assert_array_equal(Y, Yref)
    np.testing.assert_array_equal(y0, y0ref)
    _close(ddq, chain.forward_dynamics(q2, dq, tau, theta), "chain_forward on a shared ws")


def test_parameter_bookkeeping(chain):
    model = chain.pinocchio_model
    nominal = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, model.njoints)])
    assert chain.p == 10 * chain.nb == 10 * chain.n
    np.testing.assert_array_equal(chain.nominal_theta(), nominal)
    np.testing.assert_array_equal(chain.pi(nominal), nominal)
    assert len(chain.param_names) == chain.p and chain.param_names[0].endswith("_m")
    assert chain.param_names[9].endswith("_Izz")
    assert chain.new_workspace().shape == (_chain.workspace_size(chain.n),)


# ----------------------------------------------------------------------------- general affine map

@pytest.mark.parametrize("seed", SEEDS)
def test_dense_affine_map(seed):
    """Columns of A spanning several bodies, pi0 = nominal: every kernel against Pinocchio."""
    rng = np.random.default_rng(200 + seed)
    model = _ur5()
    nb = model.njoints - 1
    pi0 = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, nb + 1)])
    A = rng.normal(size=(10 * nb, 3)) * (rng.uniform(size=(10 * nb, 1)) < 0.5)
    A[10 * 2:10 * 3] = 0.0  # one body without any block
    sc = SerialChain(model, pi0=pi0, A=A)
    theta = 1e-3 * rng.normal(size=3)
    pm = sc.to_pinocchio_model(theta)
    q, dq, v, a, tau = _state(rng, nb)
    data, M, C, g = _pin_all(pm, q, dq)
    Y, y0 = sc.affine_regressor(q, dq, v, a)
    _close(Y @ theta + y0, M @ a + C @ v + g, "Slotine-Li identity")
    _close(sc.mass_matrix(q, theta), M, "M")
    _close(sc.forward_dynamics(q, dq, tau, theta), pin.aba(pm, data, q, dq, tau), "ABA")
    W, w0 = sc.momentum_regressor(q, v)
    _close(W @ theta + w0, M @ v, "M x")
    W2, w20 = sc.filter_bias(q, dq)
    _close(W2 @ theta + w20, -C.T @ dq + g, "-C^T dq + g")
    np.testing.assert_allclose(sc.nominal_theta(), 0.0, atol=1e-12)
    assert sc.param_names == ["theta0", "theta1", "theta2"]


# ----------------------------------------------------------------------------- payload

@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_payload_mass(name):
    model = MODELS[name]()
    com = np.array([0.02, -0.01, 0.08])
    sc = SerialChain.with_payload_mass(model, com=com)
    assert sc.p == 1 and sc.param_names == ["payload_mass"]
    np.testing.assert_array_equal(sc.nominal_theta(), [0.0])
    j = model.njoints - 1
    rng = np.random.default_rng(3)
    for m in (0.0, 2.5):
        ref = pin.Model(model)
        ref.inertias[j] = model.inertias[j] + pin.Inertia(m, com, np.zeros((3, 3)))
        for _ in range(3):
            q, dq, v, a, tau = _state(rng, sc.n)
            data, M, C, g = _pin_all(ref, q, dq)
            _close(sc.mass_matrix(q, [m]), M, "payload M")
            _close(sc.inverse_dynamics(q, dq, a, [m]), pin.rnea(ref, data, q, dq, a), "payload RNEA")
            _close(sc.forward_dynamics(q, dq, tau, [m]), pin.aba(ref, data, q, dq, tau), "payload ABA")
            Y, y0 = sc.affine_regressor(q, dq, v, a)
            _close(Y[:, 0] * m + y0, M @ a + C @ v + g, "payload Slotine-Li")
            W2, w20 = sc.filter_bias(q, dq)
            _close(W2[:, 0] * m + w20, -C.T @ dq + g, "payload -C^T dq + g")
    # theta = [0] is the nominal model
    data = model.createData()
    q, dq, _, a, tau = _state(rng, sc.n)
    _close(sc.inverse_dynamics(q, dq, a, [0.0]), pin.rnea(model, data, q, dq, a), "nominal RNEA")


def test_payload_joint_argument():
    model = _ur5()
    by_default = SerialChain.with_payload_mass(model, com=(0.0, 0.0, 0.1))
    by_index = SerialChain.with_payload_mass(model, joint=model.njoints - 1, com=(0.0, 0.0, 0.1))
    by_name = SerialChain.with_payload_mass(model, joint=model.names[model.njoints - 1], com=(0.0, 0.0, 0.1))
    np.testing.assert_array_equal(by_default.A, by_index.A)
    np.testing.assert_array_equal(by_default.A, by_name.A)
    third = SerialChain.with_payload_mass(model, joint=3, com=(0.1, 0.0, 0.0))
    assert np.flatnonzero(third.A[:, 0]).min() >= 20 and np.flatnonzero(third.A[:, 0]).max() < 30
    np.testing.assert_allclose(third.A[20:30, 0], [1, 0.1, 0, 0, 0, 0, 0.01, 0, 0, 0.01])
    for bad in ("no_such_joint", 0, model.njoints, 2.5):
        with pytest.raises(ValueError):
            SerialChain.with_payload_mass(model, joint=bad)


# ----------------------------------------------------------------------------- errors

def test_rejects_unsupported_models():
    branching = pin.Model()
    inertia = pin.Inertia.FromSphere(1.0, 0.1)
    for k in range(2):
        jid = branching.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), f"branch{k}")
        branching.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    with pytest.raises(ValueError, match="serial"):
        SerialChain(branching)

    floating = pin.Model()
    jid = floating.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    floating.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    jid = floating.addJoint(jid, pin.JointModelRZ(), pin.SE3.Identity(), "arm")
    floating.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    with pytest.raises(ValueError, match="base"):
        SerialChain(floating)

    spherical = pin.Model()  # continuous joints are supported (tests/test_urdf_intake.py); a ball joint is not
    jid = spherical.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    spherical.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
    with pytest.raises(ValueError, match="ball.*JointModelSpherical"):
        SerialChain(spherical)

    with pytest.raises(ValueError):
        SerialChain(pin.Model())


def test_rejects_bad_parameters_and_shapes():
    model = _ur5()
    nb = model.njoints - 1
    with pytest.raises(ValueError, match="A must have shape"):
        SerialChain(model, A=np.zeros((10 * nb + 1, 2)))
    with pytest.raises(ValueError, match="A must have shape"):
        SerialChain(model, A=np.zeros(10 * nb))
    with pytest.raises(ValueError, match="pi0 must have shape"):
        SerialChain(model, pi0=np.zeros(5), A=np.zeros((10 * nb, 2)))
    with pytest.raises(ValueError, match="finite"):
        SerialChain(model, pi0=np.full(10 * nb, np.nan), A=np.zeros((10 * nb, 2)))
    with pytest.raises(ValueError, match="pi0 given without A"):
        SerialChain(model, pi0=np.zeros(10 * nb))
    with pytest.raises(ValueError, match="names"):
        SerialChain(model, A=np.zeros((10 * nb, 2)), names=["a"])

    sc = SerialChain.with_payload_mass(model)
    z = np.zeros(nb)
    with pytest.raises(ValueError, match="q must have shape"):
        sc.affine_regressor(np.zeros(nb + 1), z, z, z)
    with pytest.raises(ValueError, match="dq must have shape"):
        sc.affine_regressor(z, np.zeros((nb, 1)), z, z)
    with pytest.raises(ValueError, match="theta must have shape"):
        sc.mass_matrix(z, [1.0, 2.0])
    with pytest.raises(ValueError, match="theta must have shape"):
        sc.forward_dynamics(z, z, z, np.zeros(0))
    with pytest.raises(ValueError, match="tau must have shape"):
        sc.forward_dynamics(z, z, np.zeros(nb - 1), [0.0])
    with pytest.raises(ValueError, match="x must have shape"):
        sc.momentum_regressor(z, np.zeros(2))
    with pytest.raises(ValueError, match="theta must have shape"):
        sc.pi(np.zeros(3))
