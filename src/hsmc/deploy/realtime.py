"""RealtimeController: the simulator's controller, stepped by a robot's own control loop.

    rt = RealtimeController("configs/ur5_payload.toml")
    rt.reset(q0, dq0)
    tau = rt.step(t, q, dq)          # every control period, t = time since the start (s)
    rt.save("run.csv")               # the log: the usual trajectory CSV / Parquet, atomically

Contract:

1. Built from a scenario (a :class:`hsmc.Scenario` or its TOML file) or from a controller
   object with a reference, a control period and a duration.  The controller must be a
   built-in compiled one that needs nothing from the plant: adaptive / classical SMC, the
   hybrid SMC with the measured criterion, or a baseline with its compiled sample (PD plus
   gravity, super-twisting, switching and tuning, composite adaptation, concurrent
   learning: ``control._baselines``).  Computed torque and the oracle criterion read the
   plant's true theta, which a robot does not have: refused in one line.
2. ``step`` is one call of the compiled sample (``deploy._rt``, contracts 1-6): the same
   control sample as ``Scenario.run()``, so fed the simulator's measured q, q̇ in order at
   t_k = k T it returns the simulator's torques to the bit (tests/test_deploy.py).  The
   reference is the scenario's, sampled on the control grid once at construction (the
   samples ``Scenario.run()`` uses); ``step(t)`` uses sample k = round(t / T).  After
   :meth:`reset` a step allocates nothing when q, q̇ (and ``tau_measured``) are float64
   arrays of n values; anything else is converted first (one allocation).  It returns the
   torque applied (the model's convention, gravity included), an internal buffer valid
   until the next step (``out`` receives a copy); :attr:`command` is what to send to a
   robot that compensates gravity itself (``set_output``).
3. ``tau_measured`` (a torque-sensing arm, the Franka's tau_J): the measured criterion's
   monitor reads it as the torque applied over the last period, instead of the torque
   the controller commanded.
4. Without a :class:`~hsmc.deploy.safety.SafetyLayer` nothing is checked: t outside the
   reference uses its nearest sample, and a non-finite input gives a non-finite torque.
5. :attr:`log` keeps the last ``log_samples`` samples (default: the run's and 1 s more, at
   most :data:`DEFAULT_LOG_SAMPLES`) and switches; ``save`` writes them
   as a trajectory file with :func:`hsmc.sim.results.csv_columns`' columns (theta, the
   plant's parameters, NaN unless given) and a JSON beside it (trips, switches, timing
   counters), each atomically.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .._io import atomic_open
from ..control import _step as S
from ..control.controllers import HybridSMC, SwitchRecord
from ..registry import TRIP
from ..sim.compiled import BUILT_IN_CONTROLLERS
from ..sim.results import FORMATS, Trajectory
from ..study.batch import strict_json
from . import _rt

__all__ = ["RealtimeController", "RingLog", "unsupported_reason", "DEFAULT_LOG_SAMPLES", "describe_trip"]

#: rows of the log by default (the run's samples, at most this many): 2 min at 1 kHz
DEFAULT_LOG_SAMPLES = 120_000
#: switches kept in the log
SWITCH_SLOTS = 4096
#: the controllers a robot can run (contract 1): the exact types sim.compiled runs, but computed torque,
#: which always reads the plant's theta (the hybrid's need depends on its criterion: unsupported_reason)
DEPLOYABLE = tuple(c for c in BUILT_IN_CONTROLLERS if c.requires_plant_truth is not True)


def unsupported_reason(controller) -> str | None:
    """Why ``controller`` cannot run on a robot (None: it can), contract 1."""
    if type(controller) not in DEPLOYABLE:
        return (f"controller {type(controller).__name__} has no compiled control sample that runs without the "
                "plant (adaptive SMC, classical SMC, the hybrid SMC with the measured criterion and the compiled "
                "baselines do)")
    if controller.requires_plant_truth:
        return "the oracle criterion reads the plant's true parameters, which a robot does not have; use kind = " \
               "\"measured\""
    if controller.model.compiled() is None:
        return f"the controller's model {type(controller.model).__name__} has no compiled form"
    return None


def _vec(x, n, name):
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have {n} values, one per joint (got shape {np.shape(x)})")
    return a


def off_limits(n: int) -> _rt.Limits:
    """The bundle of a controller without a safety layer: nothing is checked."""
    inf = lambda: np.full(n, np.inf)  # noqa: E731
    return _rt.Limits(False, np.full(n, -np.inf), inf(), inf(), inf(), inf(), inf(), inf(), inf(), inf(), inf(), 0,
                      0.0, np.inf, 0, np.zeros(n), 0.0)


def describe_trip(code: int, joint: int, value: float, limit: float, n: int, joint_names=None) -> str:
    """The one-line message of a trip (what was found, where, against which limit)."""
    name = TRIP.name(int(code))

    def jn(j):
        return joint_names[j] if joint_names is not None and 0 <= j < len(joint_names) else f"joint {j + 1}"
    msgs = {
        "nonfinite_input": lambda: "a non-finite measurement" + ("" if joint < 0 else f" at {jn(joint)}")
                                   + (f" (t = {value})" if joint < 0 else ""),
        "measurement_range": lambda: (f"{jn(joint % n)} measured {'q' if joint < n else 'dq'} = {value:.6g}, beyond "
                                      f"its range {limit:.6g} (a sensor glitch)"),
        "time_backwards": lambda: f"time went backwards by {-value:.6g} s",
        "time_early": lambda: f"a step {value:.6g} s after the last one (the same control sample, or < {limit:.6g} s)",
        "time_late": lambda: f"a step {value:.6g} s after the last one (more than {limit:.6g} s)",
        "stale_measurement": lambda: f"the same q and dq for {value:.0f} samples",
        "position_limit": lambda: f"{jn(joint)} at q = {value:.6g} rad, beyond its limit {limit:.6g} (margin included)",
        "velocity_limit": lambda: f"{jn(joint)} at |dq| = {abs(value):.6g} rad/s, beyond {limit:.6g} (margin included)",
        "tracking_error": lambda: f"{jn(joint)} tracking error {value:.6g} rad, beyond {limit:.6g}",
        "nonfinite_output": lambda: f"the controller's torque on {jn(joint)} is {value}",
        "torque_limit": lambda: f"{jn(joint)} torque {value:.6g} N m, beyond the trip level {limit:.6g}",
        "torque_rate": lambda: f"{jn(joint)} command rate {value:.6g} N m/s, beyond the trip level {limit:.6g}",
        "reference_end": lambda: f"t = {value:.6g} s is past the reference's end ({limit:.6g} s)",
        "watchdog": lambda: f"no step for {value:.6g} s (watchdog {limit:.6g} s)",
        "stopped": lambda: "stopped by the caller",
    }
    return f"{name}: {msgs.get(name, lambda: '')()}"


class RealtimeController:
    """A compiled controller stepped by a robot's loop (module docstring)."""

    def __init__(self, source, *, reference=None, period: float | None = None, duration: float | None = None,
                 log_samples: int | None = None, name: str | None = None):
        controller, samples, period, self.scenario = self._resolve(source, reference, period, duration)
        reason = unsupported_reason(controller)
        if reason is not None:
            raise ValueError(f"cannot run on a robot: {reason}")
        self.controller = controller
        self.model = model = controller.model
        self.n, self.p, self.period = model.n, model.p, float(period)
        self.name = name or (self.scenario.name if self.scenario is not None else "realtime")
        n, p = self.n, self.p
        f = lambda a: np.array(a, dtype=np.float64, copy=True, order="C")  # noqa: E731  (owned: one numba type)
        qd, dqd, ddqd = (f(x) for x in samples)
        for nm, a in (("q_d", qd), ("dq_d", dqd), ("ddq_d", ddqd)):
            if a.ndim != 2 or a.shape[1] != n or a.shape[0] != qd.shape[0] or a.shape[0] < 1:
                raise ValueError(f"the reference {nm} must be N x {n} samples on the control grid (got {a.shape})")
        self.samples = qd.shape[0]
        # the run, and 1 s of the safe action after it
        rows = min(self.samples + int(round(1.0 / self.period)), DEFAULT_LOG_SAMPLES) if log_samples is None \
            else int(log_samples)
        if rows < 0:
            raise ValueError(f"log_samples must be >= 0 (got {log_samples})")
        self._P = controller.params(self.period)
        self._X, self._W = S.new_state(n, p, self._P), S.new_work(n, p)
        form = model.compiled()
        self._rec, self._rws = form.record, form.workspace()
        self._ref = _rt.Ref(qd, dqd, ddqd)
        self._out = _rt.Output(False, np.zeros(p))
        self._guard = _rt.Guard(np.zeros(_rt.GUARD_INTS, np.int64), np.zeros(_rt.GUARD_REALS), np.zeros(n),
                                np.zeros(n), np.zeros(n), np.zeros(n))
        self._io = _rt.IO(np.zeros(n), np.zeros(n), np.zeros((n, p)), np.zeros(n), np.zeros(n), np.full(p, np.nan))
        self._log = _new_ring(rows, n, p)
        self._lim = off_limits(n)
        self._dummy = np.zeros(n)
        self._build()
        # load the compiled reset now (the first call of a cached function reads it from disk: 0.1-1 s),
        # so reset() on the robot, between its first state and its first step, is quick
        S.start_py(self._rec, self._rws, self._P, self._X, self._W, qd[0].copy(), np.zeros(n))
        self.log = RingLog(self)
        self.safety = None  # the SafetyLayer wrapping this controller, if any
        self._reset_done = False

    # ----- construction -------------------------------------------------------------
    @staticmethod
    def _resolve(source, reference, period, duration):
        from ..study.scenario import Scenario
        if isinstance(source, (str, os.PathLike)):
            source = Scenario.from_toml(source)
        if isinstance(source, Scenario):
            comp = source.components()
            return comp.controller, comp.reference.sample(comp.timing.grid()), comp.timing.control_period, source
        if reference is None or period is None or duration is None:
            raise ValueError("a controller object needs reference=, period= and duration= (or give a Scenario)")
        from ..sim.simulator import Timing
        timing = Timing(float(duration), float(period), float(period))
        return source, reference.sample(timing.grid()), float(period), None

    def _build(self):
        """The compiled box (``deploy._rt.RtBox``) and its entry point for this box's type."""
        self._box = _rt.make_box(self._rec, self._rws, self._P, self._X, self._W, self._ref, self._lim, self._out,
                                 self._guard, self._io, self._log)
        self._entry = _entry_point(self._box, self._dummy)

    def install_limits(self, limits: _rt.Limits, owner) -> None:
        """Put a safety layer's limits into the compiled sample (``SafetyLayer`` calls it)."""
        if self.safety is not None and self.safety is not owner:
            raise ValueError("this controller already has a safety layer")
        self._lim = limits
        self.safety = owner
        self._build()

    def set_output(self, gravity_compensated: bool, theta_robot=None) -> None:
        """The robot's convention (``deploy._rt`` contract 4): with ``gravity_compensated``
        the command is tau - g(q; theta_robot), theta_robot the load the robot compensates
        (default: the model's nominal theta, e.g. no payload)."""
        if theta_robot is None:
            nominal = getattr(self.model, "nominal_theta", None)
            theta_robot = nominal() if nominal is not None else np.zeros(self.p)
        th = np.array(theta_robot, dtype=np.float64, copy=True, order="C")  # owned: one numba type
        if th.shape != (self.p,) or not np.all(np.isfinite(th)):
            raise ValueError(f"theta_robot must be {self.p} finite values (got {theta_robot!r})")
        self._out = _rt.Output(bool(gravity_compensated), th)
        self._build()

    @property
    def gravity_compensated(self) -> bool:
        return self._out.gravity

    # ----- the loop -------------------------------------------------------------------
    def reset(self, q, dq) -> None:
        """The controller's state at the first sample (measured at q, q̇), the guard and the log
        cleared."""
        q, dq = _vec(q, self.n, "q"), _vec(dq, self.n, "dq")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise ValueError("reset needs finite q and dq")
        S.start_py(self._rec, self._rws, self._P, self._X, self._W, q, dq)
        g = self._guard
        g.ints[:] = 0
        g.reals[:] = 0.0
        g.cmd_prev[:] = 0.0
        g.cmd_trip[:] = 0.0
        g.q_last[:] = q
        g.dq_last[:] = dq
        self._io.tau[:] = 0.0
        self._io.cmd[:] = 0.0
        self.log.clear()
        self._reset_done = True

    def warm(self, steps: int = 20) -> None:
        """A few steps on the reference's first sample, then the state cleared (reset needed
        again): the compiled call's first runs (page faults, caches) happen before the robot's
        loop, not in it."""
        q0 = self._ref.qd[0].copy()
        self.reset(q0, np.zeros(self.n))
        for k in range(steps):
            self.step(k * self.period, q0, np.zeros(self.n))
        self._reset_done = False
        self._guard.ints[:] = 0

    def step(self, t, q, dq, out=None, tau_measured=None) -> np.ndarray:
        """The torque for the sample at time t (s since the start) measured at q, q̇
        (contracts 2, 3)."""
        if not self._reset_done:
            raise RuntimeError("call reset(q, dq) before step")
        use_m = tau_measured is not None
        tm = tau_measured if use_m else self._dummy
        try:
            code = self._entry(self._box, t, q, dq, tm, use_m)
        except TypeError:  # not float64 arrays: converted once (an allocation)
            code = self._entry(self._box, float(t), _vec(q, self.n, "q"), _vec(dq, self.n, "dq"),
                               _vec(tm, self.n, "tau_measured"), use_m)
        if code:
            self._after_trip(code, q, dq, tm)
        if out is not None:
            out[:] = self._io.tau
            return out
        return self._io.tau

    def _after_trip(self, code, q, dq, tm):
        if code < 0:
            for name, a in (("q", q), ("dq", dq), ("tau_measured", tm)):
                _vec(a, self.n, name)  # raises, naming the array
            raise ValueError(f"q, dq and tau_measured must have {self.n} values each")
        if self._guard.ints[_rt.G_NEW] and self.safety is not None:
            self.safety._record_trip()

    @property
    def command(self) -> np.ndarray:
        """What to send to the robot for the last step (``set_output``): an internal buffer."""
        return self._io.cmd

    @property
    def tripped(self) -> int:
        """The latched trip reason's code (0: none; ``registry.TRIP``)."""
        return int(self._guard.ints[_rt.G_LATCH])

    def counters(self) -> dict:
        """Steps, samples skipped (t jumped by more than one period), late steps (> 1.5 T after
        the previous), torque and rate clips, the longest gap between steps (s)."""
        gi, gr = self._guard.ints, self._guard.reals
        return {"steps": int(gi[_rt.G_STEPS]), "skipped_samples": int(gi[_rt.G_SKIPPED]),
                "late_steps": int(gi[_rt.G_LATE]), "torque_clips": int(gi[_rt.G_CLIP_TAU]),
                "rate_clips": int(gi[_rt.G_CLIP_RATE]), "max_gap": float(gr[_rt.R_MAXDT])}

    def save(self, path, fmt: str | None = None, theta=None) -> tuple[Path, Path]:
        """:meth:`RingLog.save` of the log."""
        return self.log.save(path, fmt, theta)


def _new_ring(rows, n, p) -> _rt.Ring:
    m = SWITCH_SLOTS if rows else 0
    z = lambda *shape: np.full(shape, np.nan)  # noqa: E731
    return _rt.Ring(z(rows), z(rows, n), z(rows, n), z(rows, n), z(rows, n), z(rows, n), z(rows, n), z(rows, n),
                    z(rows, n), z(rows, n), z(rows, p), np.zeros(rows, np.int64), z(rows), np.zeros(rows, np.int64),
                    np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros(m, np.int64), z(m), z(m), z(m), z(m))


_ENTRIES: dict = {}


def _entry_point(box, arr):
    """The compiled ``rt_step`` for this box's type, called without numba's dispatcher
    (which would fingerprint every argument: docs/deploy.md, "The step's cost")."""
    import numba
    sig = (numba.typeof(box), numba.float64, numba.typeof(arr), numba.typeof(arr), numba.typeof(arr),
           numba.boolean)
    entry = _ENTRIES.get(sig)
    if entry is None:
        _rt.rt_step.compile(sig)
        entry = _rt.rt_step.overloads[sig].entry_point
        _ENTRIES[sig] = entry
    return entry


class RingLog:
    """The controller's log: the last samples and switches, in order (contract 5)."""

    def __init__(self, rt: RealtimeController):
        self._rt = rt
        self.trips: list[dict] = []

    def clear(self):
        self.trips = []

    def __len__(self) -> int:
        rows = self._rt._log.t.shape[0]
        return min(int(self._rt._guard.ints[_rt.G_ROWS]), rows)

    def _order(self, written, slots):
        if slots == 0 or written == 0:
            return np.zeros(0, np.int64)
        if written <= slots:
            return np.arange(written)
        return (np.arange(written - slots, written) % slots)

    def switches(self) -> list[SwitchRecord]:
        lg, T = self._rt._log, self._rt.period
        idx = self._order(int(self._rt._guard.ints[_rt.G_SWITCHES]), lg.sw_k.shape[0])
        return [SwitchRecord(float(lg.sw_k[i] * T), int(lg.sw_src[i]), int(lg.sw_tgt[i]), float(lg.sw_vdot[i]),
                             float(lg.sw_v[i]), float(lg.sw_from[i]), float(lg.sw_to[i])) for i in idx]

    def arrays(self) -> dict:
        """Every logged signal in time order (copies): t, q, dq, q_des, dq_des, ddq_des, e, s,
        tau, command, theta_hat, candidate, V, code (the latched trip at each sample)."""
        lg = self._rt._log
        idx = self._order(int(self._rt._guard.ints[_rt.G_ROWS]), lg.t.shape[0])
        names = dict(t=lg.t, q=lg.q, dq=lg.dq, q_des=lg.qd, dq_des=lg.dqd, ddq_des=lg.ddqd, e=lg.e, s=lg.s,
                     tau=lg.tau, command=lg.cmd, theta_hat=lg.th, candidate=lg.cand, V=lg.v, code=lg.code)
        return {k: v[idx] for k, v in names.items()}

    def trajectory(self, theta=None) -> Trajectory:
        """The log as a :class:`Trajectory` (``theta``: the plant's parameters per row, when
        known, e.g. in a rehearsal; else NaN)."""
        a = self.arrays()
        rows, p = a["t"].shape[0], self._rt.p
        th = np.full((rows, p), np.nan) if theta is None else np.asarray(theta, dtype=np.float64).reshape(rows, p)
        rt = self._rt
        model = rt.model
        traj = Trajectory(t=a["t"], q=a["q"], dq=a["dq"], q_des=a["q_des"], dq_des=a["dq_des"],
                          ddq_des=a["ddq_des"], e=a["e"], s=a["s"], tau=a["tau"], theta_hat=a["theta_hat"], theta=th,
                          candidate=a["candidate"], V=a["V"], switches=self.switches(),
                          status=self.status(),
                          message="; ".join(tr["message"] for tr in self.trips), path="realtime", period=rt.period)
        names = getattr(model, "param_names", None)
        traj.param_names = list(names) if names is not None and len(names) == p else None
        joints = getattr(model, "joint_names", None)
        traj.joint_names = list(joints) if joints is not None else None
        traj.title = rt.name
        return traj

    def status(self) -> str:
        """"ok" (no trip, or the reference's end), else "tripped: <reason>"."""
        code = self._rt.tripped
        return "ok" if code in (0, TRIP.code("reference_end")) else f"tripped: {TRIP.name(code)}"

    def summary(self) -> dict:
        """What the JSON beside the trajectory file holds."""
        rt = self._rt
        return {"controller": rt.name, "period": rt.period, "rows": len(self), "trips": list(self.trips),
                "tripped": TRIP.name(rt.tripped), "counters": rt.counters(),
                "switches": [s._asdict() for s in self.switches()]}

    def save(self, path, fmt: str | None = None, theta=None) -> tuple[Path, Path]:
        """The trajectory file (CSV or Parquet, by ``fmt`` or the suffix) and ``<path>.json``
        beside it (trips, switches, counters); each written atomically.  Returns both paths."""
        path = Path(path)
        fmt = fmt or (path.suffix.lstrip(".").lower() or "csv")
        if fmt not in FORMATS:
            raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {', '.join(FORMATS)}")
        self.trajectory(theta).write(path, fmt)
        side = path.with_name(path.name + ".json")
        with atomic_open(side, "w") as fh:
            json.dump(strict_json(self.summary()), fh, indent=2)
        return path, side

