"""MuJoCo as an independent plant: the paper's arm and any serial URDF arm, simulated by MuJoCo.

:class:`MujocoTwoLink` builds the two-link planar arm as an MJCF model (hinges about z,
no gravity, point masses m_i = theta_i / l^2 at the distal end of each link of length l,
which is exactly eq. (4)'s M(q) and Coriolis terms) and lets MuJoCo integrate it (its RK4
at the simulation step, torque held through ``qfrc_applied``).  Its inertia matrix comes
from ``mj_fullM`` and its forward dynamics from ``mj_forward``: none of hsmc's own
dynamics is used for the plant, so a run on it cross-checks our model and integrator
(tests/test_mujoco.py).  The regressor (for use as a *model*) is the analytic one of
eq. (4).  One instance holds one ``MjData``: do not share an instance between threads.

:class:`MujocoArm` does the same for a :class:`~hsmc.models.serial_chain.SerialChain`: the
chain's URDF is loaded by MuJoCo's own URDF importer (its own kinematics, inertia import
and fusion of fixed links), the uncertain parameters become MuJoCo bodies, and MuJoCo
computes M(q), the bias forces and the RK4 step.  Contracts:

1. ``MujocoArm(chain, urdf_path=None, check=True)``.  ``urdf_path`` None: the URDF of the
   example-robot-data robot named ``chain.name`` (or ``chain.pinocchio_model.name``), e.g.
   ``SerialChain.example("ur5")``; otherwise ValueError asking for the path.  Joints of the
   URDF that the chain does not have (the Panda's fingers) are deleted from the MuJoCo
   model: their bodies stay welded at joint position 0 and are fused into the parent link,
   as ``pinocchio.buildReducedModel(model, lock, neutral)`` does; equality constraints
   (the finger ``<mimic>``) are deleted with them.  The remaining joints must be the
   chain's, in order, with the same types.  ``check``: M(q) and the forward dynamics are
   compared with the chain's at the nominal theta (and nominal + 1 in theta_1, when valid) at
   three random configurations; ValueError if they differ by more than 1e-8 relative.
2. Parameters.  theta enters MuJoCo as inertial parameters, the chain's
   pi(theta) = pi0 + A theta, body by body (b = the chain's joint bodies):
   * A_b != 0 and pi0_b = the URDF's own pi_b (every ``with_payload_mass`` / ``with_payload``
     map): a *load body* welded to link b at the joint frame, not fused, carrying
     delta_b = A_b theta; for a payload mass this is a point mass theta at ``com`` (in the
     payload frame, mapped to the joint frame by A), zero rotational inertia;
   * pi0_b != the URDF's pi_b (``with_links``): link b's own (fused) inertial is replaced by
     pi_b(theta).
   They are written into ``model.body_mass/ipos/iquat/inertia`` when theta changes (a
   parameter jump); ``body_subtreemass`` is kept consistent and ``body_sameframe`` is
   cleared for those bodies so MuJoCo recomputes their inertial frames.  ``validate_theta``:
   the chain's check, then a ValueError for a body of negative mass (a payload mass < 0)
   or with a first moment but no mass (nothing MuJoCo can hold).  An inertia about the
   centre of mass that is not positive semidefinite is kept as it is (MuJoCo's run-time
   dynamics take any diagonal inertia), so the plant stays exactly pi(theta): the
   ``with_payload(parameters="mass_com")`` map is one (its inertia about the frame origin
   is zero, not m (|c|^2 1 - c c^T), so about the centre of mass it is negative).
3. What MuJoCo's URDF import sets and what is zeroed (``urdf_import`` records, per joint,
   the imported values).  The importer turns ``<limit>`` into limited joints with that
   range (UR5: all six, +-2 pi / +-pi; Panda: all, and joint 4's range [-3.07, -0.07]
   excludes q4 = 0, so a limit constraint would act at the neutral pose), ``<dynamics
   damping friction>`` into ``damping`` / ``frictionloss`` (UR5: 0; Panda: damping 0.003 on
   the arm joints, 0.3 on the fingers), armature 0, ``<mimic>`` into a joint equality
   (Panda fingers), ``<collision>`` into contact geoms (self-collision); compiler defaults
   for URDF: ``fusestatic`` and ``discardvisual`` true; option defaults: gravity
   (0, 0, -9.81), Euler integrator, timestep 0.002.  Here: ``<visual>``/``<collision>`` are
   removed before parsing (no mesh files are read, no geoms); armature is the chain's
   (``dof_armature`` = Pinocchio's ``model.armature``, 0 for most URDFs); damping (and its
   polynomial), frictionloss, stiffness, joint limits and margins are zero/off in the
   spec *and* in the compiled model; contacts, constraints, springs, dampers and
   auto-reset are disabled (a diverging run stays non-finite for the simulator to see);
   gravity is Pinocchio's ``model.gravity``; integrator RK4 with ``timestep`` = the h of
   each ``advance``.
4. ``advance(q, dq, tau, theta, h)``: one ``mj_step`` (MuJoCo's RK4, torque held through
   ``qfrc_applied``); ``mass_matrix`` (``mj_fullM`` after CRB), ``forward_dynamics``
   (``mj_forward``), ``inverse_dynamics`` / ``gravity`` (``mj_inverse``) are MuJoCo's;
   ``regressor``, ``affine_regressor``, ``momentum_regressor``, ``bias_regressor``,
   ``filter_regressors``, ``coriolis_matrix`` and ``nominal_theta`` are the chain's (for
   use as a model); ``compiled()`` is None (general path).
5. One ``MjModel`` (its masses and timestep are written) and one ``MjData`` per
   instance: not thread-safe; build one instance per thread/run (construction ~5 ms).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from .robot import Robot, TwoLinkPlanar

__all__ = ["MujocoTwoLink", "MujocoArm", "example_urdf_path"]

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


# --------------------------------------------------------------------------- URDF arms

def example_urdf_path(robot: str) -> str:
    """The URDF file of an example-robot-data robot (its loader's path), e.g. "ur5", "panda"."""
    try:
        from example_robot_data.robots_loader import ROBOTS
        from example_robot_data.utils import getModelPath
    except ImportError as exc:  # pragma: no cover - part of hsmc[robotics]
        raise ImportError("example-robot-data is needed to find the URDF of a bundled robot") from exc
    if robot not in ROBOTS:
        raise ValueError(f"{robot!r} is not an example-robot-data robot")
    loader = ROBOTS[robot]
    return os.path.normpath(os.path.join(getModelPath(loader.path), loader.path, loader.urdf_subpath,
                                         loader.urdf_filename))


def _sym(pi) -> np.ndarray:
    """The 3 x 3 inertia of Pinocchio's (xx, xy, yy, xz, yz, zz)."""
    xx, xy, yy, xz, yz, zz = pi
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _inertial(mujoco, pi, what: str):
    """(mass, com, quat, diag inertia) of a MuJoCo body with Pinocchio's 10 parameters pi
    (m, m c, inertia about the frame origin, in the body frame); ValueError for a negative
    mass or a first moment without mass (no centre of mass to put it at)."""
    pi = np.asarray(pi, dtype=np.float64)
    m, h, Io = float(pi[0]), pi[1:4], _sym(pi[4:])
    scale = max(float(np.abs(pi).max()), 1e-300)
    if m < 0:
        raise ValueError(f"{what}: the mass must be >= 0 (got {m:g} kg)")
    if m == 0:
        if np.abs(h).max() > 0:
            raise ValueError(f"{what}: a first moment {h.tolist()} without mass is not a body MuJoCo can hold")
        c, Ic = np.zeros(3), Io
    else:
        c = h / m
        Ic = Io - m * ((c @ c) * np.eye(3) - np.outer(c, c))  # parallel axes: about the centre of mass
    if np.abs(Ic).max() <= 1e-12 * scale:  # a point mass (rounding of the parallel-axis shift)
        return m, c, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    # principal axes; eigenvalues < 0 (a map that is not a physical body for this theta, e.g. a
    # first moment without the matching m |c|^2) are kept: MuJoCo's run-time dynamics take any
    # diagonal inertia, so the plant keeps the chain's pi(theta) exactly
    w, V = np.linalg.eigh(0.5 * (Ic + Ic.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(V).reshape(9))
    return m, c, quat, w


_GENERIC_INERTIAL = dict(mass=1.0, ipos=[1e-3, 2e-3, 3e-3], iquat=[0.9, 0.1, 0.2, 0.3],
                         inertia=[1e-3, 2e-3, 3e-3])  # compiled as a non-trivial frame, overwritten per theta


class MujocoArm(Robot):
    """A serial URDF arm (a ``SerialChain``) whose dynamics MuJoCo computes and integrates
    (contracts 1-5 of the module docstring)."""

    def __init__(self, chain, urdf_path=None, check: bool = True):
        import mujoco  # optional dependency: hsmc[robotics]

        for attr in ("pinocchio_model", "joint_names", "pi0", "A", "jtype"):
            if not hasattr(chain, attr):
                raise ValueError(f"MujocoArm needs a SerialChain (got {type(chain).__name__})")
        self._mj = mujoco
        self.chain = chain
        self.n, self.p = int(chain.n), int(chain.p)
        self.name = f"{chain.name}_mujoco"
        self.param_names = list(chain.param_names)
        self.joint_names = list(chain.joint_names)
        self.urdf_path = self._find_urdf(chain, urdf_path)
        spec = self._spec()
        self._bodies = self._parameter_bodies(spec)
        self.model = spec.compile()
        self._force_off(self.model)
        m = self.model
        names = [m.joint(i).name for i in range(m.njnt)]
        if names != self.joint_names or m.nq != self.n or m.nv != self.n:
            raise ValueError(f"{self.urdf_path}: MuJoCo's joints {names} are not the chain's {self.joint_names}")
        want = [mujoco.mjtJoint.mjJNT_HINGE if t == 0 else mujoco.mjtJoint.mjJNT_SLIDE for t in chain.jtype]
        if list(m.jnt_type) != [int(w) for w in want]:
            raise ValueError(f"{self.urdf_path}: joint types differ from the chain's (revolute/prismatic)")
        for entry in self._bodies:
            entry["id"] = m.body(entry["body"]).id
            m.body_sameframe[entry["id"]] = 0  # mjSAMEFRAME_NONE: ipos/iquat change with theta
            if m.body_simple[entry["id"]] != 0:  # pragma: no cover - excluded by the generic inertial
                raise ValueError(f"MuJoCo compiled {entry['body']} as a simple body")
        self.data = mujoco.MjData(m)
        self._theta = None
        if check:
            self._check()

    # ----- construction -----------------------------------------------------------------
    @staticmethod
    def _find_urdf(chain, urdf_path) -> str:
        if urdf_path is not None:
            path = os.fspath(urdf_path)
            if not os.path.isfile(path):
                raise ValueError(f"no such URDF file: {path}")
            return path
        tried = []
        for name in dict.fromkeys([getattr(chain, "name", None), getattr(chain.pinocchio_model, "name", None)]):
            if not name:
                continue
            tried.append(name)
            try:
                path = example_urdf_path(name)
            except (ValueError, ImportError):
                continue
            if os.path.isfile(path):
                return path
        raise ValueError(f"cannot find the URDF of {chain!r} (not an example-robot-data robot: tried "
                         f"{tried}); pass urdf_path=")

    def _spec(self):
        mj = self._mj
        root = ET.parse(self.urdf_path).getroot()
        if root.tag != "robot":
            raise ValueError(f"{self.urdf_path}: not a URDF (root element <{root.tag}>)")
        for link in root.iter("link"):  # dynamics only: no meshes to find, no contacts
            for tag in ("visual", "collision"):
                for e in link.findall(tag):
                    link.remove(e)
        try:
            spec = mj.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
        except Exception as exc:
            raise ValueError(f"{self.urdf_path}: MuJoCo cannot load it ({exc})") from None
        keep = set(self.joint_names)
        self.urdf_import = {}
        self.locked_joints = []
        for j in list(spec.joints):
            self.urdf_import[j.name] = dict(damping=float(np.ravel(j.damping)[0]), frictionloss=float(j.frictionloss),
                                            armature=float(j.armature), stiffness=float(np.ravel(j.stiffness)[0]),
                                            limited=int(j.limited) != int(mj.mjtLimited.mjLIMITED_FALSE),
                                            range=[float(r) for r in j.range])
            if j.name not in keep:
                self.locked_joints.append(j.name)
                spec.delete(j)  # welded at position 0, as buildReducedModel(..., neutral)
        missing = keep - {j.name for j in spec.joints}
        if missing:
            raise ValueError(f"{self.urdf_path} has no joint(s) {sorted(missing)} of the chain")
        self.urdf_import["equalities"] = len(spec.equalities)
        for group in (spec.equalities, spec.actuators, spec.tendons, spec.sensors, spec.geoms, spec.pairs,
                      spec.excludes):
            for e in list(group):
                spec.delete(e)
        for j in spec.joints:
            j.damping = np.zeros_like(np.asarray(j.damping, float))
            j.stiffness = np.zeros_like(np.asarray(j.stiffness, float))
            j.frictionloss = 0.0
            j.armature = 0.0
            j.margin = 0.0
            j.limited = mj.mjtLimited.mjLIMITED_FALSE
        c = spec.compiler
        c.fusestatic = True
        c.inertiafromgeom = mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        c.balanceinertia = False
        c.boundmass = 0.0
        c.boundinertia = 0.0
        c.settotalmass = -1.0
        o = spec.option
        o.gravity = np.asarray(self.chain.pinocchio_model.gravity.linear, dtype=np.float64)
        o.integrator = mj.mjtIntegrator.mjINT_RK4
        o.timestep = 1e-3
        o.wind = np.zeros(3)
        o.density = 0.0
        o.viscosity = 0.0
        o.disableflags = self._disabled()
        o.enableflags = 0
        return spec

    def _disabled(self) -> int:
        D = self._mj.mjtDisableBit
        return int(D.mjDSBL_CONSTRAINT | D.mjDSBL_CONTACT | D.mjDSBL_EQUALITY | D.mjDSBL_FRICTIONLOSS
                   | D.mjDSBL_LIMIT | D.mjDSBL_SPRING | D.mjDSBL_DAMPER | D.mjDSBL_AUTORESET)

    def _force_off(self, m) -> None:
        """Contract 3 on the compiled model (whatever the spec compiled to)."""
        for field in ("dof_damping", "dof_dampingpoly", "dof_armature", "dof_frictionloss", "jnt_stiffness",
                      "jnt_stiffnesspoly", "jnt_margin", "body_gravcomp"):
            if hasattr(m, field):
                getattr(m, field)[:] = 0.0
        m.jnt_limited[:] = 0
        # the chain's armature (Pinocchio's model.armature; MuJoCo's URDF import reads none)
        m.dof_armature[:] = np.asarray(getattr(self.chain, "armature", np.zeros(m.nv)), dtype=np.float64)
        m.opt.disableflags = self._disabled()
        m.opt.enableflags = 0
        m.opt.integrator = self._mj.mjtIntegrator.mjINT_RK4
        m.opt.gravity[:] = np.asarray(self.chain.pinocchio_model.gravity.linear, dtype=np.float64)

    def _parameter_bodies(self, spec) -> list:
        """Contract 2: which MuJoCo body carries which rows of pi(theta)."""
        chain = self.chain
        pm = chain.pinocchio_model
        out = []
        for b in range(chain.n):
            rows = slice(10 * b, 10 * (b + 1))
            A_b, pi0_b = chain.A[rows], chain.pi0[rows]
            urdf_b = np.asarray(pm.inertias[b + 1].toDynamicParameters(), dtype=np.float64)
            link = spec.joint(self.joint_names[b]).parent
            if np.abs(pi0_b - urdf_b).max() > 1e-12 * max(1.0, np.abs(urdf_b).max()):
                for k, v in _GENERIC_INERTIAL.items():
                    setattr(link, k, v)
                link.fullinertia = [np.nan] * 6  # unset (the importer's full tensor)
                link.explicitinertial = True
                out.append(dict(body=link.name, A=A_b, pi0=pi0_b, what=f"link {link.name!r}"))
            elif np.abs(A_b).max() > 0:
                load = link.add_body(name=f"hsmc_load_{b + 1}", pos=[0.0, 0.0, 0.0], quat=[1.0, 0.0, 0.0, 0.0],
                                     explicitinertial=True, **_GENERIC_INERTIAL)
                load.fuse = 0  # keep it a body of its own: MuJoCo composes it with the link
                out.append(dict(body=load.name, A=A_b, pi0=np.zeros(10),
                                what=f"the load on {link.name!r} ({', '.join(chain.param_names)})"))
        return out

    def _check(self) -> None:
        chain = self.chain
        try:
            thetas = [chain.nominal_theta()]
        except ValueError:
            thetas = []
        if thetas and self.p:
            t1 = thetas[0].copy()
            t1[0] += 1.0  # e.g. a 1 kg payload: places the load body
            try:
                self.validate_theta(t1)
                thetas.append(t1)
            except ValueError:
                pass
        rng = np.random.default_rng(1)
        for theta in thetas:
            for q in rng.uniform(-np.pi, np.pi, size=(3, self.n)):
                dq, tau = rng.normal(size=self.n), rng.normal(size=self.n)
                M, Mc = self.mass_matrix(q, theta), chain.mass_matrix(q, theta)
                a, ac = self.forward_dynamics(q, dq, tau, theta), chain.forward_dynamics(q, dq, tau, theta)
                em = np.abs(M - Mc).max() / np.abs(Mc).max()
                ea = np.abs(a - ac).max() / max(np.abs(ac).max(), 1e-300)
                if em > 1e-8 or ea > 1e-8:
                    raise ValueError(
                        f"MuJoCo's model of {self.urdf_path} differs from the chain {chain!r} at theta = "
                        f"{np.round(theta, 6).tolist()}, q = {np.round(q, 3).tolist()}: relative |dM| = {em:.2e}, "
                        f"|d ddq| = {ea:.2e} (a different URDF, or joints locked away from 0?)")

    # ----- parameters -------------------------------------------------------------------
    def _theta_vec(self, theta) -> np.ndarray:
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.p,):
            raise ValueError(f"theta must have shape ({self.p},), got {theta.shape}")
        return theta

    def _inertials(self, theta) -> list:
        return [_inertial(self._mj, e["pi0"] + e["A"] @ theta, e["what"]) for e in self._bodies]

    def _set_theta(self, theta) -> None:
        theta = self._theta_vec(theta)
        if self._theta is not None and np.array_equal(theta, self._theta):
            return
        m = self.model
        for e, (mass, com, quat, inertia) in zip(self._bodies, self._inertials(theta)):
            i = e["id"]
            m.body_mass[i] = mass
            m.body_ipos[i] = com
            m.body_iquat[i] = quat
            m.body_inertia[i] = inertia
        sub = m.body_mass.copy()  # subtree masses (mj_setConst's), bottom-up
        for i in range(m.nbody - 1, 0, -1):
            sub[m.body_parentid[i]] += sub[i]
        m.body_subtreemass[:] = sub
        self._theta = theta.copy()

    def validate_theta(self, theta) -> None:
        """The chain's check (M positive definite; a payload mass >= 0), then MuJoCo's bodies
        (contract 2: no negative mass, no first moment without mass)."""
        theta = self._theta_vec(theta)
        self.chain.validate_theta(theta)
        self._inertials(theta)

    def nominal_theta(self) -> np.ndarray:
        return self.chain.nominal_theta()

    # ----- MuJoCo's dynamics ------------------------------------------------------------
    def _load(self, q, dq, tau, theta) -> None:
        self._set_theta(theta)
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = dq
        d.qfrc_applied[:] = 0.0 if tau is None else tau

    def advance(self, q, dq, tau, theta, h):
        """One MuJoCo step of length h (its RK4) with the torque held."""
        self.model.opt.timestep = h
        self._load(q, dq, tau, theta)
        self._mj.mj_step(self.model, self.data)
        return self.data.qpos.copy(), self.data.qvel.copy()

    def mass_matrix(self, q, theta):
        mj, m, d = self._mj, self.model, self.data
        self._set_theta(theta)
        d.qpos[:] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_makeM(m, d)
        M = np.zeros((self.n, self.n))
        mj.mj_fullM(m, d, M)
        return M

    def forward_dynamics(self, q, dq, tau, theta):
        self._load(q, dq, tau, theta)
        self._mj.mj_forward(self.model, self.data)
        return self.data.qacc.copy()

    def inverse_dynamics(self, q, dq, ddq, theta):
        self._load(q, dq, None, theta)
        self.data.qacc[:] = ddq
        self._mj.mj_inverse(self.model, self.data)
        return self.data.qfrc_inverse.copy()

    def gravity(self, q, theta):
        z = np.zeros(self.n)
        return self.inverse_dynamics(q, z, z, theta)

    # ----- the chain's (for use as a model) ---------------------------------------------
    def regressor(self, q, dq, v, a):
        return self.chain.regressor(q, dq, v, a)

    def affine_regressor(self, q, dq, v, a):
        return self.chain.affine_regressor(q, dq, v, a)

    def momentum_regressor(self, q, x):
        return self.chain.momentum_regressor(q, x)

    def bias_regressor(self, q, dq):
        return self.chain.bias_regressor(q, dq)

    def filter_regressors(self, q, dq):
        return self.chain.filter_regressors(q, dq)

    def coriolis_matrix(self, q, dq, theta):
        return self.chain.coriolis_matrix(q, dq, theta)

    def compiled(self):
        return None

    def __repr__(self) -> str:
        return f"MujocoArm({self.chain.name!r}, n={self.n}, p={self.p})"
