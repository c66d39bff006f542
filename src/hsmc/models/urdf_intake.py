"""What the URDF intake reads and refuses before a model is built (docs/robots.md, "What the
URDF intake reads and refuses").

1. ``read_urdf_inertials(path)``: the ``<inertial>`` elements of a URDF, parsed here with
   ``xml.etree`` (urdfdom prints an error for a non-finite value and falls back to a
   massless link, so Pinocchio never sees it); ValueError naming the link for a value
   that is missing, not a number, non-finite, a negative mass, an inertia about the centre
   of mass that is not positive semidefinite or whose principal moments break the
   triangle inequality (I1 + I2 >= I3 for every ordering, relative tolerance 1e-9).
   ``urdf_inertial_problems(path)`` collects the same problems per link, and
   ``raise_for_moving_links(problems, model)`` raises the first on a link that moves with
   a joint of the built model (links welded to the base do not enter the dynamics).
2. ``check_body(what, mass, inertia_com)``: the same physical check on one body (used on
   a Pinocchio model's inertias and on pi(theta) by ``hsmc.testing.check_robot``).
3. ``mimic_joints(path)``: the joints with a ``<mimic>`` element.
4. ``quiet_stderr()``: file descriptor 2 redirected to a temporary file around a call into
   C++ (urdfdom writes its errors there); the captured text is returned on exit in
   ``.text`` so a caller can say what was wrong in its own line.
5. ``branch_point(model)``: None for a serial Pinocchio model, else a sentence naming the
   joint where it branches (two joints share that parent).
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

__all__ = ["read_urdf_inertials", "urdf_inertial_problems", "raise_for_moving_links", "check_body", "mimic_joints",
           "quiet_stderr", "branch_point",
           "inertia_from_params", "TRIANGLE_RTOL"]

TRIANGLE_RTOL = 1e-9  # relative to the largest principal moment (URDFs round their inertias)


def _root(path):
    try:
        root = ET.parse(os.fspath(path)).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not a URDF: not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise ValueError(f"{path}: not a URDF (root element <{root.tag}>, expected <robot>)")
    return root


def _floats(text, count, what):
    parts = (text or "").split()
    if len(parts) != count:
        raise ValueError(f"{what} must be {count} numbers (got {text!r})")
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise ValueError(f"{what} is not a number (got {text!r})") from None
    if not all(np.isfinite(vals)):
        raise ValueError(f"{what} is not finite (got {text!r})")
    return vals


def _rpy(r, p, y) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def check_body(what: str, mass: float, inertia) -> None:
    """Contract 2: ``inertia`` about the centre of mass (3 x 3, any frame)."""
    I = np.asarray(inertia, dtype=np.float64)
    if not (np.isfinite(mass) and np.isfinite(I).all()):
        raise ValueError(f"{what}: the mass or inertia is not finite")
    if mass < 0:
        raise ValueError(f"{what}: negative mass {mass:g} kg")
    w = np.linalg.eigvalsh(0.5 * (I + I.T))
    scale = max(float(np.abs(w).max()), 0.0)
    tol = TRIANGLE_RTOL * scale
    if w[0] < -tol:
        raise ValueError(f"{what}: the inertia is not positive semi-definite (principal moments "
                         f"{', '.join(f'{x:.6g}' for x in w)} kg m^2)")
    if w[0] + w[1] < w[2] - tol:
        raise ValueError(f"{what}: the principal moments {', '.join(f'{x:.6g}' for x in w)} kg m^2 break the "
                         f"triangle inequality ({w[0]:.6g} + {w[1]:.6g} < {w[2]:.6g}): no rigid body has them")


def _link_inertial(link):
    """(mass, com, inertia about the com in the link frame) of one <link>, or None; ValueError."""
    name = link.get("name", "?")
    inertial = link.find("inertial")
    if inertial is None:
        return None
    what = f"link {name!r}"
    mass_el = inertial.find("mass")
    if mass_el is None:
        raise ValueError(f"{what}: <inertial> has no <mass>")
    mass = _floats(mass_el.get("value"), 1, f"{what}: <mass value>")[0]
    origin = inertial.find("origin")
    xyz = _floats(origin.get("xyz", "0 0 0"), 3, f"{what}: <inertial><origin xyz>") if origin is not None else [0.0] * 3
    rpy = _floats(origin.get("rpy", "0 0 0"), 3, f"{what}: <inertial><origin rpy>") if origin is not None else [0.0] * 3
    in_el = inertial.find("inertia")
    if in_el is None:
        raise ValueError(f"{what}: <inertial> has no <inertia>")
    v = {k: _floats(in_el.get(k, "0"), 1, f"{what}: <inertia {k}>")[0]
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    Ii = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    check_body(what, mass, Ii)
    R = _rpy(*rpy)
    return mass, np.array(xyz), R @ Ii @ R.T


def urdf_inertial_problems(path) -> dict:
    """Contract 1 without raising: {link name: the problem} for every link whose <inertial>
    is not physical (a malformed file still raises ValueError)."""
    out = {}
    for link in _root(path).iter("link"):
        try:
            _link_inertial(link)
        except ValueError as exc:
            out[link.get("name", "?")] = str(exc)
    return out


def read_urdf_inertials(path) -> dict:
    """Contract 1: {link name: (mass, com (3,), inertia about the com in the link frame (3, 3))}."""
    out = {}
    for link in _root(path).iter("link"):
        value = _link_inertial(link)
        if value is not None:
            out[link.get("name", "?")] = value
    return out


def raise_for_moving_links(problems: dict, model) -> None:
    """The first problem of ``urdf_inertial_problems`` on a link that moves with a joint of
    ``model`` (the built, reduced Pinocchio model): ValueError.  A link welded to the base
    (its body frame on the universe) does not enter the dynamics and is let through."""
    for link, problem in problems.items():
        if model.existFrame(link) and int(model.frames[model.getFrameId(link)].parentJoint) == 0:
            continue
        raise ValueError(problem)


def inertia_from_params(pi) -> tuple:
    """(mass, inertia about the centre of mass) of Pinocchio's 10 dynamic parameters (m, m c,
    inertia about the frame origin: xx, xy, yy, xz, yz, zz); a massless body with a first
    moment has no centre of mass: ValueError."""
    pi = np.asarray(pi, dtype=np.float64)
    m, h = float(pi[0]), pi[1:4]
    xx, xy, yy, xz, yz, zz = pi[4:]
    Io = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    if m == 0.0:
        if np.abs(h).max() > 0:
            raise ValueError(f"a first moment {h.tolist()} kg m without mass")
        return m, Io
    c = h / m
    return m, Io - m * ((c @ c) * np.eye(3) - np.outer(c, c))


def mimic_joints(path) -> list:
    """Contract 3."""
    return [j.get("name", "?") for j in _root(path).iter("joint") if j.find("mimic") is not None]


class quiet_stderr:
    """Contract 4: ``with quiet_stderr() as err: ...``; then ``err.text``."""

    def __enter__(self):
        self.text = ""
        self._file = tempfile.TemporaryFile(mode="w+b")
        try:
            import sys
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 - a replaced sys.stderr
            pass
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, *exc):
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode("utf-8", "replace").strip()
        self._file.close()
        return False


def branch_point(model):
    """Contract 5."""
    children = {}
    for i in range(1, int(model.njoints)):
        children.setdefault(int(model.parents[i]), []).append(model.names[i])
    for parent in sorted(children):
        kids = children[parent]
        if len(kids) > 1:
            where = "the base (universe)" if parent == 0 else f"joint {model.names[parent]!r}"
            return (f"the chain branches at {where}: joints {', '.join(map(repr, kids))} follow it; keep one "
                    f"branch with joints = [...] (the others are locked)")
    return None
