"""The safety layer around a real-time controller: limits, safe actions, a watchdog.

    rt = RealtimeController("configs/ur5_payload.toml")
    with SafetyLayer(rt, SafetyLimits.from_config(rt.scenario.config.deploy, rt)) as guard:
        guard.reset(q0, dq0)
        tau = guard.step(t, q, dq)       # the safe action once a limit tripped

Contract:

1. :class:`SafetyLimits` holds the settings (the ``[deploy]`` table of a config; each
   checked here, a bad one a ``ParameterError`` naming it).  Position, velocity and effort
   limits default to the model's ``limits`` (the URDF's, where the robot has them), inf
   where neither gives one.  The margins are taken off the position and velocity limits;
   a torque beyond the effort limit is clipped to it and trips beyond
   (1 + ``torque_trip_excess``) times it; the command's rate likewise against
   ``torque_rate`` and ``rate_trip_excess``.
2. :class:`SafetyLayer` wraps one :class:`~hsmc.deploy.realtime.RealtimeController`: it
   puts its limits into the controller's compiled sample (``deploy._rt``, contracts 3-5),
   so every check and the safe action run inside the one compiled call of ``step``,
   within the sample that finds the fault.  A trip is latched until :meth:`reset`; each
   is recorded once (:attr:`trips`: time, reason, message) in the controller's log.
3. :meth:`trip` latches from the caller's side (reason ``stopped`` by default: Ctrl-C,
   a stop button); the :class:`Watchdog` (started by ``with SafetyLayer(...)`` or
   :meth:`start_watchdog`) latches ``watchdog`` when no step arrived for ``watchdog``
   seconds and calls ``on_watchdog`` (e.g. an adapter's zero-torque command), from its own
   thread; the next step then returns the safe action.
"""

from __future__ import annotations

import dataclasses
import enum
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ParameterError
from ..registry import SAFE_ACTION, TRIP
from . import _rt
from .realtime import RealtimeController, describe_trip

__all__ = ["SafetyLimits", "SafetyLayer", "Reason", "Watchdog"]

#: the trip reasons (``registry.TRIP``) as an enum; NONE = 0
Reason = enum.IntEnum("Reason", {name.upper(): code for code, name in enumerate(TRIP.names)})


def _per_joint(name, value, n, default) -> np.ndarray:
    """``value`` (None: ``default``) as n floats."""
    a = np.array(default if value is None else value, dtype=np.float64, copy=True, order="C")  # owned, writable:
    if a.ndim == 0:  # one numba type for every bundle
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ParameterError(name, f"must be a scalar or {n} values, one per joint (got {value!r})")
    if np.any(np.isnan(a)):
        raise ParameterError(name, f"must not be NaN (got {value!r})")
    return a


def _robot_limits(model):
    """(lower, upper, velocity, effort) of the model's ``limits`` (inf where absent)."""
    n = model.n
    lim = getattr(model, "limits", None)
    out = []
    for field, fill in (("lower", -np.inf), ("upper", np.inf), ("velocity", np.inf), ("effort", np.inf)):
        v = getattr(lim, field, None) if lim is not None else None
        a = np.full(n, fill) if v is None else np.asarray(v, dtype=np.float64).reshape(n).copy()
        a[np.isnan(a)] = fill
        out.append(a)
    return out


@dataclass(frozen=True)
class SafetyLimits:
    """The safety layer's settings (contract 1); every length in SI units."""

    position_lower: Any = None  # rad, per joint; None: the model's limits
    position_upper: Any = None
    velocity: Any = None  # rad/s
    effort: Any = None  # N m
    position_margin: Any = 0.05  # rad inside the position limits
    velocity_margin: Any = 0.1  # rad/s below the velocity limits
    torque_rate: Any = None  # N m/s on the command (None: no limit)
    torque_trip_excess: float = 0.25  # a torque beyond (1 + this) x effort trips (below: clipped)
    rate_trip_excess: float = 1.0  # a command rate beyond (1 + this) x torque_rate trips
    tracking_error: Any = 0.5  # rad
    stale_samples: int = 20  # the same q and dq this many samples (0: off)
    min_period_ratio: float = 0.5  # a step sooner than this x T after the last is early
    max_period_ratio: float = 5.0  # later than this x T is late
    range_q: Any = None  # |q| beyond: a glitch (None: the position limits' largest |value| + pi, else 4 pi)
    range_dq: Any = None  # |dq| beyond: a glitch (None: 2 x the velocity limit, else 100 rad/s)
    safe_action: str = "damp"  # "damp" | "ramp"
    damping: Any = None  # N m s/rad (damp; None: the controller's Kd)
    ramp_time: float = 0.5  # s (ramp)
    watchdog: float = 0.02  # s without a step

    def __post_init__(self):
        for name in ("torque_trip_excess", "rate_trip_excess", "ramp_time"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ParameterError(name, f"must be a finite number >= 0 (got {v!r})")
        if not (isinstance(self.watchdog, (int, float)) and np.isfinite(self.watchdog) and self.watchdog > 0):
            raise ParameterError("watchdog", f"must be a finite time > 0 s (got {self.watchdog!r})")
        if not (isinstance(self.stale_samples, (int, np.integer)) and not isinstance(self.stale_samples, bool)
                and self.stale_samples >= 0):
            raise ParameterError("stale_samples", f"must be a whole number >= 0 (got {self.stale_samples!r})")
        lo, hi = self.min_period_ratio, self.max_period_ratio
        if not (isinstance(lo, (int, float)) and 0 < lo <= 1):
            raise ParameterError("min_period_ratio", f"must be in (0, 1] (got {lo!r})")
        if not (isinstance(hi, (int, float)) and 1 < hi < np.inf):
            raise ParameterError("max_period_ratio", f"must be finite and > 1 (got {hi!r})")
        if self.safe_action not in SAFE_ACTION:
            raise ParameterError("safe_action", f"must be one of {', '.join(SAFE_ACTION.names)} "
                                                f"(got {self.safe_action!r})")

    @classmethod
    def from_config(cls, deploy, rt: RealtimeController | None = None) -> "SafetyLimits":
        """The settings of a config's ``[deploy]`` table (``study.config.DeployConfig``), a
        bad value a ConfigError naming ``deploy.<field>``; with ``rt`` the bundle is built
        too, so what depends on the robot (lengths, margins against the limits) is checked."""
        from ..study.config import ConfigError
        fields = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in deploy.model_dump().items() if k in fields}
        try:
            limits = cls(**data)
            if rt is not None:
                limits.bundle(rt)
        except ParameterError as exc:
            raise ConfigError(f"deploy.{exc.name}", exc.problem) from None
        return limits

    def bundle(self, rt: RealtimeController) -> _rt.Limits:
        """The compiled limits for ``rt``'s model and controller (``deploy._rt.Limits``)."""
        model = rt.model
        n = model.n
        lo0, hi0, vel0, eff0 = _robot_limits(model)
        lo = _per_joint("position_lower", self.position_lower, n, lo0)
        hi = _per_joint("position_upper", self.position_upper, n, hi0)
        vel = _per_joint("velocity", self.velocity, n, vel0)
        eff = _per_joint("effort", self.effort, n, eff0)
        pm = _per_joint("position_margin", self.position_margin, n, 0.0)
        vm = _per_joint("velocity_margin", self.velocity_margin, n, 0.0)
        for name, a in (("position_margin", pm), ("velocity_margin", vm)):
            if np.any(a < 0) or not np.all(np.isfinite(a)):
                raise ParameterError(name, f"must be finite and >= 0 (got {a.tolist()})")
        if np.any(lo >= hi):
            j = int(np.argmax(lo >= hi))
            raise ParameterError("position_lower", f"must be below position_upper (joint {j + 1}: {lo[j]:g} >= "
                                                   f"{hi[j]:g})")
        q_lo, q_hi = lo + pm, hi - pm
        if np.any(q_lo >= q_hi):
            j = int(np.argmax(q_lo >= q_hi))
            raise ParameterError("position_margin", f"leaves no room on joint {j + 1} (limits [{lo[j]:g}, {hi[j]:g}] "
                                                    f"rad, margin {pm[j]:g})")
        for name, a in (("velocity", vel), ("effort", eff)):
            if np.any(a <= 0):
                raise ParameterError(name, f"must be > 0 (got {a.tolist()})")
        dq_max = vel - vm
        if np.any(dq_max <= 0):
            raise ParameterError("velocity_margin", f"must be below the velocity limits {vel.tolist()} rad/s")
        rate = _per_joint("torque_rate", self.torque_rate, n, np.inf)
        if np.any(rate <= 0):
            raise ParameterError("torque_rate", f"must be > 0 N m/s (got {rate.tolist()})")
        bound = np.maximum(np.abs(lo), np.abs(hi))
        range_q = _per_joint("range_q", self.range_q, n, np.where(np.isfinite(bound), bound + np.pi, 4 * np.pi))
        range_dq = _per_joint("range_dq", self.range_dq, n, np.where(np.isfinite(vel), 2 * vel, 100.0))
        e_max = _per_joint("tracking_error", self.tracking_error, n, np.inf)
        kd = getattr(getattr(rt.controller, "base", rt.controller), "kd")
        damping = _per_joint("damping", self.damping, n, kd)
        for name, a in (("range_q", range_q), ("range_dq", range_dq), ("tracking_error", e_max)):
            if np.any(a <= 0):
                raise ParameterError(name, f"must be > 0 (got {a.tolist()})")
        if np.any(damping < 0) or not np.all(np.isfinite(damping)):
            raise ParameterError("damping", f"must be finite and >= 0 N m s/rad (got {damping.tolist()})")
        return _rt.Limits(True, q_lo, q_hi, dq_max, range_q, range_dq, eff, eff * (1.0 + self.torque_trip_excess),
                          rate, rate * (1.0 + self.rate_trip_excess), e_max, int(self.stale_samples),
                          float(self.min_period_ratio), float(self.max_period_ratio),
                          SAFE_ACTION.code(self.safe_action), damping, float(self.ramp_time))


class Watchdog:
    """Calls ``on_expire()`` once when the controller's step counter has not moved for
    ``timeout`` seconds (after the first step), from a daemon thread polling every
    timeout / 4.  Costs the loop nothing: it reads the counter the step writes anyway."""

    def __init__(self, layer: "SafetyLayer", timeout: float, on_expire):
        self._layer, self.timeout, self._on_expire = layer, float(timeout), on_expire
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hsmc-watchdog", daemon=True)
        self.fired = False

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def _run(self):
        ints = self._layer.controller._guard.ints
        last, since = -1, time.monotonic()
        while not self._stop.wait(self.timeout / 4.0):
            steps, now = int(ints[_rt.G_STEPS]), time.monotonic()
            if steps != last:
                last, since = steps, now
                continue
            if steps > 0 and now - since >= self.timeout and not self.fired:
                self.fired = True
                self._layer.trip(Reason.WATCHDOG, now - since, self.timeout)
                if self._on_expire is not None:
                    self._on_expire()


class SafetyLayer:
    """The limits, safe actions and watchdog around one real-time controller (contracts 2, 3)."""

    def __init__(self, controller: RealtimeController, limits: SafetyLimits | None = None, on_watchdog=None):
        if not isinstance(controller, RealtimeController):
            raise TypeError(f"SafetyLayer wraps a RealtimeController (got {type(controller).__name__})")
        self.controller = controller
        self.limits = limits if limits is not None else SafetyLimits()
        controller.install_limits(self.limits.bundle(controller), self)
        self.on_watchdog = on_watchdog
        self.watchdog: Watchdog | None = None

    # ----- the loop -------------------------------------------------------------------
    def reset(self, q, dq) -> None:
        """The controller's reset (its state, the log) and the guard's: the latch released."""
        self.controller.reset(q, dq)
        if self.watchdog is not None:
            self.watchdog.fired = False

    def step(self, t, q, dq, out=None, tau_measured=None) -> np.ndarray:
        """The controller's step with the guard (one compiled call)."""
        return self.controller.step(t, q, dq, out, tau_measured)

    @property
    def command(self) -> np.ndarray:
        return self.controller.command

    # ----- trips ----------------------------------------------------------------------
    @property
    def tripped(self) -> Reason:
        return Reason(self.controller.tripped)

    @property
    def trips(self) -> list[dict]:
        return self.controller.log.trips

    def trip(self, reason: Reason = Reason.STOPPED, value: float = np.nan, limit: float = np.nan) -> None:
        """Latch ``reason`` from outside the step (contract 3); the next step acts on it."""
        g = self.controller._guard
        if g.ints[_rt.G_LATCH] != 0:
            return
        g.ints[_rt.G_JOINT] = -1
        g.reals[_rt.R_VALUE] = value
        g.reals[_rt.R_LIMIT] = limit
        g.ints[_rt.G_TRIPK] = g.ints[_rt.G_KPREV]
        g.reals[_rt.R_TTRIP] = g.reals[_rt.R_TPREV]
        g.cmd_trip[:] = g.cmd_prev
        g.ints[_rt.G_LATCH] = int(reason)  # last: a step running now sees the ramp's data first
        self._record_trip()

    def _record_trip(self) -> None:
        rt = self.controller
        g = rt._guard
        code = int(g.ints[_rt.G_LATCH])
        if any(tr["code"] == code and tr["k"] == int(g.ints[_rt.G_TRIPK]) for tr in rt.log.trips):
            return
        msg = describe_trip(code, int(g.ints[_rt.G_JOINT]), float(g.reals[_rt.R_VALUE]), float(g.reals[_rt.R_LIMIT]),
                            rt.n, getattr(rt.model, "joint_names", None))
        rt.log.trips.append({"t": float(g.reals[_rt.R_TTRIP]), "k": int(g.ints[_rt.G_TRIPK]), "code": code,
                             "reason": TRIP.name(code), "message": msg, "action": self.limits.safe_action})

    # ----- the watchdog ---------------------------------------------------------------
    def start_watchdog(self) -> Watchdog:
        if self.watchdog is None:
            self.watchdog = Watchdog(self, self.limits.watchdog, self.on_watchdog).start()
        return self.watchdog

    def stop_watchdog(self) -> None:
        if self.watchdog is not None:
            self.watchdog.stop()
            self.watchdog = None

    def __enter__(self):
        self.start_watchdog()
        return self

    def __exit__(self, *exc):
        self.stop_watchdog()
        return False
