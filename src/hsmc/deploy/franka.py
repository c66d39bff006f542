"""Franka arms through pylibfranka (the active torque interface) or franky
(``pip install 'hsmc[franka]'``).

Contract (the libraries' names; docs/deploy.md):

1. :class:`FrankaLink` (pylibfranka): ``Robot(host)``, the collision thresholds,
   ``start_torque_control()``; ``read`` is ``readOnce()`` (it waits for the next 1 kHz
   cycle), t the sum of its Durations, and the measured torque ``tau_J`` (the
   torque-sensing arm's: the measured criterion reads it, ``RealtimeController``
   contract 3); ``write`` is ``writeOnce(Torques(command))``.  The command excludes gravity
   (the robot adds it, with the load set on the robot: ``theta_robot``).  This interface
   neither low-passes nor rate-limits the command (libfranka does that in its callback
   loop only) and the robot stops on a change faster than 1000 N m/s
   (``controller_torque_discontinuity``): the guard's rate limit must be within it
   (``max_torque_rate``; ``link.run`` checks).  ``hold`` sends the last command again with
   ``motion_finished`` (no jump) and stops the robot.
2. :class:`FrankyLink` (franky >= 2.0): a ``SimpleTorqueMotion`` moved asynchronously;
   ``read`` waits until ``Robot.state.time`` moves on (the robot's 1 kHz cycle), ``write``
   is ``set_torque``; no new state for ``state_timeout`` is a LinkError (the motion ended,
   with its own error first).  franky's loop rate-limits (``max_delta_tau`` per cycle) and
   low-passes (``cutoff_frequency``); it ends the motion when no torque came for
   ``signal_timeout``.  ``hold`` moves a ``TorqueStopMotion`` (a ramp into damping).
"""

from __future__ import annotations

import time

import numpy as np

from .link import Link, LinkError, require

__all__ = ["FrankaLink", "FrankyLink", "COLLISION_THRESHOLDS", "MAX_TORQUE_RATE"]

#: N m/s: the fastest change of the command the robot accepts (libfranka's kMaxTorqueRate, 1000 - kLimitEps)
MAX_TORQUE_RATE = 1000.0 - 1e-3

#: (lower torque, upper torque, lower force, upper force) thresholds of pylibfranka's examples
COLLISION_THRESHOLDS = ([100.0] * 7, [100.0] * 7, [100.0] * 6, [100.0] * 6)


class FrankaLink(Link):
    """A Franka arm through pylibfranka's active torque control (contract 1)."""

    rate = 1000.0
    gravity_compensated = True
    max_torque_rate = MAX_TORQUE_RATE
    name = "Franka (pylibfranka)"

    def __init__(self, host: str, theta_robot=None, collision=COLLISION_THRESHOLDS, modules: dict | None = None):
        self.host, self.theta_robot, self.collision, self._modules = host, theta_robot, collision, modules
        self.robot = self.active = None

    def connect(self) -> None:
        pl = require("pylibfranka", "franka", self._modules)
        self._lib = pl
        self.robot = pl.Robot(self.host)
        self.robot.set_collision_behavior(*self.collision)
        self.active = self.robot.start_torque_control()
        self._t = None
        self._last = [0.0] * 7

    def read(self):
        state, duration = self.active.readOnce()
        self._t = 0.0 if self._t is None else self._t + duration.to_sec()
        return (self._t, np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float),
                np.asarray(state.tau_J, dtype=float))

    def write(self, command) -> None:
        self._last = command.tolist()
        self.active.writeOnce(self._lib.Torques(self._last))

    def hold(self) -> None:
        if self.active is None:
            return
        try:  # the last command again, finishing the motion: no jump the robot's reflex would refuse
            last = self._lib.Torques(list(self._last))
            last.motion_finished = True
            self.active.writeOnce(last)
        except Exception:  # noqa: BLE001 - already stopped (a reflex): stop() below is what matters
            pass
        finally:
            self.robot.stop()


class FrankyLink(Link):
    """A Franka arm through franky's SimpleTorqueMotion (contract 2)."""

    rate = 1000.0
    gravity_compensated = True
    name = "Franka (franky)"

    def __init__(self, host: str, theta_robot=None, signal_timeout: float = 0.05, max_delta_tau: float = 1.0,
                 state_timeout: float = 0.1, modules: dict | None = None):
        self.host, self.theta_robot, self.state_timeout = host, theta_robot, float(state_timeout)
        self.signal_timeout, self.max_delta_tau, self._modules = signal_timeout, max_delta_tau, modules
        self.robot = self.motion = None

    def connect(self) -> None:
        fr = require("franky", "franka", self._modules)
        self._lib = fr
        self.robot = fr.Robot(self.host)
        self.motion = fr.SimpleTorqueMotion(signal_timeout=self.signal_timeout, max_delta_tau=self.max_delta_tau)
        self.robot.move(self.motion, asynchronous=True)
        self._t0 = None
        self._last = self.robot.state.time.to_sec()  # the first read waits for a fresh cycle too

    def read(self):
        give_up = time.monotonic() + self.state_timeout
        while True:  # the next cycle of the robot's own clock
            state = self.robot.state
            t = state.time.to_sec()
            if t > self._last:
                break
            if time.monotonic() > give_up:  # the motion ended: its error, if it has one, first
                self.robot.join_motion(0.0)
                raise LinkError(f"{self.host}: no new state for {self.state_timeout:g} s (the torque motion ended)")
            time.sleep(0.0001)
        self._last = t
        if self._t0 is None:
            self._t0 = t
        return (t - self._t0, np.asarray(state.q, dtype=float), np.asarray(state.dq, dtype=float),
                np.asarray(state.tau_J, dtype=float))

    def write(self, command) -> None:
        self.motion.set_torque(np.array(command, dtype=float))

    def hold(self) -> None:
        if self.robot is None:
            return
        try:
            self.robot.move(self._lib.TorqueStopMotion(), asynchronous=False)
        finally:
            try:
                self.robot.join_motion()
            except Exception:  # noqa: BLE001 - the motion may have ended with an error; reported by run()
                pass
