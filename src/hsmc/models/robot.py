"""Robot models: rigid manipulators that are linear in an uncertain parameter vector theta.

A robot here is a *family* of plants: the structure is the object, the parameters theta
are a value passed to every call, so the same robot serves as plant (true theta, which
may jump at events) and as model (estimate theta_hat, candidates theta_i).

Contract of :class:`Robot` (subclass and implement 1; the rest has defaults):

1. ``n`` joints, ``p`` parameters and ``regressor(q, dq, v, a)`` returning the n x p
   Slotine-Li regressor with ``Y(q, dq, v, a) @ theta == M(q) a + C(q, dq) v + g(q)``.
2. Optionally faster closed forms of ``mass_matrix``, ``coriolis_matrix``, ``gravity``,
   ``forward_dynamics`` and ``filter_regressors``; the defaults derive them from the
   regressor, which is exact because the dynamics are linear in theta.
3. ``validate_theta(theta)`` raises ``ValueError`` when M(q; theta) is not positive definite.
4. Optionally ``advance(q, dq, tau, theta, h) -> (q, dq)``: its own integrator for one step
   with the torque held (default: RK4 of ``forward_dynamics``).
5. Optionally a known part of the dynamics that theta does not cover (a URDF arm whose
   only unknown is a payload): ``affine_regressor`` returns (Y, y0) with Y theta + y0 =
   M a + C v + g, and ``momentum_regressor`` / ``bias_regressor`` their (W, w0) pairs.
   The defaults derive all three from ``regressor`` with a zero known part.
6. ``compiled()`` returns the robot's compiled form (``CompiledForm``: the record the
   engine dispatches on, ``models._dynamics``) or None (the default): a robot with a
   compiled form runs on the compiled loop; one without runs on the general path, its
   controllers calling its Python methods.

C must be a Christoffel-consistent factorisation (dM/dt - 2C skew-symmetric); the
adaptive and Lyapunov arguments of the paper rely on it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from ..registry import FORM_TWOLINK
from . import _twolink as K

__all__ = ["Robot", "TwoLinkPlanar", "CompiledForm", "advance", "rk4"]


class CompiledForm(NamedTuple):
    """A robot's compiled dynamics: ``record`` = (form code, ints, reals), constants the
    engine's kernels read, and the size of the float64 workspace they write."""

    record: tuple
    workspace_size: int

    def workspace(self) -> np.ndarray:
        return np.zeros(self.workspace_size)


class Robot(ABC):
    """A manipulator with dynamics M(q) ddq + C(q, dq) dq + g(q) = tau, linear in theta."""

    #: number of joints
    n: int
    #: number of uncertain parameters
    p: int
    #: a short name used in configs and reports
    name: str = "robot"

    @abstractmethod
    def regressor(self, q, dq, v, a) -> np.ndarray:
        """Y(q, dq, v, a), n x p, with Y theta = M(q) a + C(q, dq) v + g(q)."""

    # ----- derived quantities (exact: the dynamics are linear in theta) -----------------
    def _full(self, q, dq, v, a, theta) -> np.ndarray:
        """Y theta + y0 (the whole dynamics, known part included: contract 5)."""
        y, y0 = self.affine_regressor(q, dq, v, a)
        return y @ np.asarray(theta, float) + y0

    def mass_matrix(self, q, theta) -> np.ndarray:
        """M(q; theta), column j = (Y theta + y0)(q, 0, 0, e_j) - g(q; theta)."""
        z = np.zeros(self.n)
        g = self._full(q, z, z, z, theta)
        eye = np.eye(self.n)
        return np.column_stack([self._full(q, z, z, eye[j], theta) - g for j in range(self.n)])

    def coriolis_matrix(self, q, dq, theta) -> np.ndarray:
        """C(q, dq; theta), column j = (Y theta + y0)(q, dq, e_j, 0) - g(q; theta)."""
        z = np.zeros(self.n)
        g = self._full(q, z, z, z, theta)
        eye = np.eye(self.n)
        return np.column_stack([self._full(q, dq, eye[j], z, theta) - g for j in range(self.n)])

    def gravity(self, q, theta) -> np.ndarray:
        """g(q; theta) = (Y theta + y0)(q, 0, 0, 0)."""
        z = np.zeros(self.n)
        return self._full(q, z, z, z, theta)

    def inverse_dynamics(self, q, dq, ddq, theta) -> np.ndarray:
        """tau = M(q) ddq + C(q, dq) dq + g(q) = (Y theta + y0)(q, dq, dq, ddq)."""
        return self._full(q, dq, dq, ddq, theta)

    def forward_dynamics(self, q, dq, tau, theta) -> np.ndarray:
        """ddq = M(q)^-1 (tau - C(q, dq) dq - g(q))."""
        z = np.zeros(self.n)
        bias = self._full(q, dq, dq, z, theta)
        return np.linalg.solve(self.mass_matrix(q, theta), np.asarray(tau, float) - bias)

    def filter_regressors(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """(W1, W2) with M(q) dq = W1 theta and -C(q, dq)^T dq + g(q) = W2 theta.

        Used by the measured criterion to filter the dynamics without joint
        acceleration.  Default: W1 from the regressor, W2 = Y(q, dq, dq, 0) - dW1/dt-part,
        where (dM/dt) dq is obtained by a central difference of W1 along dq.
        """
        q = np.asarray(q, float)
        dq = np.asarray(dq, float)
        z = np.zeros(self.n)
        yg = self.regressor(q, z, z, z)
        w1 = self.regressor(q, z, z, dq) - yg
        eps = 1e-6
        w1p = self.regressor(q + eps * dq, z, z, dq) - self.regressor(q + eps * dq, z, z, z)
        w1m = self.regressor(q - eps * dq, z, z, dq) - self.regressor(q - eps * dq, z, z, z)
        mdot_dq = (w1p - w1m) / (2 * eps)  # (dM/dt) dq as a regressor
        w2 = self.regressor(q, dq, dq, z) - mdot_dq
        return w1, w2

    # ----- the engine's interface (contract 5, 6) ------------------------------------
    def affine_regressor(self, q, dq, v, a) -> tuple[np.ndarray, np.ndarray]:
        """(Y, y0) with Y theta + y0 = M(q) a + C(q, dq) v + g(q); default y0 = 0."""
        return np.asarray(self.regressor(q, dq, v, a), dtype=float), np.zeros(self.n)

    def momentum_regressor(self, q, x) -> tuple[np.ndarray, np.ndarray]:
        """(W, w0) with W theta + w0 = M(q) x."""
        z = np.zeros(self.n)
        x = np.asarray(x, float)
        y, y0 = self.affine_regressor(q, z, z, x)
        g, g0 = self.affine_regressor(q, z, z, z)
        return y - g, y0 - g0

    def bias_regressor(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """(W2, w20) with W2 theta + w20 = -C(q, dq)^T dq + g(q) (``filter_regressors``' W2)."""
        return np.asarray(self.filter_regressors(q, dq)[1], dtype=float), np.zeros(self.n)

    def compiled(self) -> CompiledForm | None:
        """The compiled form of these dynamics, or None (general path only)."""
        return None

    def validate_theta(self, theta) -> None:
        """Raise ValueError unless M(q; theta) is symmetric positive definite.

        Default: checked at a fixed set of configurations (subclasses with a closed-form
        condition override this).
        """
        rng = np.random.default_rng(0)
        for q in rng.uniform(-np.pi, np.pi, size=(64, self.n)):
            if np.linalg.eigvalsh(self.mass_matrix(q, theta)).min() <= 0:
                raise ValueError(f"M(q) is not positive definite at q = {np.round(q, 3).tolist()}")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n={self.n}, p={self.p})"


class TwoLinkPlanar(Robot):
    """The paper's 2-link planar arm in the horizontal plane, eq. (4).

    theta = (theta1, theta2) = (m1 l^2, m2 l^2); no gravity.  M(q) is eq. (4);
    C(q, dq) is the Christoffel form C = [[-h dq2, -h (dq1 + dq2)], [h dq1, 0]] with
    h = theta2 sin q2.  The paper prints c11 = -2 h dq2, c12 = -h dq2, c21 = h dq1,
    which gives the same C dq but makes dM/dt - 2C non-skew (docs/method.md).
    """

    n = 2
    p = 2
    name = "two_link_planar"

    def regressor(self, q, dq, v, a):
        out = np.empty((2, 2))
        K.twolink_regressor_into(_f(q), _f(dq), _f(v), _f(a), out)
        return out

    def mass_matrix(self, q, theta):
        out = np.empty((2, 2))
        K.twolink_mass_into(_f(q), _f(theta), out)
        return out

    def coriolis_matrix(self, q, dq, theta):
        out = np.empty((2, 2))
        K.twolink_coriolis_into(_f(q), _f(dq), _f(theta), out)
        return out

    def gravity(self, q, theta):
        return np.zeros(2)

    def forward_dynamics(self, q, dq, tau, theta):
        out = np.empty(2)
        K.twolink_forward_into(_f(q), _f(dq), _f(tau), _f(theta), out)
        return out

    def filter_regressors(self, q, dq):
        w1 = np.empty((2, 2))
        w2 = np.empty((2, 2))
        K.twolink_filter_regressors_into(_f(q), _f(dq), w1, w2)
        return w1, w2

    def compiled(self):
        """The hand-optimised kernels of eq. (4) (``models._twolink``)."""
        return _TWOLINK_FORM

    def momentum_regressor(self, q, x):
        w = np.empty((2, 2))
        K._twolink_momentum_c(float(np.cos(q[1])), _f(x), w)
        return w, np.zeros(2)

    def advance(self, q, dq, tau, theta, h):
        """One RK4 step of the plant (compiled; the same kernel as the compiled loop)."""
        q = np.array(q, dtype=float)
        dq = np.array(dq, dtype=float)
        K.twolink_rk4_inplace(q, dq, _f(tau), _f(theta), float(h))
        return q, dq

    def validate_theta(self, theta):
        # det M = th1 th2 + th2^2 sin^2 q2 and m22 = th2: PD for all q iff th1 > 0 and th2 > 0.
        theta = np.asarray(theta, float)
        if not (theta[0] > 0 and theta[1] > 0):
            raise ValueError(
                f"M(q) is positive definite for all q only when theta1 > 0 and theta2 > 0 "
                f"(got {theta.tolist()})")


_TWOLINK_FORM = CompiledForm((FORM_TWOLINK, np.zeros(0, np.int64), np.zeros(0)), 2)


def _f(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def advance(robot: Robot, q, dq, tau, theta, h):
    """The plant's state after h with the torque held: ``robot.advance`` when the robot has
    its own integrator (compiled RK4 for TwoLinkPlanar, MuJoCo's for MujocoTwoLink), else
    classical RK4 of ``robot.forward_dynamics``."""
    if hasattr(robot, "advance"):
        return robot.advance(q, dq, tau, theta, h)
    return rk4(robot, q, dq, tau, theta, h)


def rk4(robot: Robot, q, dq, tau, theta, h):
    """One classical RK4 step of ``robot.forward_dynamics`` with the torque held."""
    f = robot.forward_dynamics
    a1 = f(q, dq, tau, theta)
    q2, v2 = q + 0.5 * h * dq, dq + 0.5 * h * a1
    a2 = f(q2, v2, tau, theta)
    q3, v3 = q + 0.5 * h * v2, dq + 0.5 * h * a2
    a3 = f(q3, v3, tau, theta)
    q4, v4 = q + h * v3, dq + h * a3
    a4 = f(q4, v4, tau, theta)
    qn = q + h / 6 * (dq + 2 * v2 + 2 * v3 + v4)
    vn = dq + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return qn, vn
