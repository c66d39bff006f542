"""Robot models: the structural properties the controllers and the Lyapunov analysis rely on.

* TwoLinkPlanar (eq. 4 of the paper, Christoffel form of C, see NOTES.md): M symmetric
  positive definite, dM/dt - 2C skew-symmetric ("property 2"), Y(q, dq, v, a) theta =
  M a + C v (+ g = 0), forward dynamics = inverse of inverse dynamics, and the filter
  regressors W1 theta = M dq, W2 theta = -C^T dq + g.
* The generic defaults of the ``Robot`` base class, derived from the regressor alone,
  agree with TwoLinkPlanar's closed forms.
* A 3-joint toy robot given only by its regressor (with gravity, so the g-subtraction of
  the defaults is exercised) works with the generic methods: n is not hard-coded.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hsmc

SETTINGS = settings(deadline=None, max_examples=200)

ROBOT = hsmc.TwoLinkPlanar()


def vec(n, bound):
    """n floats in [-bound, bound] as a numpy array."""
    return st.lists(st.floats(-bound, bound, allow_nan=False, allow_infinity=False),
                    min_size=n, max_size=n).map(np.array)


def thetas(p=2):
    """Physical parameters: every component in [0.1, 20]."""
    return st.lists(st.floats(0.1, 20.0), min_size=p, max_size=p).map(np.array)


angles = vec(2, np.pi)
velocities = vec(2, 10.0)


def mdot_fd(robot, q, dq, theta, h=1e-6):
    """d/dt M(q(t)) = sum_l dM/dq_l dq_l, by a central difference along dq."""
    return (robot.mass_matrix(q + h * dq, theta) - robot.mass_matrix(q - h * dq, theta)) / (2 * h)


def paper_mass(q, theta):
    """M(q) exactly as printed in eq. (4)."""
    t1, t2 = theta
    c = np.cos(q[1])
    return np.array([[t1 + 2 * t2 + 2 * t2 * c, t2 + t2 * c], [t2 + t2 * c, t2]])


# ----------------------------------------------------------------------------------------
# TwoLinkPlanar closed forms
# ----------------------------------------------------------------------------------------


@SETTINGS
@given(q=angles, theta=thetas())
def test_mass_matrix_is_eq4_symmetric_positive_definite(q, theta):
    """M(q) equals eq. (4), is exactly symmetric and positive definite for theta > 0
    (det M = th1 th2 + th2^2 sin^2 q2 > 0, m22 = th2 > 0)."""
    m = ROBOT.mass_matrix(q, theta)
    np.testing.assert_allclose(m, paper_mass(q, theta), rtol=1e-14, atol=1e-14)
    assert np.array_equal(m, m.T)
    det = theta[0] * theta[1] + theta[1] ** 2 * np.sin(q[1]) ** 2
    assert np.linalg.det(m) == pytest.approx(det, rel=1e-8)
    assert np.linalg.eigvalsh(m).min() > 0


@SETTINGS
@given(q=angles, dq=velocities, theta=thetas(), x=vec(2, 1.0))
def test_mdot_minus_2c_is_skew_symmetric(q, dq, theta, x):
    """Property 2: N = dM/dt - 2C is skew (N + N^T = 0, x^T N x = 0); equivalently
    dM/dt = C + C^T.  dM/dt by a central difference of M along dq."""
    mdot = mdot_fd(ROBOT, q, dq, theta)
    c = ROBOT.coriolis_matrix(q, dq, theta)
    n = mdot - 2 * c
    scale = theta[1] * (1.0 + np.abs(dq).max())  # |dM/dt| and |C| are O(th2 |dq|)
    assert np.abs(n + n.T).max() <= 1e-7 * scale
    assert abs(x @ n @ x) <= 1e-7 * scale
    np.testing.assert_allclose(mdot, c + c.T, rtol=0, atol=1e-7 * scale)


def test_paper_printed_coriolis_is_not_skew():
    """Control for the test above: the C printed in the paper (c11 = -2 h dq2, c12 = -h dq2,
    c21 = h dq1) gives the same C dq but dM/dt - 2C is NOT skew, so the check can fail."""
    q, dq, theta = np.array([0.3, 1.1]), np.array([0.7, -1.3]), np.array([8.0, 8.0])
    h = theta[1] * np.sin(q[1])
    c_paper = np.array([[-2 * h * dq[1], -h * dq[1]], [h * dq[0], 0.0]])
    c = ROBOT.coriolis_matrix(q, dq, theta)
    np.testing.assert_allclose(c_paper @ dq, c @ dq, rtol=1e-13)
    n = mdot_fd(ROBOT, q, dq, theta) - 2 * c_paper
    assert np.abs(n + n.T).max() > 1.0


@SETTINGS
@given(q=angles, dq=velocities, v=velocities, a=vec(2, 50.0), theta=thetas())
def test_regressor_is_linear_parametrisation(q, dq, v, a, theta):
    """Slotine-Li regressor: Y(q, dq, v, a) theta == M(q) a + C(q, dq) v + g(q), g = 0
    (horizontal plane), to 1e-10 relative."""
    m = ROBOT.mass_matrix(q, theta)
    c = ROBOT.coriolis_matrix(q, dq, theta)
    lhs = ROBOT.regressor(q, dq, v, a) @ theta
    rhs = m @ a + c @ v
    scale = np.linalg.norm(m) * np.linalg.norm(a) + np.linalg.norm(c) * np.linalg.norm(v)
    assert np.linalg.norm(lhs - rhs) <= 1e-10 * scale + 1e-300  # (+ tiny: subnormal inputs)
    assert np.array_equal(ROBOT.gravity(q, theta), np.zeros(2))
    # the regressor does not depend on theta, and Y theta is linear in theta
    np.testing.assert_allclose(ROBOT.regressor(q, dq, v, a) @ (2 * theta), 2 * lhs, rtol=1e-15, atol=1e-300)


@SETTINGS
@given(q=angles, dq=velocities, ddq=vec(2, 50.0), theta=thetas())
def test_forward_dynamics_inverts_inverse_dynamics(q, dq, ddq, theta):
    """ddq = M^-1 (tau - C dq - g) with tau = M ddq + C dq + g recovers ddq (to rounding
    amplified by cond(M))."""
    tau = ROBOT.inverse_dynamics(q, dq, ddq, theta)
    back = ROBOT.forward_dynamics(q, dq, tau, theta)
    m = ROBOT.mass_matrix(q, theta)
    cond = np.linalg.cond(m)
    bias = np.linalg.norm(ROBOT.coriolis_matrix(q, dq, theta) @ dq)
    scale = np.linalg.norm(ddq) + bias / np.linalg.eigvalsh(m).min() + 1e-300
    assert np.linalg.norm(back - ddq) <= 1e-13 * cond * scale
    # and the other way round: the forward dynamics satisfy the equations of motion
    tau2 = np.array([3.0, -2.0])
    acc = ROBOT.forward_dynamics(q, dq, tau2, theta)
    np.testing.assert_allclose(ROBOT.inverse_dynamics(q, dq, acc, theta), tau2, rtol=0,
                               atol=1e-12 * cond * (np.linalg.norm(tau2) + bias))


@SETTINGS
@given(q=angles, dq=velocities, theta=thetas())
def test_filter_regressors(q, dq, theta):
    """Momentum and filter regressors: W1 theta == M dq and W2 theta == -C^T dq + g."""
    w1, w2 = ROBOT.filter_regressors(q, dq)
    m = ROBOT.mass_matrix(q, theta)
    c = ROBOT.coriolis_matrix(q, dq, theta)
    scale = np.abs(theta).max() * (1.0 + np.abs(dq).max()) ** 2
    np.testing.assert_allclose(w1 @ theta, m @ dq, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(w2 @ theta, -c.T @ dq + ROBOT.gravity(q, theta), rtol=0, atol=1e-12 * scale)


def test_validate_theta():
    """validate_theta accepts theta > 0 and rejects a non-physical plant (M not PD)."""
    ROBOT.validate_theta([8.0, 8.0])
    for bad in ([0.0, 1.0], [1.0, -1.0], [-10.0, 10.0]):
        with pytest.raises(ValueError):
            ROBOT.validate_theta(bad)


# ----------------------------------------------------------------------------------------
# Generic defaults of Robot, from the regressor only
# ----------------------------------------------------------------------------------------


class RegressorOnlyTwoLink(hsmc.Robot):
    """The paper's arm through the base class: only ``regressor`` is implemented."""

    n = 2
    p = 2

    def regressor(self, q, dq, v, a):
        return ROBOT.regressor(q, dq, v, a)


GENERIC = RegressorOnlyTwoLink()


@SETTINGS
@given(q=angles, dq=velocities, tau=vec(2, 100.0), theta=thetas())
def test_generic_defaults_agree_with_two_link_closed_forms(q, dq, tau, theta):
    """Robot.mass_matrix / coriolis_matrix / gravity / forward_dynamics derived from the
    regressor equal TwoLinkPlanar's closed forms; filter_regressors (central difference
    along dq) agrees to ~1e-6."""
    np.testing.assert_allclose(GENERIC.mass_matrix(q, theta), ROBOT.mass_matrix(q, theta), rtol=1e-13, atol=1e-13)
    scale_c = theta[1] * (1.0 + np.abs(dq).max())
    np.testing.assert_allclose(GENERIC.coriolis_matrix(q, dq, theta), ROBOT.coriolis_matrix(q, dq, theta),
                               rtol=0, atol=1e-13 * scale_c)
    assert np.array_equal(GENERIC.gravity(q, theta), np.zeros(2))
    fd_generic = GENERIC.forward_dynamics(q, dq, tau, theta)
    fd_closed = ROBOT.forward_dynamics(q, dq, tau, theta)
    cond = np.linalg.cond(ROBOT.mass_matrix(q, theta))
    np.testing.assert_allclose(fd_generic, fd_closed, rtol=0, atol=1e-13 * cond * (1 + np.abs(fd_closed).max()))
    (w1g, w2g), (w1, w2) = GENERIC.filter_regressors(q, dq), ROBOT.filter_regressors(q, dq)
    scale_w = (1.0 + np.abs(dq).max()) ** 2
    np.testing.assert_allclose(w1g, w1, rtol=0, atol=1e-12 * scale_w)
    np.testing.assert_allclose(w2g, w2, rtol=0, atol=1e-6 * scale_w)


def test_generic_validate_theta():
    """The default validate_theta (checked at sampled configurations) agrees with the
    closed-form condition theta1, theta2 > 0 on clear cases."""
    GENERIC.validate_theta(np.array([8.0, 8.0]))
    with pytest.raises(ValueError):
        GENERIC.validate_theta(np.array([-1.0, 8.0]))
    with pytest.raises(ValueError):
        GENERIC.validate_theta(np.array([8.0, -1.0]))


# ----------------------------------------------------------------------------------------
# A 3-joint toy robot defined only by a regressor
# ----------------------------------------------------------------------------------------


class ToyThreeJoint(hsmc.Robot):
    """n = 3, p = 5: M(q) = diag(th1, th2, th3) + th4 u(q) u(q)^T with
    u(q) = (1, cos q3, sin q2), and gravity g(q) = th5 (cos q1, 0, 0).

    C is built from the Christoffel symbols of M,
    C_kj = sum_l 1/2 (dM_kj/dq_l + dM_kl/dq_j - dM_jl/dq_k) dq_l,
    so dM/dt - 2C is skew by construction.  M is PD for th1..th3 > 0, th4 >= 0.
    """

    n = 3
    p = 5

    @staticmethod
    def u(q):
        return np.array([1.0, np.cos(q[2]), np.sin(q[1])])

    @staticmethod
    def du(q):
        """du[l] = du/dq_l."""
        return np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.cos(q[1])], [0.0, -np.sin(q[2]), 0.0]])

    def regressor(self, q, dq, v, a):
        q, dq, v, a = (np.asarray(x, float) for x in (q, dq, v, a))
        u, du = self.u(q), self.du(q)
        b = np.outer(u, u)  # the coupling basis matrix, M = ... + th4 b
        db = np.array([np.outer(du[l], u) + np.outer(u, du[l]) for l in range(3)])  # db[l] = dB/dq_l
        # Christoffel matrix of B: cb[k, j] = sum_l 1/2 (db[l,k,j] + db[j,k,l] - db[k,j,l]) dq_l
        cb = 0.5 * (np.einsum("lkj,l->kj", db, dq) + np.einsum("jkl,l->kj", db, dq) - np.einsum("kjl,l->kj", db, dq))
        y = np.zeros((3, 5))
        y[0, 0], y[1, 1], y[2, 2] = a[0], a[1], a[2]  # decoupled inertias (constant: no C)
        y[:, 3] = b @ a + cb @ v
        y[0, 4] = np.cos(q[0])
        return y

    # the model written out directly, only to check the generic methods against
    def mass_direct(self, q, theta):
        return np.diag(theta[:3]) + theta[3] * np.outer(self.u(q), self.u(q))


TOY = ToyThreeJoint()
toy_thetas = st.tuples(st.floats(0.1, 20.0), st.floats(0.1, 20.0), st.floats(0.1, 20.0),
                       st.floats(0.0, 20.0), st.floats(-20.0, 20.0)).map(np.array)


@SETTINGS
@given(q=vec(3, np.pi), dq=vec(3, 10.0), ddq=vec(3, 50.0), theta=toy_thetas)
def test_toy_three_joint_generic_dynamics(q, dq, ddq, theta):
    """For n = 3 (toy robot given only by Y): the generic mass matrix is the intended PD
    M, the generic C satisfies dM/dt - 2C skew, gravity is extracted, and the generic
    forward dynamics inverts the inverse dynamics."""
    m = TOY.mass_matrix(q, theta)
    assert m.shape == (3, 3)
    np.testing.assert_allclose(m, TOY.mass_direct(q, theta), rtol=1e-13, atol=1e-13)
    assert np.linalg.eigvalsh(m).min() > 0
    g = TOY.gravity(q, theta)
    np.testing.assert_allclose(g, [theta[4] * np.cos(q[0]), 0.0, 0.0], rtol=0, atol=1e-14 * (1 + abs(theta[4])))

    c = TOY.coriolis_matrix(q, dq, theta)
    nmat = mdot_fd(TOY, q, dq, theta) - 2 * c
    scale = (1 + theta[3]) * (1 + np.abs(dq).max())
    assert np.abs(nmat + nmat.T).max() <= 1e-7 * scale

    tau = TOY.inverse_dynamics(q, dq, ddq, theta)
    np.testing.assert_allclose(tau, m @ ddq + c @ dq + g, rtol=0, atol=1e-12 * (1 + np.abs(tau).max()))
    back = TOY.forward_dynamics(q, dq, tau, theta)
    assert back.shape == (3,)
    cond = np.linalg.cond(m)
    assert np.abs(back - ddq).max() <= 1e-13 * cond * (1 + np.abs(ddq).max() + np.abs(tau).max())


@SETTINGS
@given(q=vec(3, np.pi), dq=vec(3, 10.0), theta=toy_thetas)
def test_toy_three_joint_generic_filter_regressors(q, dq, theta):
    """Generic filter regressors for n = 3: W1 theta == M dq and W2 theta == -C^T dq + g
    (W2 uses a central difference, hence ~1e-6)."""
    w1, w2 = TOY.filter_regressors(q, dq)
    assert w1.shape == w2.shape == (3, 5)
    m, c, g = TOY.mass_matrix(q, theta), TOY.coriolis_matrix(q, dq, theta), TOY.gravity(q, theta)
    scale = (1 + np.abs(theta).max()) * (1 + np.abs(dq).max()) ** 2
    np.testing.assert_allclose(w1 @ theta, m @ dq, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(w2 @ theta, -c.T @ dq + g, rtol=0, atol=1e-6 * scale)


def test_toy_validate_theta():
    """The default validate_theta rejects a toy plant whose M is not PD (m11 = th1 + th4 < 0)."""
    TOY.validate_theta(np.array([1.0, 1.0, 1.0, 1.0, 5.0]))
    with pytest.raises(ValueError):
        TOY.validate_theta(np.array([-2.0, 1.0, 1.0, 1.0, 0.0]))
