"""Universal Robots through ur_rtde's direct torque (``pip install 'hsmc[ur]'``).

    link = URLink("192.168.1.10")
    result = hsmc.deploy.link.run(link, SafetyLayer(RealtimeController("ur5.toml"), limits))

Contract (ur_rtde's names; docs/deploy.md):

1. ``connect`` checks the PolyScope version where it can (``DashboardClient.polyscopeVersion``):
   direct torque needs >= 5.23 (UR's client library), ur_rtde's friction scales >= 5.26
   (its control script sends ``direct_torque`` only from there); older is a LinkError, an
   unreadable version a warning.  Then ``RTDEControlInterface(host, frequency)`` (500 Hz)
   and ``RTDEReceiveInterface``; ``watchdog_frequency`` (Hz, None: off) sets ur_rtde's
   watchdog, kicked every cycle.
2. ``read`` starts the cycle (``initPeriod``) and reads ``getActualQ`` / ``getActualQd``;
   t is the robot's clock (``getTimestamp``) since the first read; no measured torque.  ``write`` sends ``directTorque(command, viscous_scale, coulomb_scale)`` and
   waits out the period (``waitPeriod``).  UR adds its own gravity compensation (with the
   payload set on the robot: ``theta_robot`` must be that load), so the command is the
   controller's torque minus g(q; theta_robot) (``RealtimeController.set_output``); the
   scales are the share of UR's friction model it adds (0: none, 1: all; UR's defaults).
   A refused command (``directTorque`` False: program stopped, protective stop) is a
   LinkError that ends the run.
3. ``hold`` sends zero torque (the arm floats on UR's gravity compensation), then
   ``stopScript``.
4. ur_rtde 1.6.2 and 1.6.3 take ``directTorque(torque, friction_comp)`` (a switch, no
   scales): the adapter falls back to it with a warning.  ur_rtde 1.6.5's control script
   reads the scales into one variable and passes another, all zeros, so no friction
   compensation is applied whatever the scales: a warning says so.
"""

from __future__ import annotations

import re
import sys

import numpy as np

from .link import Link, LinkError, require

__all__ = ["URLink", "UR_VISCOUS_SCALE", "UR_COULOMB_SCALE", "polyscope_version"]

#: UR's default friction compensation scales for direct torque (0: none, 1: full)
UR_VISCOUS_SCALE = (0.9, 0.9, 0.8, 0.9, 0.9, 0.9)
UR_COULOMB_SCALE = (0.8, 0.8, 0.7, 0.8, 0.8, 0.8)
#: direct torque at all; ur_rtde's friction scales
MIN_POLYSCOPE, MIN_POLYSCOPE_SCALES = (5, 23), (5, 26)


def polyscope_version(text: str) -> tuple[int, int] | None:
    """(major, minor) of a ``polyscopeVersion()`` answer such as "URSoftware 5.26.0.1234 (...)"."""
    m = re.search(r"(\d+)\.(\d+)", str(text))
    return (int(m.group(1)), int(m.group(2))) if m else None


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


class URLink(Link):
    """A UR arm (e-Series) through ur_rtde (module docstring)."""

    gravity_compensated = True
    name = "UR (ur_rtde directTorque)"

    def __init__(self, host: str, frequency: float = 500.0, viscous_scale=UR_VISCOUS_SCALE,
                 coulomb_scale=UR_COULOMB_SCALE, theta_robot=None, watchdog_frequency: float | None = None,
                 modules: dict | None = None, warn=_warn):
        self.host, self.rate = host, float(frequency)
        for name, s in (("viscous_scale", viscous_scale), ("coulomb_scale", coulomb_scale)):
            a = np.asarray(s, dtype=float)
            if a.shape != (6,) or np.any(a < 0) or np.any(a > 1):
                raise ValueError(f"{name} must be 6 values in [0, 1], one per joint (got {s!r})")
        self.viscous, self.coulomb = [float(x) for x in viscous_scale], [float(x) for x in coulomb_scale]
        self.theta_robot = theta_robot
        self.watchdog_frequency = watchdog_frequency
        self._modules, self._warn = modules, warn
        self._scales = True
        self.control = self.receive = None

    def connect(self) -> None:
        rc = require("rtde_control", "ur", self._modules)
        rr = require("rtde_receive", "ur", self._modules)
        self._check_version()
        self._check_ur_rtde()
        self.control = rc.RTDEControlInterface(self.host, self.rate)
        self.receive = rr.RTDEReceiveInterface(self.host, self.rate)
        if self.watchdog_frequency:
            self.control.setWatchdog(float(self.watchdog_frequency))
        self._t0 = None

    def _check_version(self) -> None:
        try:
            dc = require("dashboard_client", "ur", self._modules)
            client = dc.DashboardClient(self.host)
            client.connect()
            version = polyscope_version(client.polyscopeVersion())
            client.disconnect()
        except Exception as exc:  # noqa: BLE001 - the check is best effort: said, not fatal
            self._warn(f"could not read the PolyScope version ({type(exc).__name__}); direct torque needs "
                       f"PolyScope >= {MIN_POLYSCOPE[0]}.{MIN_POLYSCOPE[1]}")
            return
        if version is None or version < MIN_POLYSCOPE:
            raise LinkError(f"{self.host}: PolyScope {version} has no direct torque control; it needs >= "
                            f"{MIN_POLYSCOPE[0]}.{MIN_POLYSCOPE[1]} (UR's client library documents 5.23.0 / 10.10.0)")
        if version < MIN_POLYSCOPE_SCALES:
            self._warn(f"PolyScope {version[0]}.{version[1]}: ur_rtde sends direct_torque with friction scales "
                       f"only for >= {MIN_POLYSCOPE_SCALES[0]}.{MIN_POLYSCOPE_SCALES[1]}")

    def _check_ur_rtde(self) -> None:
        if self._modules is not None:
            return
        try:
            from importlib.metadata import version
            v = version("ur-rtde")
        except Exception:  # noqa: BLE001
            return
        if v == "1.6.5":
            self._warn("ur-rtde 1.6.5's control script passes all-zero friction scales to direct_torque whatever "
                       "viscous_scale / coulomb_scale say (read from its script); 1.6.4 passes them")

    def read(self):
        self._cycle = self.control.initPeriod()
        q = np.asarray(self.receive.getActualQ(), dtype=float)
        dq = np.asarray(self.receive.getActualQd(), dtype=float)
        now = float(self.receive.getTimestamp())
        if self._t0 is None:
            self._t0 = now
        return now - self._t0, q, dq, None

    def write(self, command) -> None:
        tau = command.tolist()
        if self._scales:
            try:
                ok = self.control.directTorque(tau, self.viscous, self.coulomb)
            except TypeError:  # ur_rtde 1.6.2 / 1.6.3: directTorque(torque, friction_comp)
                self._scales = False
                self._warn("this ur_rtde has directTorque(torque, friction_comp): friction scales need ur-rtde "
                           ">= 1.6.4; using friction_comp = True")
                ok = self.control.directTorque(tau, True)
        else:
            ok = self.control.directTorque(tau, True)
        if not ok:
            raise LinkError(f"{self.host}: directTorque was refused (the program stopped: protective stop, "
                            "E-stop or watchdog)")
        if self.watchdog_frequency:
            self.control.kickWatchdog()
        self.control.waitPeriod(self._cycle)

    def hold(self) -> None:
        if self.control is None:
            return
        try:
            zero = [0.0] * 6
            if self._scales:
                self.control.directTorque(zero, self.viscous, self.coulomb)
            else:
                self.control.directTorque(zero, True)
        finally:
            self.control.stopScript()

    def close(self) -> None:
        for iface in (self.control, self.receive):
            if iface is not None and hasattr(iface, "disconnect"):
                iface.disconnect()
