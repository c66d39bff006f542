"""Robots by name or URDF, with their uncertain parameters stated in physical terms.

:func:`make_robot` is what a config's ``[plant]`` table builds (``study.config``,
``study.scenario``); it is also the Python way to the same robots.

1. ``robot``: a name of ``registry.ROBOT`` ("two_link_planar", the paper's arm of eq. (4);
   "ur5", "panda", bundled through example-robot-data, the Panda without its fingers) or
   ``{"urdf": path, "joints": [...]}`` (any serial URDF arm; ``joints`` keeps those joints,
   named in the chain's order, and locks the others at their neutral position; a relative
   path is taken from ``base_dir``) or ``{"example": name, "joints": [...]}`` (any robot of
   example-robot-data whose chain, after ``joints``, is serial).  The URDF intake
   (``models.urdf_intake``, ``SerialChain.check_inertias``) refuses non-finite or
   unphysical inertias, mimic joints, armature, joints out of order, and a model with no
   movable joint, naming the link or joint.
2. What is uncertain (URDF arms only; at most one of the two):
   * ``payload = {"frame": ..., "parameters": "mass" | "mass_com" | "inertia", "com": [...]}``:
     a load on ``frame`` (default: the last joint's frame, the tool flange), theta its mass
     (kg), or its mass and first moments (kg, kg m), or its 10 inertial parameters, in
     that frame (``SerialChain.with_payload``);
   * ``links = [...]``: those links' full inertial parameters (``SerialChain.with_links``).
   With neither, a URDF arm's payload mass on the flange is uncertain (the common case).
3. Errors are :class:`RobotSpecError` (a ``ValueError``) whose ``field`` says which key is
   wrong ("robot", "robot.urdf", "robot.joints", "payload.frame", "links", ...), so the
   config layer can name the whole path.
4. Built robots are cached (same spec and, for a URDF, the same file modification time
   and size: same object): they are immutable, and sweeps build thousands of scenarios.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from ..registry import PAYLOAD_PARAMETERS, ROBOT
from .robot import Robot, TwoLinkPlanar

__all__ = ["make_robot", "RobotSpecError"]


class RobotSpecError(ValueError):
    """A bad robot spec; ``field`` is the key relative to the plant table."""

    def __init__(self, field: str, problem: str):
        self.field, self.problem = field, problem
        super().__init__(f"{field}: {problem}")


def make_robot(robot="two_link_planar", *, payload=None, links=None, base_dir=None) -> Robot:
    """The robot of contract 1-2 (see the module docstring)."""
    if isinstance(robot, dict):
        robot = dict(robot)
        if "urdf" in robot:
            p = Path(robot["urdf"])
            if not p.is_absolute() and base_dir is not None:
                p = Path(base_dir) / p
            robot["urdf"] = str(p.resolve())
    stamp = None  # an edited URDF is a new robot, not the cached one
    if isinstance(robot, dict) and "urdf" in robot:
        try:
            st = Path(robot["urdf"]).stat()
            stamp = [st.st_mtime_ns, st.st_size]
        except OSError:
            pass
    spec = json.dumps({"robot": robot, "payload": payload, "links": links, "file": stamp}, sort_keys=True,
                      default=str)
    return _cached(spec)


@lru_cache(maxsize=64)
def _cached(spec: str) -> Robot:
    d = json.loads(spec)
    robot, payload, links = d["robot"], d["payload"], d["links"]
    if robot == "two_link_planar":
        if payload is not None or links is not None:
            raise RobotSpecError("payload" if payload is not None else "links",
                                 "the paper's two-link arm has theta = (m1 l^2, m2 l^2) uncertain already; "
                                 "payload and links are for URDF arms")
        return TwoLinkPlanar()
    if payload is not None and links is not None:
        raise RobotSpecError("links", "give either payload or links, not both")
    try:
        from . import serial_chain as sc
    except ImportError as exc:  # pragma: no cover - hsmc[robotics] is in hsmc[all]
        raise RobotSpecError("robot", f"URDF robots need hsmc[robotics] (pin, example-robot-data): {exc}") from None
    model, name, urdf_path = _model(robot, sc)
    chain = _chain(sc.SerialChain, model, name, payload, links)
    chain.urdf_path = urdf_path  # MuJoCo plants load the same file (None: a bundled robot)
    return chain


def _model(robot, sc):
    """(Pinocchio model, name, URDF path or None) of a robot spec; RobotSpecError naming the field."""
    if isinstance(robot, str):
        if robot not in ROBOT:
            raise RobotSpecError("robot", f"unknown robot {robot!r}; expected one of {', '.join(ROBOT.names)} "
                                          "or {{ urdf = \"path.urdf\" }} or {{ example = \"xarm7\" }}")
        return sc.example_model(robot), robot, None  # the bundled arms, as they always were
    key = "robot.example" if "example" in robot else "robot.urdf"
    try:
        if "example" in robot:
            model, path = sc.example_robot_model(robot["example"], robot.get("joints"))
            name = robot["example"]
        else:
            model, path = sc.load_urdf(robot["urdf"], robot.get("joints")), robot["urdf"]
            name = Path(robot["urdf"]).stem
        probe = sc.SerialChain(model, name=name)
    except sc.JointsError as exc:
        raise RobotSpecError("robot.joints", str(exc)) from None
    except ValueError as exc:
        raise RobotSpecError(key, str(exc)) from None
    try:
        probe.check_inertias()
    except ValueError as exc:
        raise RobotSpecError(key, f"not a physical arm: {exc}") from None
    return model, name, path


def _chain(cls, model, name, payload, links):
    """The SerialChain with the uncertain parameters of contract 2."""
    try:
        if links is not None:
            return cls.with_links(model, links, name=name)
        payload = payload or {}
        parameters = payload.get("parameters", "mass")
        if parameters not in PAYLOAD_PARAMETERS:
            raise RobotSpecError("payload.parameters", f"expected one of {', '.join(PAYLOAD_PARAMETERS.names)} "
                                                       f"(got {parameters!r})")
        return cls.with_payload(model, frame=payload.get("frame"), parameters=parameters,
                                com=payload.get("com", (0.0, 0.0, 0.0)), name=name,
                                gyration=payload.get("gyration"))
    except RobotSpecError:
        raise
    except ValueError as exc:
        msg = str(exc)
        field = ("payload.frame" if "frame" in msg else "payload.gyration" if "gyration" in msg else
                 "payload.com" if "com" in msg else
                 "links" if "link" in msg else "robot")
        raise RobotSpecError(field, msg) from None
