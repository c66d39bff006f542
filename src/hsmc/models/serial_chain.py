"""A serial-chain Pinocchio model as flat arrays for the compiled kernels of ``_chain``.

Contracts
---------
1. ``SerialChain(model, pi0=None, A=None, names=None, name=None)`` parses a
   ``pinocchio.Model`` once: joint i's parent must be joint i-1, every joint one of
   RX/RY/RZ/RevoluteUnaligned/PX/PY/PZ/PrismaticUnaligned (unit axis) or a continuous
   (unbounded revolute) RUBX/RUBY/RUBZ/RevoluteUnboundedUnaligned joint; otherwise
   ValueError naming the joint.  hsmc's q has one entry per joint (a continuous joint's is
   its angle; Pinocchio's (cos, sin) only where Pinocchio is called, ``pinocchio_q``).
   Pinocchio is not called at run time.  ``model.armature`` (rotor inertia, e.g. 0.1 on
   talos_arm) is modelled: M + diag(armature) (contract 14 of ``_chain``), ``armature``.
2. Parameters: pi(theta) = pi0 + A theta, pi = 10 per body in Pinocchio's
   ``Inertia.toDynamicParameters()`` order (m, m c, I about the joint origin in the joint
   frame).  Default (pi0, A) = (0, I): theta = pi, all 10 nb parameters uncertain
   (``from_pinocchio_all``).  ``with_payload_mass``: theta = (payload mass,), a point mass at
   ``com`` in the frame of one joint added to the URDF's inertias.
3. ``ints``, ``reals`` (contract 12 of ``_chain``) and a workspace from ``new_workspace()``
   are what compiled callers pass to ``chain_kinematics``, ``chain_regressor``,
   ``chain_momentum``, ``chain_filter_bias``, ``chain_mass`` and ``chain_forward``.
4. An :class:`hsmc.Robot` with a known part (contract 5 of ``models.robot``): the Python
   methods (``affine_regressor``, ``momentum_regressor``, ``bias_regressor``,
   ``mass_matrix``, ...) check shapes (ValueError), allocate their outputs and a fresh
   workspace per call (thread-safe), and run the kernels; ``compiled()`` hands the same
   arrays to the engine (``models._dynamics``), so a SerialChain runs on the compiled loop.
   ``regressor`` is Y alone (the uncertain columns); Y theta + y0 is the whole dynamics.
5. ``to_pinocchio_model(theta)``: a copy of the model with inertias pi(theta), and
   ``pinocchio_q(q)`` its configuration, for cross-checks against Pinocchio
   (tests/test_serial_chain.py, tests/test_urdf_intake.py).
6. ``limits``: a :class:`Limits` (lower, upper, velocity, effort; float64 arrays of n) from
   Pinocchio's lowerPositionLimit/upperPositionLimit/velocityLimit/effortLimit through the
   q layout; +-inf where the URDF gives none and for continuous joints.
7. ``check_inertias(theta=None)``: each body of pi(theta) physical (finite, mass >= 0,
   inertia about the centre of mass positive semi-definite, triangle inequality) and M(q)
   not singular at sampled q; ValueError naming the link.  ``models.catalog`` runs it on
   the URDF's inertias before anything is built on them.
References: Featherstone, "Rigid Body Dynamics Algorithms" (2008); Slotine & Li (1987);
Atkeson, An & Hollerbach (1986).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from ..registry import FORM_CHAIN
from . import _chain
from .robot import CompiledForm, Robot

__all__ = ["SerialChain", "Limits"]


class Limits(NamedTuple):
    """Joint limits of a SerialChain, float64 arrays of n (hsmc's q: one entry per joint);
    +-inf where the URDF gives none and for continuous joints."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

_REVOLUTE = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2, "JointModelRevoluteUnaligned": 3}
# continuous (unbounded revolute) joints: Pinocchio's q is (cos, sin), nq = 2, nv = 1; hsmc's q is the angle
_CONTINUOUS = {"JointModelRUBX": 0, "JointModelRUBY": 1, "JointModelRUBZ": 2, "JointModelRevoluteUnboundedUnaligned": 3}
_PRISMATIC = {"JointModelPX": 0, "JointModelPY": 1, "JointModelPZ": 2, "JointModelPrismaticUnaligned": 3}
_PARAM_SUFFIX = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def _point_mass_params(com) -> np.ndarray:
    """Dynamic parameters per unit mass of a point mass at com (inertia about the joint origin)."""
    cx, cy, cz = (float(c) for c in com)
    return np.array([1.0, cx, cy, cz, cy * cy + cz * cz, -cx * cy, cx * cx + cz * cz, -cx * cz, -cy * cz,
                     cx * cx + cy * cy])


def _vector(x, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
    return np.ascontiguousarray(a)


EXAMPLE_ROBOTS = ("ur5", "panda")


def inertial_transform(R, t) -> np.ndarray:
    """The 10 x 10 matrix mapping a body's inertial parameters in a frame F to those in a
    frame J, where F sits at t with rotation R in J (Pinocchio's order: m, h = m c, then
    the inertia about the origin, xx, xy, yy, xz, yz, zz).  With r' = R r + t for every
    point: h' = R h + m t and I' = R I R^T + 2 (t . R h) 1 - (R h t^T + t (R h)^T) +
    m (|t|^2 1 - t t^T); linear in (m, h, I), so it also maps affine parameter maps."""
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    out = np.zeros((10, 10))
    idx = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
    for k in range(10):
        e = np.zeros(10)
        e[k] = 1.0
        m, h = e[0], e[1:4]
        inertia = np.zeros((3, 3))
        for (i, j), v in zip(idx, e[4:]):
            inertia[i, j] = inertia[j, i] = v
        rh = R @ h
        new = R @ inertia @ R.T + 2.0 * (t @ rh) * np.eye(3) - (np.outer(rh, t) + np.outer(t, rh)) \
            + m * ((t @ t) * np.eye(3) - np.outer(t, t))
        out[0, k] = m
        out[1:4, k] = rh + m * t
        out[4:, k] = [new[i, j] for i, j in idx]
    return out


class JointsError(ValueError):
    """A bad ``joints`` list (the config's ``robot.joints``)."""


def load_urdf(path, joints=None):
    """A Pinocchio model of the URDF at ``path``; with ``joints`` (names, in chain order),
    every other joint is locked at its neutral position (``pinocchio.buildReducedModel``).
    Its ``<inertial>`` elements are checked before Pinocchio reads the file
    (``urdf_intake``; ValueError naming a link that moves with a kept joint); urdfdom's own stderr
    is captured and, if the file is bad, reported in the ValueError.  Mimic joints that
    would move are refused (JointsError naming the joint)."""
    import pinocchio as pin

    from . import urdf_intake

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"no such URDF file: {path}")
    problems = urdf_intake.urdf_inertial_problems(path)
    err = urdf_intake.quiet_stderr()
    try:
        with err:
            model = pin.buildModelFromUrdf(path)
    except Exception as exc:  # Pinocchio raises its own types for malformed files
        said = f"; urdfdom: {_urdfdom_said(err.text)}" if err.text else ""
        raise ValueError(f"{path}: not a URDF Pinocchio can read ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())}{said})") from None
    model = reduce_model(model, joints, path)
    urdf_intake.raise_for_moving_links(problems, model)
    mimic = [j for j in urdf_intake.mimic_joints(path) if model.existJointName(j)]
    if mimic:
        raise JointsError(f"joint {mimic[0]!r} is a <mimic> joint (it follows another joint); hsmc drives every "
                          f"joint independently, so lock it: leave it out of joints = [...]")
    return model


def _urdfdom_said(text: str) -> str:
    """urdfdom's stderr lines as one clause, without its source locations."""
    import re

    parts = [re.sub(r"\s*at line \d+ in \S+", "", line).strip() for line in text.splitlines()]
    parts = [re.sub(r"^Error:\s*", "", p) for p in parts if p]
    return "; ".join(parts)


def reduce_model(model, joints, where: str):
    """``model`` with only ``joints`` movable (the others locked at neutral), checking that
    ``joints`` names each joint once, in the chain's order; JointsError otherwise.  A model
    with no movable joint left is a ValueError."""
    import pinocchio as pin

    names = [model.names[i] for i in range(1, model.njoints)]
    if joints is not None:
        joints = list(joints)
        seen = set()
        for j in joints:
            if j in seen:
                raise JointsError(f"joint {j!r} is named twice in joints = [...]")
            seen.add(j)
        unknown = [j for j in joints if j not in names]
        if unknown:
            raise JointsError(f"no joint named {', '.join(map(repr, unknown))} in {where} "
                              f"(joints: {', '.join(names)})")
        order = [j for j in names if j in seen]
        if order != joints:
            raise JointsError(f"joints = {joints} is not in the chain's order {order}: hsmc keeps the chain's order "
                              f"(q0 and the reference are per joint in it), so list them as {order}")
        if not joints:
            raise JointsError(f"joints = [] leaves {where} with no movable joint")
        lock = [model.getJointId(j) for j in names if j not in seen]
        if lock:
            model = pin.buildReducedModel(model, lock, pin.neutral(model))
    if model.njoints < 2 or model.nv == 0:
        raise ValueError(f"{where} has no movable joint (every joint is fixed or locked): nothing to control")
    return model


def example_model(robot: str):
    """The Pinocchio model of a bundled arm (``SerialChain.example``)."""
    if robot not in EXAMPLE_ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; bundled: {', '.join(EXAMPLE_ROBOTS)}")
    try:
        import example_robot_data
        import pinocchio as pin
    except ImportError as exc:  # pragma: no cover - the robotics extra is part of hsmc[all]
        raise ImportError("the bundled robots need hsmc[robotics] (pin, example-robot-data)") from exc
    model = example_robot_data.load(robot).model
    if robot == "panda":
        lock = [model.getJointId(f"panda_finger_joint{i}") for i in (1, 2)]
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    return model


def example_robot_model(robot: str, joints=None):
    """(Pinocchio model, URDF path) of any robot of example-robot-data (``{ example = ... }``);
    with ``joints``, the others are locked as in :func:`reduce_model`.  A model that branches
    (two joints on one parent: grippers, humanoids) without ``joints`` is a JointsError
    naming the joint where it branches."""
    try:
        import example_robot_data
        from example_robot_data.robots_loader import ROBOTS
    except ImportError as exc:  # pragma: no cover - the robotics extra is part of hsmc[all]
        raise ImportError("example robots need hsmc[robotics] (pin, example-robot-data)") from exc
    from . import urdf_intake
    from .mujoco_plant import example_urdf_path

    if robot not in ROBOTS:
        raise ValueError(f"{robot!r} is not a robot of example-robot-data (example_robot_data.robots_loader.ROBOTS)")
    path = example_urdf_path(robot)
    problems = urdf_intake.urdf_inertial_problems(path) if os.path.isfile(path) else {}
    err = urdf_intake.quiet_stderr()
    try:
        with err:
            model = example_robot_data.load(robot).model
    except Exception as exc:  # noqa: BLE001 - its loader's own errors, one line
        raise ValueError(f"example-robot-data cannot load {robot!r}: {' '.join(str(exc).split())}") from None
    where = f"example robot {robot!r}"
    if joints is None:
        problem = urdf_intake.branch_point(model)
        if problem is not None:
            raise JointsError(f"{where} is not a serial chain: {problem}")
        for i in range(1, model.njoints):
            if model.joints[i].shortname() == "JointModelFreeFlyer":
                raise JointsError(f"{where}: joint {model.names[i]!r} is a free-flyer (a floating base); hsmc models "
                                  f"fixed-base arms: keep the arm's joints with joints = [...] (the base is locked)")
    model = reduce_model(model, joints, where)
    urdf_intake.raise_for_moving_links(problems, model)
    if os.path.isfile(path):
        mimic = [j for j in urdf_intake.mimic_joints(path) if model.existJointName(j)]
        if mimic:
            raise JointsError(f"joint {mimic[0]!r} is a <mimic> joint (it follows another joint); hsmc drives every "
                              f"joint independently, so lock it: leave it out of joints = [...]")
    return model, path


def _parse_joints(model):
    """(jtype, kind, E, t, axis, continuous, idx_q) of a serial Pinocchio model (contract 1);
    ValueError naming the joint otherwise."""
    njoints = int(model.njoints)
    nb = njoints - 1
    jtype = np.zeros(nb, dtype=np.int64)
    kind = np.zeros(nb, dtype=np.int64)
    E = np.zeros((nb, 3, 3))
    t = np.zeros((nb, 3))
    axis = np.zeros((nb, 3))
    continuous = np.zeros(nb, dtype=bool)
    idx_q = np.zeros(nb, dtype=np.int64)
    nq = 0
    for i in range(1, njoints):
        jname = model.names[i]
        if int(model.parents[i]) != i - 1:
            raise ValueError(f"not a serial chain: the parent of joint {i} ({jname!r}) is joint "
                             f"{int(model.parents[i])} ({model.names[int(model.parents[i])]!r}), expected "
                             f"joint {i - 1}")
        joint = model.joints[i]
        sn = joint.shortname()
        if sn in _REVOLUTE:
            jtype[i - 1], k = 0, _REVOLUTE[sn]
        elif sn in _CONTINUOUS:
            jtype[i - 1], k = 0, _CONTINUOUS[sn]
            continuous[i - 1] = True
        elif sn in _PRISMATIC:
            jtype[i - 1], k = 1, _PRISMATIC[sn]
        else:
            raise ValueError(f"joint {i} ({jname!r}) has unsupported type {sn}; SerialChain supports "
                             f"{sorted(_REVOLUTE) + sorted(_CONTINUOUS) + sorted(_PRISMATIC)}")
        kind[i - 1] = k
        if k < 3:
            axis[i - 1, k] = 1.0
        else:
            ax = np.array(joint.extract().axis, dtype=np.float64).reshape(3)
            if not np.isfinite(ax).all() or abs(np.linalg.norm(ax) - 1.0) > 1e-9:
                raise ValueError(f"joint {i} ({jname!r}): axis {ax.tolist()} is not a unit vector")
            axis[i - 1] = ax
        if joint.idx_q != nq or joint.idx_v != i - 1:
            raise ValueError(f"joint {i} ({jname!r}): expected idx_q = {nq}, idx_v = {i - 1}, got "
                             f"{joint.idx_q}, {joint.idx_v}")
        idx_q[i - 1] = nq
        nq += 2 if continuous[i - 1] else 1
        pl = model.jointPlacements[i]
        E[i - 1] = pl.rotation
        t[i - 1] = pl.translation
    if model.nq != nq or model.nv != nb:
        raise ValueError(f"SerialChain needs nq = {nq} and nv = {nb} for {nb} joints, got nq = {model.nq}, "
                         f"nv = {model.nv}")
    return jtype, kind, E, t, axis, continuous, idx_q


def _limits(model, continuous, idx_q) -> Limits:
    """Contract 6: Pinocchio's limits mapped through the q layout (continuous: +-inf); a
    value beyond 1e300 in magnitude (Pinocchio's "none") and a zero velocity or effort
    limit (urdfdom's default where the URDF gives none) are inf."""
    lo_q = np.asarray(model.lowerPositionLimit, dtype=np.float64)
    hi_q = np.asarray(model.upperPositionLimit, dtype=np.float64)
    big = 1e300
    lower = np.where(continuous | (lo_q[idx_q] <= -big), -np.inf, lo_q[idx_q])
    upper = np.where(continuous | (hi_q[idx_q] >= big), np.inf, hi_q[idx_q])
    vel = np.asarray(model.velocityLimit, dtype=np.float64).copy()
    eff = np.asarray(model.effortLimit, dtype=np.float64).copy()
    vel[(vel <= 0) | (vel >= big)] = np.inf
    eff[(eff <= 0) | (eff >= big)] = np.inf
    return Limits(*(np.ascontiguousarray(a, dtype=np.float64) for a in (lower, upper, vel, eff)))


class SerialChain(Robot):
    """Serial revolute/prismatic chain parsed from a Pinocchio ``Model`` (contracts above)."""

    def __init__(self, model, pi0=None, A=None, names=None, name: str | None = None):
        njoints = int(model.njoints)
        if njoints < 2:
            raise ValueError("SerialChain needs at least one joint besides the universe")
        nb = njoints - 1
        jtype, kind, E, t, axis, continuous, idx_q = _parse_joints(model)
        armature = np.array(getattr(model, "armature", np.zeros(nb)), dtype=np.float64).reshape(nb)
        if not np.isfinite(armature).all() or np.any(armature < 0):
            j = int(np.flatnonzero(~(np.isfinite(armature) & (armature >= 0)))[0])
            raise ValueError(f"joint {j + 1} ({model.names[j + 1]!r}) has armature {armature[j]:g}: it must be "
                             f"finite and >= 0 (a rotor inertia, kg m^2)")
        nominal = np.concatenate([np.asarray(model.inertias[i].toDynamicParameters(), dtype=np.float64)
                                  for i in range(1, njoints)])
        if A is None:
            if pi0 is not None:
                raise ValueError("pi0 given without A: pass A (10 nb x p) too, or neither for all parameters")
            pi0 = np.zeros(10 * nb)
            A = np.eye(10 * nb)
            all_params = True
        else:
            A = np.asarray(A, dtype=np.float64)
            if A.ndim != 2 or A.shape[0] != 10 * nb:
                raise ValueError(f"A must have shape (10 nb, p) = ({10 * nb}, p) for {nb} bodies, got {A.shape}")
            pi0 = np.zeros(10 * nb) if pi0 is None else np.asarray(pi0, dtype=np.float64)
            if pi0.shape != (10 * nb,):
                raise ValueError(f"pi0 must have shape ({10 * nb},) for {nb} bodies, got {pi0.shape}")
            all_params = A.shape[1] == 10 * nb and not pi0.any() and np.array_equal(A, np.eye(10 * nb))
        if not (np.isfinite(pi0).all() and np.isfinite(A).all()):
            raise ValueError("pi0 and A must be finite")
        self.pinocchio_model = model
        self.name = name or model.name or "serial_chain"
        self.n = nb
        self.nb = nb
        self.p = int(A.shape[1])
        self.pi0 = np.ascontiguousarray(pi0)
        self.A = np.ascontiguousarray(A)
        self.joint_names = [model.names[i] for i in range(1, njoints)]
        self.body_names = [self._body_name(model, i) for i in range(1, njoints)]
        if names is None:
            if all_params:
                names = [f"{b}_{s}" for b in self.body_names for s in _PARAM_SUFFIX]
            else:
                names = [f"theta{k}" for k in range(self.p)]
        names = [str(s) for s in names]
        if len(names) != self.p:
            raise ValueError(f"names must have p = {self.p} entries, got {len(names)}")
        self.param_names = names
        self._nominal_pi = nominal
        self._nominal_theta = None
        g = model.gravity
        self.armature = armature  # rotor inertia per joint: M + diag(armature) (contract 14 of _chain)
        self.ints, self.reals = _chain.pack(jtype, kind, E, t, axis, self.pi0, self.A,
                                            np.asarray(g.linear, dtype=np.float64),
                                            np.asarray(g.angular, dtype=np.float64), armature)
        self.jtype = jtype
        self.continuous = continuous  # per joint: Pinocchio's q is (cos, sin) at idx_q
        self.idx_q = idx_q
        self.limits = _limits(model, continuous, idx_q)
        self.payload = None  # set by with_payload: frame, joint, parameters, com
        self._form = CompiledForm((FORM_CHAIN, self.ints, self.reals), int(self.ints[3]))

    @staticmethod
    def _body_name(model, i: int) -> str:
        import pinocchio as pin

        for f in model.frames:
            if f.parentJoint == i and f.type == pin.FrameType.BODY:
                return f.name
        return model.names[i]

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_pinocchio_all(cls, model, name: str | None = None) -> "SerialChain":
        """theta = pi: all 10 nb inertial parameters uncertain (pi0 = 0, A = I)."""
        return cls(model, name=name)

    @classmethod
    def with_payload_mass(cls, model, joint=None, com=(0.0, 0.0, 0.0), name: str | None = None) -> "SerialChain":
        """theta = (payload mass,): a point mass at ``com`` (in the frame of ``joint``: a
        Pinocchio joint name or joint index 1 .. njoints - 1, default the last joint) added to
        the URDF's inertias (pi0 = nominal pi)."""
        nb = int(model.njoints) - 1
        if joint is None:
            jid = nb
        elif isinstance(joint, str):
            jid = int(model.getJointId(joint))
            if jid <= 0 or jid > nb:
                raise ValueError(f"no joint named {joint!r} in the model")
        else:
            jid = int(joint)
            if jid != joint or not 1 <= jid <= nb:
                raise ValueError(f"joint index must be in 1 .. {nb} (Pinocchio joint ids), got {joint!r}")
        com = np.asarray(com, dtype=np.float64)
        if com.shape != (3,) or not np.isfinite(com).all():
            raise ValueError(f"com must be a finite 3-vector, got {com!r}")
        if nb < 1:
            raise ValueError("SerialChain needs at least one joint besides the universe")
        pi0 = np.concatenate([np.asarray(model.inertias[i].toDynamicParameters(), dtype=np.float64)
                              for i in range(1, nb + 1)])
        A = np.zeros((10 * nb, 1))
        A[10 * (jid - 1):10 * jid, 0] = _point_mass_params(com)
        return cls(model, pi0=pi0, A=A, names=["payload_mass"], name=name)

    @classmethod
    def example(cls, robot: str, uncertain: str = "payload_mass", **kw) -> "SerialChain":
        """A bundled arm from ``example-robot-data``: "ur5" (6 joints) or "panda" (the 7 arm
        joints; the fingers are locked at their neutral position with
        ``pinocchio.buildReducedModel``).  ``uncertain`` = "payload_mass" (theta = the mass
        of a point load on the last joint, ``with_payload_mass``; keywords ``joint``,
        ``com``) or "all" (every inertial parameter, ``from_pinocchio_all``)."""
        model = example_model(robot)
        if uncertain == "payload_mass":
            return cls.with_payload_mass(model, name=robot, **kw)
        if uncertain == "all":
            return cls.from_pinocchio_all(model, name=robot)
        raise ValueError(f"uncertain must be 'payload_mass' or 'all' (got {uncertain!r})")

    @classmethod
    def with_payload(cls, model, frame=None, parameters: str = "mass", com=(0.0, 0.0, 0.0),
                     name: str | None = None, gyration=None) -> "SerialChain":
        """An unknown load on ``frame`` (a Pinocchio frame name, e.g. "tool0", or None: the last
        joint's frame, the tool flange), added to the URDF's nominal model.  ``parameters``:

        * "mass": theta = (m,), a point mass at ``com`` (metres, in ``frame``); with
          ``gyration`` = (k_x, k_y, k_z) (metres) an extended body of that mass instead, its
          inertia about ``com`` m diag(k_x^2, k_y^2, k_z^2) along the frame's axes (still
          linear in m: the plant of an unmodelled load, ``[plant.load]``);
        * "mass_com": theta = (m, m c_x, m c_y, m c_z) (kg, kg m; in ``frame``), a point mass
          with unknown centre of mass (linear in theta: c = (m c) / m);
        * "inertia": theta = the load's 10 inertial parameters in ``frame`` (Pinocchio's order,
          inertia about the frame's origin).

        The load's parameters are mapped to the parent joint's frame exactly
        (``inertial_transform``)."""
        nb = int(model.njoints) - 1
        if frame is None:
            jid, R, t = nb, np.eye(3), np.zeros(3)
        else:
            if not isinstance(frame, str) or not model.existFrame(frame):
                names = sorted({f.name for f in model.frames})
                raise ValueError(f"no frame named {frame!r} in the model (frames: {', '.join(names)})")
            f = model.frames[model.getFrameId(frame)]
            jid = int(f.parentJoint)
            if jid < 1:
                raise ValueError(f"frame {frame!r} is attached to the universe, not to a joint of the arm")
            R, t = np.asarray(f.placement.rotation, float), np.asarray(f.placement.translation, float)
        com = np.asarray(com, dtype=np.float64)
        if com.shape != (3,) or not np.isfinite(com).all():
            raise ValueError(f"com must be a finite 3-vector, got {com!r}")
        X = inertial_transform(R, t)  # load parameters in the frame -> in the joint frame
        if gyration is not None and parameters != "mass":
            raise ValueError("gyration is for parameters = 'mass' (a body of unknown mass)")
        if parameters == "mass":
            unit = _point_mass_params(com)
            if gyration is not None:
                k = np.asarray(gyration, dtype=np.float64)
                if k.shape != (3,) or not np.isfinite(k).all() or np.any(k < 0):
                    raise ValueError(f"gyration must be three finite radii >= 0 (m), got {gyration!r}")
                i2 = k ** 2  # principal moments per unit mass: a body has each <= the sum of the other two
                if np.any(i2 > i2.sum() - i2 + 1e-12 * i2.sum()):
                    raise ValueError(f"gyration {k.tolist()} is no body: each k_i^2 must be <= the sum of the other "
                                     f"two (the triangle inequality of the principal moments)")
                unit = unit + np.array([0.0, 0.0, 0.0, 0.0, k[0] ** 2, 0.0, k[1] ** 2, 0.0, 0.0, k[2] ** 2])
            cols, names = X @ unit[:, None], ["payload_mass"]
        elif parameters == "mass_com":
            basis = np.zeros((10, 4))
            basis[0, 0] = 1.0
            basis[1:4, 1:4] = np.eye(3)
            cols, names = X @ basis, ["payload_mass", "payload_mcx", "payload_mcy", "payload_mcz"]
        elif parameters == "inertia":
            cols, names = X, [f"payload_{s}" for s in _PARAM_SUFFIX]
        else:
            raise ValueError(f"parameters must be 'mass', 'mass_com' or 'inertia' (got {parameters!r})")
        pi0 = np.concatenate([np.asarray(model.inertias[i].toDynamicParameters(), dtype=np.float64)
                              for i in range(1, nb + 1)])
        A = np.zeros((10 * nb, cols.shape[1]))
        A[10 * (jid - 1):10 * jid, :] = cols
        chain = cls(model, pi0=pi0, A=A, names=names, name=name)
        chain.payload = {"frame": frame, "joint": jid, "parameters": parameters, "com": com.tolist(),
                         "gyration": None if gyration is None else [float(x) for x in gyration]}
        return chain

    @classmethod
    def with_links(cls, model, links, name: str | None = None) -> "SerialChain":
        """theta = the full inertial parameters (10 each) of the bodies ``links`` (body or joint
        names); every other body keeps the URDF's values: the paper's setting generalised."""
        nb = int(model.njoints) - 1
        probe = cls(model)
        ids = []
        for link in links:
            if link in probe.body_names:
                ids.append(probe.body_names.index(link) + 1)
            elif link in probe.joint_names:
                ids.append(probe.joint_names.index(link) + 1)
            else:
                raise ValueError(f"no link named {link!r} (links: {', '.join(probe.body_names)})")
        if len(set(ids)) != len(ids) or not ids:
            raise ValueError("links must name at least one link, each once")
        pi0 = np.concatenate([np.asarray(model.inertias[i].toDynamicParameters(), dtype=np.float64)
                              for i in range(1, nb + 1)])
        A = np.zeros((10 * nb, 10 * len(ids)))
        names = []
        for c, jid in enumerate(ids):
            pi0[10 * (jid - 1):10 * jid] = 0.0
            A[10 * (jid - 1):10 * jid, 10 * c:10 * (c + 1)] = np.eye(10)
            names += [f"{probe.body_names[jid - 1]}_{s}" for s in _PARAM_SUFFIX]
        return cls(model, pi0=pi0, A=A, names=names, name=name)

    # ------------------------------------------------------------------ parameters
    def new_workspace(self) -> np.ndarray:
        """A fresh workspace for the kernels (contract 11 of ``_chain``)."""
        return np.zeros(int(self.ints[3]), dtype=np.float64)

    def pi(self, theta) -> np.ndarray:
        """Full inertial parameters pi0 + A theta (10 nb)."""
        return self.pi0 + self.A @ self._theta(theta)

    def nominal_theta(self) -> np.ndarray:
        """theta of the URDF's own inertias (nominal pi for the all-parameters map, [0.0] for a
        payload); ValueError if the nominal pi is not of the form pi0 + A theta."""
        if self._nominal_theta is None:
            target = self._nominal_pi - self.pi0
            if self.p == 0:
                theta = np.zeros(0)
            else:
                theta = np.linalg.lstsq(self.A, target, rcond=None)[0]
            scale = max(1.0, float(np.abs(self._nominal_pi).max()))
            if np.abs(self.A @ theta - target).max() > 1e-9 * scale:
                raise ValueError("the model's nominal parameters are not pi0 + A theta for any theta")
            theta[np.abs(theta) < 1e-15 * scale] = 0.0
            self._nominal_theta = theta
        return self._nominal_theta.copy()

    def validate_theta(self, theta) -> None:
        """A load's mass must be >= 0 (``with_payload``); then M(q; theta) positive definite
        at sampled configurations within the joint limits."""
        theta = self._theta(theta)
        if getattr(self, "payload", None) is not None and theta[0] < 0:
            raise ValueError(f"the payload's mass must be >= 0 kg (got {theta[0]:g})")
        lo = np.where(np.isfinite(self.limits.lower), self.limits.lower, -np.pi)
        hi = np.where(np.isfinite(self.limits.upper), self.limits.upper, np.pi)
        rng = np.random.default_rng(0)
        for q in rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), size=(32, self.n)):
            if np.linalg.eigvalsh(self.mass_matrix(q, theta)).min() <= 0:
                raise ValueError(f"M(q) is not positive definite at q = {np.round(q, 3).tolist()}")

    def check_inertias(self, theta=None) -> None:
        """Contract 7: every body of pi(theta) (default: the URDF's own inertias) physical
        (``urdf_intake.check_body``), and M(q) not singular; ValueError naming the link."""
        from . import urdf_intake

        pi = self._nominal_pi if theta is None else self.pi(theta)
        for b in range(self.nb):
            what = f"link {self.body_names[b]!r} (joint {self.joint_names[b]!r})"
            try:
                m, Ic = urdf_intake.inertia_from_params(pi[10 * b:10 * (b + 1)])
            except ValueError as exc:
                raise ValueError(f"{what}: {exc}") from None
            urdf_intake.check_body(what, m, Ic)
        theta = self.nominal_theta() if theta is None else self._theta(theta)
        lo = np.maximum(np.where(np.isfinite(self.limits.lower), self.limits.lower, -np.pi), -np.pi)
        hi = np.minimum(np.where(np.isfinite(self.limits.upper), self.limits.upper, np.pi), np.pi)
        for q in np.random.default_rng(1).uniform(lo, hi, size=(8, self.n)):
            M = self.mass_matrix(q, theta)
            d = np.diag(M)
            scale = max(float(np.abs(d).max()), 1e-300)
            for j in range(self.n):
                if d[j] <= 1e-12 * scale:
                    raise ValueError(f"link {self.body_names[j]!r} (joint {self.joint_names[j]!r}): it and the links "
                                     f"it carries have no mass or inertia about the joint's axis (M_jj = {d[j]:.3g}), "
                                     f"so M(q) is singular; give them an <inertial>")
            w, V = np.linalg.eigh(M)
            if w[0] <= 1e-12 * scale:
                j = int(np.argmax(np.abs(V[:, 0])))
                raise ValueError(f"link {self.body_names[j]!r} (joint {self.joint_names[j]!r}): M(q) is singular at "
                                 f"q = {np.round(q, 3).tolist()} (lambda_min = {w[0]:.3g}); the links from this joint "
                                 f"on have too little mass or inertia")

    def pinocchio_q(self, q) -> np.ndarray:
        """Pinocchio's configuration of hsmc's q (contract 5): (cos q_j, sin q_j) for a
        continuous joint, q_j otherwise."""
        q = self._q(q)
        out = np.zeros(int(self.pinocchio_model.nq))
        for j in range(self.n):
            k = int(self.idx_q[j])
            if self.continuous[j]:
                out[k], out[k + 1] = np.cos(q[j]), np.sin(q[j])
            else:
                out[k] = q[j]
        return out

    def to_pinocchio_model(self, theta):
        """A copy of the Pinocchio model with inertias pi(theta)."""
        import pinocchio as pin

        pi = self.pi(theta)
        m = pin.Model(self.pinocchio_model)
        for i in range(1, self.nb + 1):
            m.inertias[i] = pin.Inertia.FromDynamicParameters(pi[10 * (i - 1):10 * i])
        return m

    # ------------------------------------------------------------------ checks
    def _q(self, x, what="q"):
        return _vector(x, self.n, what)

    def _theta(self, theta):
        return _vector(theta, self.p, "theta")

    def _kin(self, q):
        ws = self.new_workspace()
        _chain.chain_kinematics(self.ints, self.reals, ws, self._q(q))
        return ws

    # ------------------------------------------------------------------ wrappers
    def compiled(self) -> CompiledForm:
        """The arrays of ``_chain`` as the engine's robot record (``models._dynamics``)."""
        return self._form

    def affine_regressor(self, q, dq, v, a):
        """(Y, y0) with Y theta + y0 = M(q) a + C(q, dq) v + g(q) (Slotine-Li, Christoffel C)."""
        dq, v, a = self._q(dq, "dq"), self._q(v, "v"), self._q(a, "a")
        ws = self._kin(q)
        Y = np.zeros((self.n, self.p))
        y0 = np.zeros(self.n)
        _chain.chain_regressor(self.ints, self.reals, ws, dq, v, a, Y, y0)
        return Y, y0

    def regressor(self, q, dq, v, a):
        """Y alone: the columns of the uncertain parameters (y0 of ``affine_regressor`` is the rest)."""
        return self.affine_regressor(q, dq, v, a)[0]

    def momentum_regressor(self, q, x):
        """(W, w0) with W theta + w0 = M(q) x."""
        x = self._q(x, "x")
        ws = self._kin(q)
        W = np.zeros((self.n, self.p))
        w0 = np.zeros(self.n)
        _chain.chain_momentum(self.ints, self.reals, ws, x, W, w0)
        return W, w0

    def filter_bias(self, q, dq):
        """(W2, w20) with W2 theta + w20 = -C(q, dq)^T dq + g(q)."""
        dq = self._q(dq, "dq")
        ws = self._kin(q)
        W = np.zeros((self.n, self.p))
        w0 = np.zeros(self.n)
        _chain.chain_filter_bias(self.ints, self.reals, ws, dq, W, w0)
        return W, w0

    bias_regressor = filter_bias

    def filter_regressors(self, q, dq):
        """(W1, W2) with M dq = W1 theta + w10 and -C^T dq + g = W2 theta + w20 (exact)."""
        return self.momentum_regressor(q, dq)[0], self.filter_bias(q, dq)[0]

    def mass_matrix(self, q, theta):
        """M(q; pi(theta)), n x n (CRBA)."""
        theta = self._theta(theta)
        ws = self._kin(q)
        M = np.zeros((self.n, self.n))
        _chain.chain_mass(self.ints, self.reals, ws, theta, M)
        return M

    def forward_dynamics(self, q, dq, tau, theta):
        """ddq = M^-1 (tau - C dq - g) for pi(theta) (ABA)."""
        q, dq, tau = self._q(q), self._q(dq, "dq"), self._q(tau, "tau")
        theta = self._theta(theta)
        ddq = np.zeros(self.n)
        _chain.chain_forward(self.ints, self.reals, self.new_workspace(), q, dq, tau, theta, ddq)
        return ddq

    def inverse_dynamics(self, q, dq, ddq, theta):
        """tau = M ddq + C dq + g for pi(theta)."""
        theta = self._theta(theta)
        Y, y0 = self.affine_regressor(q, dq, dq, ddq)
        return Y @ theta + y0

    def gravity(self, q, theta):
        """g(q) for pi(theta)."""
        theta = self._theta(theta)
        z = np.zeros(self.n)
        Y, y0 = self.affine_regressor(q, z, z, z)
        return Y @ theta + y0

    def coriolis_matrix(self, q, dq, theta):
        """The Christoffel C(q, dq), column j = Y(q, dq, e_j, 0) theta + y0 - g(q)."""
        theta = self._theta(theta)
        dq = self._q(dq, "dq")
        ws = self._kin(q)
        z = np.zeros(self.n)
        Y = np.zeros((self.n, self.p))
        y0 = np.zeros(self.n)
        _chain.chain_regressor(self.ints, self.reals, ws, z, z, z, Y, y0)
        g = Y @ theta + y0
        C = np.zeros((self.n, self.n))
        e = np.zeros(self.n)
        for j in range(self.n):
            e[:] = 0.0
            e[j] = 1.0
            _chain.chain_regressor(self.ints, self.reals, ws, dq, e, z, Y, y0)
            C[:, j] = Y @ theta + y0 - g
        return C

    def __repr__(self) -> str:
        return f"SerialChain({self.name!r}, n={self.n}, p={self.p})"
