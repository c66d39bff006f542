"""MuJoCo as an independent plant: the paper's arm, eq. (4), simulated by MuJoCo.

:class:`MujocoTwoLink` builds the two-link planar arm as an MJCF model (hinges about z,
no gravity, point masses m_i = theta_i / l^2 at the distal end of each link of length l,
which is exactly eq. (4)'s M(q) and Coriolis terms) and lets MuJoCo integrate it (its RK4
at the simulation step, torque held through ``qfrc_applied``).  Its inertia matrix comes
from ``mj_fullM`` and its forward dynamics from ``mj_forward``: none of hsmc's own
dynamics is used for the plant, so a run on it cross-checks our model and integrator
(tests/test_mujoco.py).  The regressor (for use as a *model*) is the analytic one of
eq. (4).  One instance holds one ``MjData``: do not share an instance between threads.
"""

from __future__ import annotations

import numpy as np

from .robot import Robot, TwoLinkPlanar

__all__ = ["MujocoTwoLink"]

_XML = """
<mujoco model="two_link_planar">
  <option gravity="0 0 0" timestep="0.001" integrator="RK4"/>
  <worldbody>
    <body name="link1">
      <joint name="q1" type="hinge" axis="0 0 1"/>
      <inertial pos="{l} 0 0" mass="1" diaginertia="1e-12 1e-12 1e-12"/>
      <body name="link2" pos="{l} 0 0">
        <joint name="q2" type="hinge" axis="0 0 1"/>
        <inertial pos="{l} 0 0" mass="1" diaginertia="1e-12 1e-12 1e-12"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


class MujocoTwoLink(Robot):
    """The two-link planar arm of eq. (4) as a MuJoCo model, with links of ``length`` l."""

    n = 2
    p = 2
    name = "two_link_planar_mujoco"

    def __init__(self, length: float = 1.0):
        import mujoco  # optional dependency: hsmc[robotics]

        if not length > 0:
            raise ValueError("length must be > 0")
        self._mj = mujoco
        self.length = float(length)
        self.model = mujoco.MjModel.from_xml_string(_XML.format(l=self.length))
        self.data = mujoco.MjData(self.model)
        self._analytic = TwoLinkPlanar()
        self._theta = None

    def _load(self, q, dq, tau, theta):
        theta = np.asarray(theta, dtype=np.float64)
        if self._theta is None or not np.array_equal(theta, self._theta):
            # theta_i = m_i l^2: the payload changes of Fig. 3 change the point masses
            self.model.body_mass[1:3] = theta / self.length ** 2
            self._theta = theta.copy()
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = dq
        d.qfrc_applied[:] = 0.0 if tau is None else tau
        d.ctrl[:] = 0.0

    def regressor(self, q, dq, v, a):
        return self._analytic.regressor(q, dq, v, a)

    def mass_matrix(self, q, theta):
        self._load(q, np.zeros(2), None, theta)
        self._mj.mj_forward(self.model, self.data)
        out = np.zeros((2, 2))
        self._mj.mj_fullM(self.model, self.data, out)
        return out

    def forward_dynamics(self, q, dq, tau, theta):
        self._load(q, dq, tau, theta)
        self._mj.mj_forward(self.model, self.data)
        return self.data.qacc.copy()

    def advance(self, q, dq, tau, theta, h):
        """One MuJoCo step of length h (its RK4) with the torque held."""
        self.model.opt.timestep = h
        self._load(q, dq, tau, theta)
        self._mj.mj_step(self.model, self.data)
        return self.data.qpos.copy(), self.data.qvel.copy()

    def validate_theta(self, theta):
        self._analytic.validate_theta(theta)
