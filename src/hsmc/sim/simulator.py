"""The closed-loop simulator (general path): a sampled-data controller on a continuous plant.

Timing (docs/method.md): the controller runs every ``control_period`` T and its torque
is held (zero-order hold); the plant is integrated with classical RK4 at the fixed step
``dt`` = T / m.  Parameter jumps (events) take effect at the first integration step at
or after their time.  The reference is sampled once on the control grid.

The loop below is the whole algorithm; each line calls one component:

    for k in 0..N-1:
        obs   = plant state and reference at t_k (+ true theta for simulation-only parts)
        out, state = controller.step(state, obs, T)      # torque held over [t_k, t_k+T)
        log row k
        m RK4 steps of the plant with out.tau and the scheduled theta
        stop, marked diverged, if the state is non-finite or leaves the bound

With ``nonideal`` (``sim.nonideal.NonIdealities``) the stages of ``sim._nonideal`` act where
its contract 2 puts them (the sensors on obs; the criterion's torque reading as
``Observation.tau_measured``; the command through the actuator; friction in each RK4 stage),
by the same compiled stage functions as the compiled loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import whole_count
from ..control import _laws
from ..control.controllers import Observation
from ..models.robot import Robot, advance
from . import _nonideal as NI
from .nonideal import NonIdealities, extras_of
from .results import Trajectory

__all__ = ["ParameterJump", "MeasurementNoise", "simulate", "simulate_segments", "DivergenceError", "Timing"]


@dataclass(frozen=True)
class MeasurementNoise:
    """White Gaussian noise on what the controller measures: q + n_q, q̇ + n_q̇ with
    standard deviations ``q`` (rad) and ``dq`` (rad/s), scalars or per joint, drawn once
    per control sample from ``numpy.random.default_rng(seed)``: the same seed gives the
    same run.  The plant, the logged q, q̇ and the tracking error e = q - q_d stay true."""

    q: object = 0.0
    dq: object = 0.0
    seed: int = 0

    def _sigmas(self, n: int):
        sq = np.broadcast_to(np.asarray(self.q, float), (n,))
        sdq = np.broadcast_to(np.asarray(self.dq, float), (n,))
        if np.any(sq < 0) or np.any(sdq < 0) or not (np.all(np.isfinite(sq)) and np.all(np.isfinite(sdq))):
            raise ValueError("noise standard deviations must be finite and >= 0")
        return sq, sdq

    def draw(self, n_samples: int, n: int):
        """(n_q, n_q̇), each n_samples x n: the q noise of every sample, then the q̇ noise,
        from one generator."""
        sq, sdq = self._sigmas(n)
        rng = np.random.default_rng(self.seed)
        return rng.standard_normal((n_samples, n)) * sq, rng.standard_normal((n_samples, n)) * sdq

    def draw_segments(self, n_samples: int, n: int, segment: int):
        """``(k0, (n_q, n_q̇))`` for each segment of at most ``segment`` samples: bit for bit
        the rows k0 .. of :meth:`draw`, with the memory of one segment.  The q̇ noise
        follows all of the q noise in :meth:`draw`'s stream, so a second generator of the
        same seed first skips n_samples x n draws (a segment at a time)."""
        sq, sdq = self._sigmas(n)
        segment, n_samples = whole_count("segment", segment), int(n_samples)
        if segment >= n_samples:
            yield 0, self.draw(n_samples, n)
            return
        rq, rdq = np.random.default_rng(self.seed), np.random.default_rng(self.seed)
        for k0 in range(0, n_samples, segment):
            rdq.standard_normal((min(segment, n_samples - k0), n))
        for k0 in range(0, n_samples, segment):
            rows = min(segment, n_samples - k0)
            yield k0, (rq.standard_normal((rows, n)) * sq, rdq.standard_normal((rows, n)) * sdq)


@dataclass(frozen=True)
class ParameterJump:
    """At ``time`` the plant's theta becomes ``theta`` (Fig. 3's payload changes)."""

    time: float
    theta: tuple


class DivergenceError(RuntimeError):
    """The run left the state bound or became non-finite; ``trajectory`` holds the
    samples computed up to then (status "diverged")."""

    def __init__(self, message: str, trajectory: Trajectory):
        super().__init__(message)
        self.trajectory = trajectory


@dataclass(frozen=True)
class Timing:
    """The run's grid: N control samples of period T, each m RK4 steps of dt."""

    duration: float
    dt: float
    control_period: float

    def __post_init__(self):
        if not all(np.isfinite(x) and x > 0 for x in (self.dt, self.control_period, self.duration)):
            raise ValueError("duration, dt and control_period must be finite and > 0")
        if abs(self.control_period / self.dt - self.substeps) > 1e-9 * self.substeps or self.substeps < 1:
            raise ValueError("control_period must be a whole number of integration steps dt")
        ratio = self.duration / self.control_period
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError("duration must be a whole number (>= 1) of control periods")

    @property
    def substeps(self) -> int:
        return int(round(self.control_period / self.dt))

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.control_period))

    def grid(self) -> np.ndarray:
        """The control sample times t_k = k T, k = 0..N-1."""
        return np.arange(self.n_samples) * self.control_period


def event_schedule(theta0, events, timing: Timing):
    """(step indices, thetas): theta becomes thetas[i] from integration step steps[i] on."""
    events = sorted(events, key=lambda ev: ev.time)
    p = np.size(theta0)
    for i, ev in enumerate(events):
        if np.shape(ev.theta) != (p,):
            raise ValueError(f"event thetas must have shape ({p},), one value per parameter (event at "
                             f"t = {ev.time:g} s has shape {np.shape(ev.theta)})")
        if not (np.isfinite(ev.time) and ev.time >= 0):
            raise ValueError(f"event times must be finite and >= 0 (got {ev.time})")
    steps = np.array([int(np.ceil(ev.time / timing.dt - 1e-9)) for ev in events], dtype=np.int64)
    thetas = np.array([np.asarray(ev.theta, float) for ev in events]).reshape(len(events), p)
    return steps, thetas


def _new_log(n_samples, n, p):
    z = lambda *shape: np.full((n_samples,) + shape, np.nan)  # noqa: E731
    return dict(t=z(), q=z(n), dq=z(n), q_des=z(n), dq_des=z(n), ddq_des=z(n), e=z(n), s=z(n),
                tau=z(n), theta_hat=z(p), theta=z(p), candidate=np.zeros(n_samples, np.int64), V=z())


def simulate(plant: Robot, theta, q0, dq0, reference, controller, timing: Timing, events=(),
             state_bound: float = 1e3, raise_on_divergence: bool = True,
             noise: MeasurementNoise | None = None, nonideal: NonIdealities | None = None) -> Trajectory:
    """Run the closed loop on the general (Python) path and return the trajectory.

    ``theta`` is the plant's true parameter vector at t = 0, ``events`` a sequence of
    :class:`ParameterJump`, ``noise`` an optional :class:`MeasurementNoise` on q, q̇,
    ``nonideal`` the plant's and sensors' non-idealities (``sim.nonideal``).  On
    divergence raises :class:`DivergenceError` (carrying the partial trajectory) unless
    ``raise_on_divergence`` is False.
    """
    (traj,) = simulate_segments(plant, theta, q0, dq0, reference, controller, timing, events, state_bound, noise,
                                segment=timing.n_samples, nonideal=nonideal)
    if traj.diverged and raise_on_divergence:
        raise DivergenceError(traj.message, traj)
    return traj


def simulate_segments(plant: Robot, theta, q0, dq0, reference, controller, timing: Timing, events=(),
                      state_bound: float = 1e3, noise: MeasurementNoise | None = None, segment: int = 65536,
                      nonideal: NonIdealities | None = None):
    """:func:`simulate` in pieces of at most ``segment`` control samples: a generator of
    :class:`Trajectory` pieces (rows k0 .. k1 - 1 of the whole run, t on the run's grid),
    each computed when asked for, so a long run needs one segment's memory; the pieces are
    the whole run's rows bit for bit (``Trajectory.concatenate`` joins them).  A piece that
    diverged is the last (status "diverged", nothing raised)."""
    segment = whole_count("segment", segment)
    T, N = timing.control_period, timing.n_samples
    model = getattr(controller, "model", None)
    if model is not None and model.n != plant.n:
        raise ValueError(f"the controller's model has n = {model.n} joints, the plant n = {plant.n}")
    if model is not None and controller.requires_plant_truth and model.p != plant.p:
        raise ValueError(f"the controller uses the plant's theta, but its model has p = {model.p} parameters and "
                         f"the plant p = {plant.p}")
    check_initial_state(theta, q0, dq0, plant.n, plant.p, repr(plant))
    plant.validate_theta(np.asarray(theta, float))
    ev = event_schedule(theta, events, timing)
    signals = signal_segments(reference, noise, T, N, plant.n, segment)
    stage = None
    if nonideal is not None and nonideal.active:
        nonideal.check_run(N)
        stage = _Stage(nonideal.bundle(plant.n, T, timing.dt), nonideal.new_carry(plant.n),
                       nonideal.feed_segments(N, plant.n, segment))
    return _pieces(plant, theta, q0, dq0, controller, timing, ev, state_bound, signals, stage)


def check_initial_state(theta, q0, dq0, n: int, p: int, what: str = "the plant") -> None:
    """theta (p values), q0 and q̇0 (n values each) of the right size and finite: a ValueError
    naming the first that is not (a NaN in q0 is bad input, not a divergence)."""
    for name, val, size in (("theta", theta, p), ("q0", q0, n), ("dq0", dq0, n)):
        if np.shape(val) != (size,):
            raise ValueError(f"{name} must have {size} values for {what} (got shape {np.shape(val)})")
        arr = np.asarray(val, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            j = int(np.argmax(~np.isfinite(arr)))
            raise ValueError(f"{name} must be finite (entry {j} is {arr[j]!r})")


def signal_segments(reference, noise, period: float, n_samples: int, n: int, segment: int, samples=None):
    """``(k0, (q_d, q̇_d, q̈_d), (n_q, n_q̇))`` per segment of at most ``segment`` samples:
    what both loops read, the reference (``samples`` if given, the whole grid's, else
    ``Reference.sample_segments``) and the noise (``MeasurementNoise.draw_segments``;
    (None, None) without noise), drawn a segment at a time."""
    if samples is not None:
        refs = ((k0, tuple(x[k0:k0 + segment] for x in samples)) for k0 in range(0, n_samples, segment))
    else:
        refs = reference.sample_segments(period, n_samples, segment)
    noises = (noise.draw_segments(n_samples, n, segment) if noise is not None else
              ((k0, (None, None)) for k0 in range(0, n_samples, segment)))
    for (k0, ref), (_, pair) in zip(refs, noises):
        yield k0, ref, pair


@dataclass
class _Stage:
    """The general path's non-idealities: constants, carried state, the segments' feeds."""

    st: object
    c: object
    feeds: object

    def sense(self, q, dq, k):
        qm, dqm = np.array(q, dtype=np.float64), np.array(dq, dtype=np.float64)
        NI.sense(self.st, self.c, qm, dqm, k)
        return qm, dqm

    def tau_measured(self, feed, last_tau, k, i):
        if k == 0 or not self.st.feedback:
            return None
        tp = np.array(last_tau, dtype=np.float64)
        NI.feedback(self.st, self.c, feed, tp, k, i)
        return tp

    def advance(self, plant, q, dq, theta, h):
        NI.lag_step(self.st, self.c)
        tau = self.c.out.copy()
        if not self.st.friction:
            return advance(plant, q, dq, tau, theta, h)
        return _rk4_friction(plant, q, dq, tau, theta, h, self.st, self.c)


class _WithFriction:
    """The plant's forward dynamics with the friction torque of the stage's q̇ subtracted from
    tau (``_nonideal.rk4_friction``'s), for ``models.robot.advance``'s RK4: the friction torque
    of each step's first stage is summed for the log."""

    def __init__(self, plant, st, c):
        self.plant, self.st, self.c, self.te, self.first = plant, st, c, np.empty(plant.n), True

    def forward_dynamics(self, q, dq, tau, theta):
        NI.stage_torque_py(self.st, self.c, tau, np.ascontiguousarray(dq, dtype=np.float64), self.te, self.first)
        self.first = False
        return self.plant.forward_dynamics(q, dq, self.te.copy(), theta)


def _rk4_friction(plant, q, dq, tau, theta, h, st, c):
    """RK4 of the plant with tau minus the friction of each stage's q̇: ``advance``'s RK4."""
    return advance(_WithFriction(plant, st, c), q, dq, tau, theta, h)


def _measure(q, dq, nq, ndq, i, stage, k):
    """What the controller measures at sample k (row i of the segment)."""
    qm, dqm = (q, dq) if nq is None else (q + nq[i], dq + ndq[i])
    return (qm, dqm) if stage is None else stage.sense(qm, dqm, k)


def _pieces(plant, theta, q0, dq0, controller, timing, ev, state_bound, signals, stage=None):
    T, m = timing.control_period, timing.substeps
    ev_steps, ev_thetas = ev
    theta_now = np.array(theta, dtype=np.float64)
    q, dq = np.array(q0, dtype=np.float64), np.array(dq0, dtype=np.float64)
    truth = controller.requires_plant_truth
    state, next_ev, last_tau = None, 0, None
    for k0, (qd, dqd, ddqd), (nq, ndq) in signals:
        rows = qd.shape[0]
        feed = next(stage.feeds)[1] if stage is not None else None
        if state is None:
            state = controller.init(*_measure(q, dq, nq, ndq, 0, stage, 0), T)
        t_grid = np.arange(k0, k0 + rows) * T
        log, switches = _new_log(rows, plant.n, plant.p), []
        status, message, done = "ok", "", rows
        for i in range(rows):
            k = k0 + i
            step0 = k * m
            while next_ev < len(ev_steps) and ev_steps[next_ev] <= step0:
                theta_now = ev_thetas[next_ev].copy()
                next_ev += 1
            qm, dqm = _measure(q, dq, nq, ndq, i, stage, k)
            tau_meas = None if stage is None else stage.tau_measured(feed, last_tau, k, i)
            obs = _observation(k, t_grid[i], qm, dqm, qd[i], dqd[i], ddqd[i], theta_now if truth else None, tau_meas)
            out, state = controller.step(state, obs, T)
            last_tau = out.tau
            _record(log, i, obs, out, q, dq, theta_now, plant)
            if out.switch is not None:
                switches.append(out.switch)
            if stage is not None:
                NI.command(stage.st, stage.c, feed, np.ascontiguousarray(out.tau, dtype=np.float64), k, i)
            for j in range(m):
                while next_ev < len(ev_steps) and ev_steps[next_ev] <= step0 + j:
                    theta_now = ev_thetas[next_ev].copy()
                    next_ev += 1
                if stage is None:
                    q, dq = advance(plant, q, dq, out.tau, theta_now, timing.dt)
                else:
                    q, dq = stage.advance(plant, q, dq, theta_now, timing.dt)
            if stage is not None:
                NI.end_period(stage.st, stage.c, feed, q, dq, qm, dqm, m, i)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))
                    and np.max(np.abs(q)) <= state_bound and np.max(np.abs(dq)) <= state_bound):
                status, done = "diverged", i + 1
                message = divergence_message(t_grid[i] + T, q, dq, state_bound)
                break
        extras = {} if stage is None else extras_of(feed, slice(0, done))
        yield Trajectory(**{key: val[:done] for key, val in log.items()}, switches=switches,
                         status=status, message=message, path="general", period=T, extras=extras)
        if status != "ok":
            return


def divergence_message(t, q, dq, bound) -> str:
    return (f"simulation diverged at t = {t:.6g} s: q = {np.array2string(np.asarray(q), precision=4)}, "
            f"dq = {np.array2string(np.asarray(dq), precision=4)} (non-finite or beyond the state bound "
            f"{bound:g}); the samples up to then are kept")


def _observation(k, t, q, dq, qd, dqd, ddqd, theta_true, tau_measured=None):
    return Observation(k, float(t), q, dq, qd, dqd, ddqd, None if theta_true is None else theta_true.copy(),
                       tau_measured)


def _record(log, k, obs, out, q, dq, theta_now, plant):
    # q, dq, e and V are the plant's true values; s is the controller's S (from what it measured)
    log["t"][k] = obs.t
    log["q"][k], log["dq"][k] = q, dq
    log["q_des"][k], log["dq_des"][k], log["ddq_des"][k] = obs.qd, obs.dqd, obs.ddqd
    log["e"][k], log["s"][k], log["tau"][k] = q - obs.qd, out.s, out.tau
    log["theta_hat"][k], log["theta"][k] = out.theta_hat, theta_now
    log["candidate"][k] = out.candidate
    # V = S^T M S / 2 by the same kernel as the compiled loop, from the plant's momentum regressor at S
    ws, ws0 = plant.momentum_regressor(q, out.s)
    log["V"][k] = _laws.lyapunov_value(np.ascontiguousarray(out.s, dtype=np.float64),
                                       np.ascontiguousarray(ws, dtype=np.float64),
                                       np.ascontiguousarray(ws0, dtype=np.float64), theta_now)
