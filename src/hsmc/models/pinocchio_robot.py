"""Any URDF manipulator through Pinocchio, as an :class:`hsmc.Robot`.

theta is Pinocchio's vector of dynamic parameters, 10 per body in the model's joint
order: (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz) with the inertia about
the joint frame (``pinocchio.Inertia.toDynamicParameters``).  p = 10 (njoints - 1).

The Slotine-Li regressor from Pinocchio's joint-torque regressor
Y_pin(q, w, a) theta = M(q) a + C(q, w) w + g(q) (``computeJointTorqueRegressor``): with
Christoffel symbols, C(q, x) y is symmetric bilinear in (x, y), so by polarisation

    C(q, dq) v = [C(q, dq + v)(dq + v) - C(q, dq - v)(dq - v)] / 4,

    Y(q, dq, v, a) = Y_pin(q, 0, a) + [Y_pin(q, dq + v, 0) - Y_pin(q, dq - v, 0)] / 4

(the gravity columns cancel in the difference).  Pinocchio's C is the Christoffel one, so
dM/dt - 2C is skew-symmetric as the adaptive and Lyapunov arguments need
(tests/test_pinocchio.py checks both on UR5).  Runs on the general path.
"""

from __future__ import annotations

import numpy as np

from .robot import Robot

__all__ = ["PinocchioRobot"]


class PinocchioRobot(Robot):
    """A Pinocchio ``Model`` (e.g. from ``pinocchio.buildModelFromUrdf`` or
    ``example_robot_data.load(name).model``) with one velocity per configuration
    coordinate (revolute / prismatic joints)."""

    def __init__(self, model, name: str | None = None):
        import pinocchio as pin  # optional dependency: hsmc[robotics]

        if model.nq != model.nv:
            raise ValueError("PinocchioRobot needs nq == nv (no free-flyer, spherical or continuous joints)")
        self._pin = pin
        self.model = model
        self._data = model.createData()
        self.n = model.nv
        self.p = 10 * (model.njoints - 1)
        self.name = name or model.name or "pinocchio"

    def nominal_theta(self) -> np.ndarray:
        """The model's own dynamic parameters (the URDF's inertias)."""
        return np.concatenate([self.model.inertias[i].toDynamicParameters() for i in range(1, self.model.njoints)])

    def _y(self, q, w, a):
        return self._pin.computeJointTorqueRegressor(self.model, self._data, q, w, a).copy()

    def regressor(self, q, dq, v, a):
        q, dq, v, a = (np.asarray(x, dtype=np.float64) for x in (q, dq, v, a))
        z = np.zeros(self.n)
        return self._y(q, z, a) + (self._y(q, dq + v, z) - self._y(q, dq - v, z)) / 4.0

    def mass_matrix(self, q, theta):
        # M a = Y_pin(q, 0, a) theta - g: one regressor per column (any theta, not only the URDF's)
        q = np.asarray(q, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        z = np.zeros(self.n)
        g = self._y(q, z, z) @ theta
        eye = np.eye(self.n)
        m = np.column_stack([self._y(q, z, eye[j]) @ theta - g for j in range(self.n)])
        return 0.5 * (m + m.T)

    def forward_dynamics(self, q, dq, tau, theta):
        q, dq = np.asarray(q, dtype=np.float64), np.asarray(dq, dtype=np.float64)
        bias = self._y(q, dq, np.zeros(self.n)) @ np.asarray(theta, dtype=np.float64)  # C(q, dq) dq + g
        return np.linalg.solve(self.mass_matrix(q, theta), np.asarray(tau, dtype=np.float64) - bias)

    def validate_theta(self, theta):
        """M(q; theta) positive definite at sampled configurations within the joint limits."""
        lo = np.where(np.isfinite(self.model.lowerPositionLimit), self.model.lowerPositionLimit, -np.pi)
        hi = np.where(np.isfinite(self.model.upperPositionLimit), self.model.upperPositionLimit, np.pi)
        rng = np.random.default_rng(0)
        for q in rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), size=(32, self.n)):
            if np.linalg.eigvalsh(self.mass_matrix(q, theta)).min() <= 0:
                raise ValueError(f"M(q) is not positive definite at q = {np.round(q, 3).tolist()}")

    def __repr__(self) -> str:
        return f"PinocchioRobot({self.name!r}, n={self.n}, p={self.p})"
