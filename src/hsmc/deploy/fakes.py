"""Stand-ins for ur_rtde, pylibfranka and franky: the libraries' names and semantics over a
simulated arm, so the adapters' code runs in CI and in the rehearsal.

The names and semantics are the libraries' as documented and as read from their sources
(ur_rtde 1.6.x, ``librtde``'s control script; libfranka's ``active_torque_control.cpp`` and
``robot_impl.cpp``, pylibfranka 0.21; franky 2.0's bindings):

1. ``fake_ur_rtde(arm)`` -> {"rtde_control", "rtde_receive", "dashboard_client"}.
   ``RTDEControlInterface(host, frequency)`` (at most 500 Hz); ``directTorque(torque,
   viscous_scale, coulomb_scale)`` holds the torque until the next one (a late command
   leaves the last torque acting) and the robot adds its gravity compensation; a
   non-finite torque is a protective stop (False from then on); ``initPeriod`` /
   ``waitPeriod`` pace one period; ``setWatchdog(min_frequency)`` / ``kickWatchdog``: a
   protective stop after 1 / min_frequency without a kick; ``stopScript`` ends the
   program (the arm stands still); ``RTDEReceiveInterface.getActualQ`` / ``getActualQd``
   are lists.  ``DashboardClient.polyscopeVersion`` gives ``polyscope``.
2. ``fake_pylibfranka(arm)`` -> {"pylibfranka"}: ``Robot(ip).start_torque_control()`` gives
   an active control whose ``readOnce()`` waits for the next 1 ms cycle and returns
   (RobotState, Duration); ``writeOnce(Torques(tau))`` is the torque without gravity
   (the robot adds it) and is checked as libfranka and the robot do: a non-finite value
   (``checkFinite``) and a change faster than 1000 N m/s from the last command
   (``controller_torque_discontinuity``) raise ControlException and stop the arm; a cycle
   without a command keeps the last one, and more than ``max_missed`` in a row raise
   ``communication_constraints_violation`` (the fake's count: the real robot's tolerance is
   its own); ``readOnce``'s Duration is the time since the last ``readOnce``.  ``Torques.motion_finished`` ends the control; ``RobotState.tau_J`` is the
   torque acting (the command plus gravity).  The active interface does not low-pass or
   rate-limit (libfranka's callback loop does; this path does not call it).
3. ``fake_franky(arm)`` -> {"franky"}: ``Robot(ip).move(SimpleTorqueMotion(...),
   asynchronous=True)`` runs the arm's cycles in a thread at wall-clock rate; each cycle
   applies the last ``set_torque`` (gravity excluded) limited to ``max_delta_tau`` per cycle
   and low-passed at ``cutoff_frequency`` as libfranka's callback loop does
   (``lowpassFilter``); no ``set_torque`` for ``signal_timeout`` ends the motion with
   TorqueSignalTimeoutException (raised by ``join_motion``) and stops the arm;
   ``move(TorqueStopMotion())`` ramps to zero and ends it; ``Robot.state`` is the latest
   RobotState (q, dq, tau_J, time).
4. :class:`SimulatedArm` is the arm behind them in these tests: a plant integrated in
   virtual time, one control period per ``advance()``, gravity compensated with the
   robot's own model at ``theta_robot`` (the load the robot was told), events applied at
   their times; ``stop()`` engages the brakes (the arm stands still).  The rehearsal's arm
   (``deploy.rehearsal``) has the same five methods over shared memory, in wall-clock time.
"""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import numpy as np

from ..models.robot import advance as _advance
from .franka import MAX_TORQUE_RATE

__all__ = ["SimulatedArm", "fake_ur_rtde", "fake_pylibfranka", "fake_franky"]


class SimulatedArm:
    """An arm in virtual time (contract 4)."""

    def __init__(self, plant, theta, q0, dq0, period: float, substeps: int = 1, theta_robot=None, events=(),
                 model=None):
        self.plant, self.model = plant, model if model is not None else plant
        self.n = plant.n
        self.period, self.substeps = float(period), int(substeps)
        self.theta = np.array(theta, dtype=float)
        self.theta_robot = np.array(self.theta if theta_robot is None else theta_robot, dtype=float)
        self.q, self.dq = np.array(q0, dtype=float), np.array(dq0, dtype=float)
        self.events = sorted(((float(ev.time), np.array(ev.theta, dtype=float)) for ev in events),
                             key=lambda e: e[0])
        self.t = 0.0
        self.cycles = 0
        self.cmd = np.zeros(self.n)
        self.tau = self.gravity(self.q)  # the torque acting: the command plus gravity compensation
        self.stopped = False

    def gravity(self, q) -> np.ndarray:
        """The robot's own gravity compensation at q (its model, its load setting)."""
        return np.asarray(self.model.gravity(q, self.theta_robot), dtype=float)

    def state(self):
        return self.t, self.q.copy(), self.dq.copy(), self.tau.copy()

    def command(self, cmd) -> None:
        self.cmd = np.array(cmd, dtype=float)

    def advance(self) -> None:
        """One control period with the command held (the brakes hold a stopped arm)."""
        h = self.period / self.substeps
        for _ in range(self.substeps):
            while self.events and self.events[0][0] <= self.t + 1e-12:
                self.theta = self.events.pop(0)[1]
            if self.stopped:
                self.dq[:] = 0.0
                self.tau = np.zeros(self.n)
            else:
                self.tau = self.cmd + self.gravity(self.q)
                self.q, self.dq = _advance(self.plant, self.q, self.dq, self.tau, self.theta, h)
            self.t += h
        self.cycles += 1

    def stop(self) -> None:
        self.stopped = True
        self.cmd = np.zeros(self.n)


def _finite(values) -> bool:
    return bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


# ----------------------------------------------------------------------------- ur_rtde

def fake_ur_rtde(arm, polyscope: str = "5.26.0", max_frequency: float = 500.0) -> dict:
    """The three ur_rtde modules over ``arm`` (contract 1)."""
    state = SimpleNamespace(running=False, commands=0, last_kick=0, watchdog=None, scales=None,
                            protective_stop=None)

    class RTDEControlInterface:
        FLAGS_DEFAULT = 1

        def __init__(self, hostname, frequency=-1.0, flags=1, ur_cap_port=50002, rt_priority=0):
            if frequency > max_frequency:
                raise RuntimeError(f"the robot's RTDE runs at most {max_frequency:g} Hz (got {frequency:g})")
            self.hostname, self.frequency = hostname, frequency if frequency > 0 else max_frequency
            state.running = True
            state.last_kick = arm.cycles

        def isConnected(self):
            return True

        def isProgramRunning(self):
            return state.running

        def initPeriod(self):
            return time.perf_counter()

        def waitPeriod(self, t_cycle_start):
            arm.advance()
            if state.watchdog is not None and state.running and \
                    arm.cycles - state.last_kick > self.frequency / state.watchdog:
                _protective_stop("RTDE watchdog: no kick in time")

        def directTorque(self, torque, viscous_scale=(0.9, 0.9, 0.8, 0.9, 0.9, 0.9),
                         coulomb_scale=(0.8, 0.8, 0.7, 0.8, 0.8, 0.8)):
            if not state.running:
                return False
            if len(torque) != arm.n:
                raise ValueError(f"directTorque needs {arm.n} torques (got {len(torque)})")
            if not _finite(torque):
                _protective_stop("non-finite torque")
                return False
            state.scales = (list(viscous_scale), list(coulomb_scale))
            state.commands += 1
            arm.command(torque)
            return True

        def setWatchdog(self, min_frequency=10.0):
            state.watchdog = float(min_frequency)
            return True

        def kickWatchdog(self):
            state.last_kick = arm.cycles
            return True

        def stopScript(self):
            state.running = False
            arm.stop()

        def disconnect(self):
            pass

    def _protective_stop(why):
        state.running = False
        state.protective_stop = why
        arm.stop()

    class RTDEReceiveInterface:
        def __init__(self, hostname, frequency=-1.0, variables=(), verbose=False, use_upper_range_registers=False):
            self.hostname = hostname

        def getActualQ(self):
            return arm.state()[1].tolist()

        def getActualQd(self):
            return arm.state()[2].tolist()

        def getTimestamp(self):
            return arm.state()[0]

        def isConnected(self):
            return True

        def disconnect(self):
            pass

    class DashboardClient:
        def __init__(self, hostname, port=29999, verbose=False):
            self.hostname = hostname

        def connect(self, timeout_ms=2000):
            pass

        def polyscopeVersion(self):
            return f"URSoftware {polyscope}.1234 (Jan 01 2026)"

        def disconnect(self):
            pass

    return {"rtde_control": SimpleNamespace(RTDEControlInterface=RTDEControlInterface, state=state),
            "rtde_receive": SimpleNamespace(RTDEReceiveInterface=RTDEReceiveInterface),
            "dashboard_client": SimpleNamespace(DashboardClient=DashboardClient)}


# ----------------------------------------------------------------------------- pylibfranka

class _Duration:
    def __init__(self, seconds):
        self._s = float(seconds)

    def to_sec(self):
        return self._s


class _RobotState:
    def __init__(self, t, q, dq, tau_j, tau_j_d):
        self.time, self.q, self.dq, self.tau_J, self.tau_J_d = _Duration(t), list(q), list(dq), list(tau_j), \
            list(tau_j_d)




def fake_pylibfranka(arm, max_missed: int = 20) -> dict:
    """The pylibfranka module over ``arm`` (contract 2)."""

    class ControlException(RuntimeError):
        pass

    class NetworkException(RuntimeError):
        pass

    class Torques:
        def __init__(self, tau_J):
            self.tau_J = list(tau_J)
            self.motion_finished = False

    class Model:
        def gravity(self, robot_state):
            return arm.gravity(np.asarray(robot_state.q, dtype=float)).tolist()

    def _state():
        t, q, dq, tau = arm.state()
        return _RobotState(t, q, dq, tau, arm.cmd)

    class ActiveControl:
        def __init__(self):
            self.finished = False
            self.written = True  # the robot's own zero command holds until the first write
            self.missed = 0
            self.last = np.zeros(arm.n)
            self.read_t, self.read_cycle = arm.t, arm.cycles

        def readOnce(self):
            """The next cycle's state and the time since the last readOnce; the cycles that
            passed without a new command (the caller was late) count as missed."""
            if self.finished:
                raise ControlException("readOnce must not be called after the motion has finished.")
            arm.advance()
            cycles = arm.cycles - self.read_cycle
            missed = cycles - 1 if self.written else cycles
            self.missed = self.missed + missed if missed > 0 else 0
            if self.missed > max_missed:
                arm.stop()
                self.finished = True
                raise ControlException("communication_constraints_violation")
            duration = arm.t - self.read_t
            self.read_t, self.read_cycle, self.written = arm.t, arm.cycles, False
            return _state(), _Duration(duration)

        def writeOnce(self, control_input):
            if self.finished:
                raise ControlException("writeOnce must not be called after the motion has finished.")
            tau = np.asarray(control_input.tau_J, dtype=float)
            if tau.shape != (arm.n,) or not _finite(tau):
                raise ControlException("Commanding value is infinite or NaN.")
            if np.any(np.abs(tau - self.last) > MAX_TORQUE_RATE * arm.period * (1 + 1e-9)):
                arm.stop()
                self.finished = True
                raise ControlException("controller_torque_discontinuity")
            self.last = tau
            arm.command(tau)
            self.written = True
            if control_input.motion_finished:
                self.finished = True

    class Robot:
        def __init__(self, robot_ip_address, realtime_config=None):
            self.ip = robot_ip_address
            self.collision = None

        def read_once(self):
            return _state()

        def set_collision_behavior(self, lower_torque, upper_torque, lower_force, upper_force):
            self.collision = (list(lower_torque), list(upper_torque), list(lower_force), list(upper_force))

        def load_model(self):
            return Model()

        def start_torque_control(self):
            self.active = ActiveControl()
            return self.active

        def stop(self):
            arm.stop()

    return {"pylibfranka": SimpleNamespace(Robot=Robot, Torques=Torques, ControlException=ControlException,
                                           NetworkException=NetworkException, Duration=_Duration)}


# ----------------------------------------------------------------------------- franky

def fake_franky(arm, cutoff_frequency: float = 100.0) -> dict:
    """The franky module over ``arm``, its cycles in a thread at wall-clock rate (contract 3)."""

    class TorqueSignalTimeoutException(Exception):
        pass

    class ControlException(Exception):
        pass

    class SimpleTorqueMotion:
        def __init__(self, initial_torque=None, signal_timeout=0.05, compensate_coriolis=False, max_delta_tau=1.0,
                     **_):
            self.torque = np.zeros(arm.n) if initial_torque is None else np.array(initial_torque, dtype=float)
            self.signal_timeout, self.max_delta_tau = signal_timeout, float(max_delta_tau)
            self.last_signal = None

        def set_torque(self, torque):
            self.torque = np.array(torque, dtype=float)
            self.last_signal = time.monotonic()

        def get_torque(self):
            return self.torque.copy()

    class TorqueStopMotion:
        def __init__(self, damping=None, ramp_duration=0.2, velocity_epsilon=0.02, max_duration=2.0,
                     compensate_coriolis=True, max_delta_tau=1.0):
            self.ramp_duration = ramp_duration

    class Robot:
        def __init__(self, fci_hostname, **_):
            self.fci_hostname = fci_hostname
            self._thread = None
            self._error = None
            self._stop = threading.Event()
            self._lock = threading.Lock()
            self._state = _state_of(arm)

        @property
        def state(self):
            with self._lock:
                return self._state

        def move(self, motion, asynchronous=False, limit_rate=False, cutoff_frequency=cutoff_frequency):
            if isinstance(motion, TorqueStopMotion):
                self._stop.set()
                self.join_motion()
                arm.stop()
                return
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, args=(motion, cutoff_frequency), daemon=True)
            self._thread.start()
            if not asynchronous:
                self.join_motion()

        def _loop(self, motion, cutoff):
            T = arm.period
            gain = T / (T + 1.0 / (2 * np.pi * cutoff)) if cutoff < 1000.0 else 1.0
            applied = np.zeros(arm.n)
            start, k = time.perf_counter(), 0
            while not self._stop.is_set():
                k += 1
                while time.perf_counter() < start + k * T:
                    time.sleep(0.0002)
                if motion.last_signal is not None and motion.signal_timeout is not None and \
                        time.monotonic() - motion.last_signal > motion.signal_timeout:
                    self._error = TorqueSignalTimeoutException(f"no torque for {motion.signal_timeout} s")
                    arm.stop()
                    return
                want = applied + np.clip(motion.torque - applied, -motion.max_delta_tau, motion.max_delta_tau)
                applied = gain * want + (1 - gain) * applied  # libfranka's lowpassFilter
                arm.command(applied)
                arm.advance()
                with self._lock:
                    self._state = _state_of(arm)

        def join_motion(self, timeout=None):
            if self._thread is not None:
                self._thread.join(timeout)
            if self._error is not None:
                err, self._error = self._error, None
                raise err
            return True

        def stop(self):
            self._stop.set()
            if self._thread is not None:
                self._thread.join(1.0)
            arm.stop()

    return {"franky": SimpleNamespace(Robot=Robot, SimpleTorqueMotion=SimpleTorqueMotion,
                                      TorqueStopMotion=TorqueStopMotion, ControlException=ControlException,
                                      TorqueSignalTimeoutException=TorqueSignalTimeoutException)}


def _state_of(arm):
    t, q, dq, tau = arm.state()
    return SimpleNamespace(time=_Duration(t), q=q, dq=dq, tau_J=tau, tau_J_d=arm.cmd.copy())
