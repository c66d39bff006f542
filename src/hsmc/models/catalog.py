"""Robots by name or URDF, with their uncertain parameters stated in physical terms.

:func:`make_robot` is what a config's ``[plant]`` table builds (``study.config``,
``study.scenario``); it is also the Python way to the same robots.

1. ``robot``: a name of ``registry.ROBOT`` ("two_link_planar", the paper's arm of eq. (4);
   "ur5", "panda", bundled through example-robot-data, the Panda without its fingers) or
   ``{"urdf": path, "joints": [...]}`` (any serial URDF arm; ``joints`` keeps those joints
   and locks the others at their neutral position; a relative path is taken from
   ``base_dir``).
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
4. Built robots are cached (same spec, same object): they are immutable, and sweeps
   build thousands of scenarios.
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
    spec = json.dumps({"robot": robot, "payload": payload, "links": links}, sort_keys=True, default=str)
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
        from .serial_chain import SerialChain, example_model, load_urdf
    except ImportError as exc:  # pragma: no cover - hsmc[robotics] is in hsmc[all]
        raise RobotSpecError("robot", f"URDF robots need hsmc[robotics] (pin, example-robot-data): {exc}") from None
    if isinstance(robot, str):
        if robot not in ROBOT:
            raise RobotSpecError("robot", f"unknown robot {robot!r}; expected one of {', '.join(ROBOT.names)} "
                                          "or {{ urdf = \"path.urdf\" }}")
        model, name = example_model(robot), robot
    else:
        try:
            model = load_urdf(robot["urdf"], robot.get("joints"))
        except ValueError as exc:
            raise RobotSpecError("robot.joints" if "no joint named" in str(exc) else "robot.urdf", str(exc)) from None
        name = Path(robot["urdf"]).stem
    urdf_path = None if isinstance(robot, str) else robot["urdf"]
    try:
        if links is not None:
            chain = SerialChain.with_links(model, links, name=name)
        else:
            payload = payload or {}
            parameters = payload.get("parameters", "mass")
            if parameters not in PAYLOAD_PARAMETERS:
                raise RobotSpecError("payload.parameters", f"expected one of {', '.join(PAYLOAD_PARAMETERS.names)} "
                                                           f"(got {parameters!r})")
            chain = SerialChain.with_payload(model, frame=payload.get("frame"), parameters=parameters,
                                             com=payload.get("com", (0.0, 0.0, 0.0)), name=name)
        chain.urdf_path = urdf_path  # MuJoCo plants load the same file (None: a bundled robot)
        return chain
    except RobotSpecError:
        raise
    except ValueError as exc:
        msg = str(exc)
        field = ("payload.frame" if "frame" in msg else "payload.com" if "com" in msg else
                 "links" if "link" in msg else "robot")
        raise RobotSpecError(field, msg) from None
