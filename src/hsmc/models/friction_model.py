"""Friction in the model: a robot whose uncertain parameters include per-joint friction.

On a real arm the joint friction is a torque the rigid-body model does not have; a
controller or a criterion that models only the payload explains it as payload.  Viscous
and Coulomb friction enter the dynamics linearly in their coefficients, so they extend
the Slotine-Li parameterisation (Slotine & Li 1991, §9.2; docs/method.md §11):

    M(q) q̈ + C(q, q̇) q̇ + g(q) + F_v q̇ + F_c tanh(q̇ / eps) = tau,

with F_v, F_c diagonal (joint j's coefficients act on joint j) and the smooth sign the
plant's friction uses (``sim.nonideal.Friction``).

Contract of :class:`JointFrictionModel` (a :class:`~hsmc.models.robot.Robot`):

1. theta = (theta_base, F_v[0..n-1] if viscous, F_c[0..n-1] if Coulomb): p = p_base +
   n (viscous + Coulomb); ``friction_layout`` = (p_base, viscous, coulomb, eps) is what the
   compiled control sample reads (``control._step`` contract 1b) and ``p_base`` the entries
   the candidates model (a reset sets those and keeps the estimate's friction, 2b).
2. Y(q, q̇, v, a) = [Y_base | diag(q̇) | diag(tanh(q̇/eps))]: friction is evaluated at the
   measured velocity, as in the plant (not at q̇_r); the bias regressor W2 of the
   measured criterion has the same friction columns, the momentum regressors none.
3. M, C and g are the base robot's at theta_base; ``forward_dynamics`` and
   ``inverse_dynamics`` include the friction of theta's friction entries.
4. ``compiled()`` is the base robot's form: the compiled plant has no friction of its own
   (its friction is ``NonIdealities.friction``), so the compiled loop runs a plant whose
   theta has friction entries 0 and refuses others (``sim.compiled``; the general path
   runs them, with this class's ``forward_dynamics``).
5. Any other attribute (``limits``, ``joint_names``, ``urdf``, ...) is the base robot's.
"""

from __future__ import annotations

import numpy as np

from .._errors import ParameterError
from ._dynamics import friction_columns_into
from .robot import Robot, advance as _advance, rk4 as _rk4

__all__ = ["JointFrictionModel"]


class JointFrictionModel(Robot):
    """``robot`` with per-joint viscous and/or Coulomb friction appended to theta."""

    def __init__(self, robot: Robot, viscous: bool = True, coulomb: bool = True, epsilon: float = 0.01):
        if not isinstance(robot, Robot):
            raise TypeError(f"robot must be an hsmc.Robot (got {type(robot).__name__})")
        if isinstance(robot, JointFrictionModel):
            raise ParameterError("robot", "already has friction in its model")
        if not (viscous or coulomb):
            raise ParameterError("terms", "needs viscous, coulomb or both")
        eps = float(epsilon)
        if not (np.isfinite(eps) and eps > 0):
            raise ParameterError("epsilon", f"must be > 0 rad/s (got {epsilon!r})")
        self.base = robot
        self.n = int(robot.n)
        self.p_base = int(robot.p)
        self.viscous, self.coulomb, self.epsilon = bool(viscous), bool(coulomb), eps
        self.p = self.p_base + self.n * (int(self.viscous) + int(self.coulomb))
        self.name = f"{robot.name}+friction"
        self.friction_layout = (self.p_base, self.viscous, self.coulomb, eps)
        names = getattr(robot, "param_names", None) or [f"theta{k + 1}" for k in range(self.p_base)]
        joints = getattr(robot, "joint_names", None) or [f"joint{j + 1}" for j in range(self.n)]
        self.param_names = list(names) + [f"{j}_Fv" for j in joints if self.viscous] + \
            [f"{j}_Fc" for j in joints if self.coulomb]

    def __getattr__(self, name):  # contract 5 (only reached for attributes this class lacks)
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    # ----- the friction columns (contract 2) -----------------------------------------
    def friction_columns(self, dq) -> np.ndarray:
        """n x (p - p_base): the regressor of F_v q̇ + F_c tanh(q̇ / eps)."""
        dq = np.ascontiguousarray(dq, dtype=np.float64)
        out = np.zeros((self.n, self.p - self.p_base))
        friction_columns_into(dq, 0, self.viscous, self.coulomb, self.epsilon, out)
        return out

    def friction_torque(self, dq, theta) -> np.ndarray:
        """F_v q̇ + F_c tanh(q̇ / eps) for theta's friction entries."""
        return self.friction_columns(dq) @ np.asarray(theta, dtype=np.float64)[self.p_base:]

    def split(self, theta):
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.p,):
            raise ValueError(f"theta must have {self.p} values ({self.p_base} of {self.base.name} and "
                             f"{self.p - self.p_base} friction coefficients; got shape {theta.shape})")
        return theta[:self.p_base], theta[self.p_base:]

    def nominal_theta(self) -> np.ndarray:
        """The base robot's nominal theta with no friction (what a robot's own gravity
        compensation assumes: ``deploy``)."""
        nominal = getattr(self.base, "nominal_theta", None)
        return self.pad(nominal() if nominal is not None else np.zeros(self.p_base))

    def pad(self, theta_base, friction=0.0) -> np.ndarray:
        """theta of this model from the base robot's and the friction entries (a scalar or
        p - p_base values)."""
        f = np.broadcast_to(np.asarray(friction, dtype=np.float64), (self.p - self.p_base,))
        return np.concatenate([np.asarray(theta_base, dtype=np.float64).reshape(self.p_base), f])

    # ----- Robot -----------------------------------------------------------------------
    def regressor(self, q, dq, v, a):
        return np.hstack([np.asarray(self.base.regressor(q, dq, v, a), float), self.friction_columns(dq)])

    def affine_regressor(self, q, dq, v, a):
        y, y0 = self.base.affine_regressor(q, dq, v, a)
        return np.hstack([np.asarray(y, float), self.friction_columns(dq)]), np.asarray(y0, float)

    def _zeros(self):
        return np.zeros((self.n, self.p - self.p_base))

    def momentum_regressor(self, q, x):
        w, w0 = self.base.momentum_regressor(q, x)
        return np.hstack([np.asarray(w, float), self._zeros()]), np.asarray(w0, float)

    def bias_regressor(self, q, dq):
        w2, w20 = self.base.bias_regressor(q, dq)
        return np.hstack([np.asarray(w2, float), self.friction_columns(dq)]), np.asarray(w20, float)

    def filter_regressors(self, q, dq):
        w1, w2 = self.base.filter_regressors(q, dq)
        return np.hstack([np.asarray(w1, float), self._zeros()]), np.hstack([np.asarray(w2, float),
                                                                              self.friction_columns(dq)])

    def mass_matrix(self, q, theta):
        return self.base.mass_matrix(q, self.split(theta)[0])

    def coriolis_matrix(self, q, dq, theta):
        return self.base.coriolis_matrix(q, dq, self.split(theta)[0])

    def gravity(self, q, theta):
        return self.base.gravity(q, self.split(theta)[0])

    def inverse_dynamics(self, q, dq, ddq, theta):
        tb, _ = self.split(theta)
        return self.base.inverse_dynamics(q, dq, ddq, tb) + self.friction_torque(dq, theta)

    def forward_dynamics(self, q, dq, tau, theta):
        tb, _ = self.split(theta)
        return self.base.forward_dynamics(q, dq, np.asarray(tau, float) - self.friction_torque(dq, theta), tb)

    def advance(self, q, dq, tau, theta, h):
        """The base robot's own step when theta's friction entries are 0 (the same numbers),
        else RK4 of :meth:`forward_dynamics`."""
        tb, tf = self.split(theta)
        if not np.any(tf):
            return _advance(self.base, q, dq, tau, tb, h)
        return _rk4(self, q, dq, tau, theta, h)

    def compiled(self):
        return self.base.compiled()  # contract 4

    def validate_theta(self, theta) -> None:
        tb, tf = self.split(theta)
        if not np.all(np.isfinite(tf)) or np.any(tf < 0):
            raise ValueError(f"the friction coefficients must be finite and >= 0 (got {tf.tolist()})")
        self.base.validate_theta(tb)

    def __repr__(self) -> str:
        terms = "+".join(t for t, on in (("viscous", self.viscous), ("coulomb", self.coulomb)) if on)
        return f"JointFrictionModel({self.base!r}, {terms}, eps={self.epsilon:g})"

