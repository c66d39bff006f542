"""The real-time control sample, compiled: one call per sample of a robot's control loop.

A robot's loop calls :func:`rt_step` once per sample with the measured q, q̇ (and the
measured joint torque where the arm has torque sensors); it returns the torque to apply
and the command to send.  Everything it needs is in one :class:`RtBox` (a numba
StructRef) built once by ``hsmc.deploy.RealtimeController``, so a call from Python
unboxes one pointer instead of fingerprinting and unboxing some seventy arrays of the
parameter bundles (docs/deploy.md, "The step's cost").

Contract:

1. The control sample is ``control._step``'s (:func:`hsmc.control._step.control_sample`
   with the momentum at S computed for V), not a copy: fed the simulator's measured q, q̇
   in order at t_k = k T, it returns the simulator's torques to the bit.  The plant's
   theta is not known on a robot: ``decide`` gets NaN (the controllers that read it, the
   oracle and computed torque, are refused before a box is built).
2. The reference is sampled on the control grid once, before the run (``Ref``, N x n):
   a call at time t uses sample k = round(t / T).  With a measured torque (``use_m``)
   the monitor of the measured criterion reads it instead of the torque held over the
   last period (``State.tau_prev``).
3. The guard (``Limits``, ``Guard``), in this order, before the control sample: a
   non-finite t, q, q̇ (or measured torque); time going backwards, early (t - t_prev <
   min_ratio T, or the same grid sample again) or late (t - t_prev > max_ratio T; the
   first call: t > max_ratio T); the reference's end (k >= N); a measurement beyond its
   range (|q| > range_q, |q̇| > range_dq: a sensor glitch, not a motion); a stale
   measurement (q and q̇ bit for bit the same for ``stale`` samples); the position limits
   (q outside [q_lo, q_hi], the margins already taken off) and velocity limits
   (|q̇| > dq_max).  After it: the tracking error (|e| > e_max), a non-finite torque, the
   torque limit (|tau| > tau_trip trips, |tau| > tau_max is clipped to it) and the rate of
   the command (|cmd - cmd_prev| > rate_trip T trips, > rate_max T is clipped).  The
   first reason found trips; it is latched (``Guard.ints[G_LATCH]``) until the Python
   side resets the guard.  The torque applied is written into ``State.tau_prev``, so the
   monitor sees what was applied when a limit clipped it.
4. Output convention (``Output``): when the robot adds gravity compensation itself (UR's
   direct torque, the Franka's torque interface), the command is tau - g(q; theta_robot),
   g from the model's regressor at the measured q (theta_robot: the load the robot
   compensates); otherwise the command is tau.
5. Safe actions once tripped (the control sample no longer runs): "damp", the command
   -D q̇ (plus the model's g(q; theta_hat) when the robot does not compensate gravity),
   clipped to tau_max; "ramp", the command at the trip scaled by max(0, 1 - (t - t_trip) /
   ramp_time).  Either moves from the last command within the rate limit (rate_max), so
   taking over is no discontinuity a robot would refuse.  Non-finite measurements are
   replaced by the last finite ones.
6. The log is a ring of the last R samples (``Ring``) and of the last switches; rows
   are written in compiled code, so a step allocates nothing.  :func:`rt_step` returns
   the latched reason (0: none), or -1 when an array has the wrong size (nothing done).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba.core import types as nbtypes
from numba.experimental import structref

from .._jit import JIT, LOOP, borrowed, copy_into
from ..control import _laws as L
from ..control import _step as S
from ..models import _dynamics as D
from ..registry import (ACTION_DAMP, TRIP_NONE, TRIP_NONFINITE_INPUT, TRIP_MEASUREMENT_RANGE, TRIP_TIME_BACKWARDS,
                        TRIP_TIME_EARLY, TRIP_TIME_LATE, TRIP_STALE, TRIP_POSITION, TRIP_VELOCITY, TRIP_TRACKING,
                        TRIP_NONFINITE_OUTPUT, TRIP_TORQUE, TRIP_TORQUE_RATE, TRIP_REFERENCE_END)

# Guard.ints
G_LATCH, G_KPREV, G_STARTED, G_STALE, G_JOINT, G_TRIPK, G_NEW, G_SKIPPED = 0, 1, 2, 3, 4, 5, 6, 7
G_STEPS, G_CLIP_TAU, G_CLIP_RATE, G_LATE, G_ROWS, G_SWITCHES = 8, 9, 10, 11, 12, 13
GUARD_INTS = 16
# Guard.reals
R_TPREV, R_TTRIP, R_VALUE, R_LIMIT, R_MAXDT = 0, 1, 2, 3, 4
GUARD_REALS = 8


class Ref(NamedTuple):
    qd: np.ndarray  # N x n, the reference on the control grid
    dqd: np.ndarray
    ddqd: np.ndarray


class Limits(NamedTuple):
    on: bool  # False: no check at all (the bare controller)
    q_lo: np.ndarray  # n, position limits with the margin taken off
    q_hi: np.ndarray
    dq_max: np.ndarray  # n
    range_q: np.ndarray  # n, |q| beyond it is a glitch
    range_dq: np.ndarray
    tau_max: np.ndarray  # n, clipped to
    tau_trip: np.ndarray  # n, trips beyond
    rate_max: np.ndarray  # n, N m/s, the command's rate clipped to
    rate_trip: np.ndarray  # n, trips beyond
    e_max: np.ndarray  # n, rad
    stale: int  # samples (0: off)
    min_ratio: float  # t - t_prev < min_ratio T: early
    max_ratio: float  # t - t_prev > max_ratio T: late
    action: int  # registry.SAFE_ACTION code
    damping: np.ndarray  # n, N m s/rad
    ramp_time: float  # s


class Output(NamedTuple):
    gravity: bool  # the robot adds its own gravity compensation: command = tau - g(q; theta_robot)
    theta_robot: np.ndarray  # p


class Guard(NamedTuple):
    ints: np.ndarray  # int64 GUARD_INTS (G_*)
    reals: np.ndarray  # GUARD_REALS (R_*)
    q_last: np.ndarray  # n, the last finite measurement
    dq_last: np.ndarray
    cmd_prev: np.ndarray  # n, the last command
    cmd_trip: np.ndarray  # n, the command when the guard tripped (ramp)


class IO(NamedTuple):
    tau: np.ndarray  # n, the torque applied (the model's convention: gravity included)
    cmd: np.ndarray  # n, the command to send (Output)
    yg: np.ndarray  # n x p, gravity regressor: g = yg theta + yg0
    yg0: np.ndarray
    zero: np.ndarray  # n zeros
    nan_p: np.ndarray  # p NaNs: the plant's theta, unknown on a robot


class Ring(NamedTuple):
    t: np.ndarray  # R
    q: np.ndarray  # R x n, as measured
    dq: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    ddqd: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    cmd: np.ndarray
    th: np.ndarray  # R x p
    cand: np.ndarray  # int64 R
    v: np.ndarray  # R
    code: np.ndarray  # int64 R, the latched reason at that sample
    sw_k: np.ndarray  # int64 M, the switches
    sw_src: np.ndarray
    sw_tgt: np.ndarray
    sw_vdot: np.ndarray  # M
    sw_v: np.ndarray
    sw_from: np.ndarray
    sw_to: np.ndarray


@structref.register
class RtBoxType(nbtypes.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, nbtypes.unliteral(typ)) for name, typ in fields)


class RtBox(structref.StructRefProxy):
    """Everything :func:`rt_step` reads and writes (contract of the module docstring)."""

    def __new__(cls, rob, rws, P, X, W, ref, lim, out, guard, io, log):
        return structref.StructRefProxy.__new__(cls, rob, rws, P, X, W, ref, lim, out, guard, io, log)


structref.define_proxy(RtBox, RtBoxType, ["rob", "rws", "P", "X", "W", "ref", "lim", "out", "guard", "io", "log"])


@njit(cache=True)
def make_box(rob, rws, P, X, W, ref, lim, out, guard, io, log):
    """The box (compiled and cached, so building one compiles nothing after the first time)."""
    return RtBox(rob, rws, P, X, W, ref, lim, out, guard, io, log)


@njit(**JIT)
def _trip(g, reason, joint, value, limit):
    """The first reason found this sample, with what it found (contract 3)."""
    g.ints[G_JOINT] = joint
    g.reals[R_VALUE] = value
    g.reals[R_LIMIT] = limit
    return reason


@njit(**JIT)
def _finite_inputs(g, t, q, dq, tau_m, use_m):
    if not np.isfinite(t):
        return _trip(g, TRIP_NONFINITE_INPUT, -1, t, 0.0)
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])):
            return _trip(g, TRIP_NONFINITE_INPUT, j, q[j] if not np.isfinite(q[j]) else dq[j], 0.0)
        if use_m and not np.isfinite(tau_m[j]):
            return _trip(g, TRIP_NONFINITE_INPUT, j, tau_m[j], 0.0)
    return TRIP_NONE


@njit(**JIT)
def _timing(lim, g, t, k, period, n_ref):
    """Contract 3: backwards, early, late, the reference's end; counts skipped samples."""
    gi, gr = g.ints, g.reals
    if gi[G_STARTED]:
        dt = t - gr[R_TPREV]
        if dt < 0.0:
            return _trip(g, TRIP_TIME_BACKWARDS, -1, dt, 0.0)
        if dt < lim.min_ratio * period or k <= gi[G_KPREV]:
            return _trip(g, TRIP_TIME_EARLY, -1, dt, lim.min_ratio * period)
        if dt > lim.max_ratio * period:
            return _trip(g, TRIP_TIME_LATE, -1, dt, lim.max_ratio * period)
    else:
        if k < 0:
            return _trip(g, TRIP_TIME_BACKWARDS, -1, t, 0.0)
        if t > lim.max_ratio * period:
            return _trip(g, TRIP_TIME_LATE, -1, t, lim.max_ratio * period)
    if k >= n_ref:
        return _trip(g, TRIP_REFERENCE_END, -1, t, n_ref * period)
    return TRIP_NONE


@njit(**JIT)
def _state_checks(lim, g, q, dq):
    """Contract 3: range, stale, position and velocity limits."""
    n = q.shape[0]
    for j in range(n):
        if abs(q[j]) > lim.range_q[j]:
            return _trip(g, TRIP_MEASUREMENT_RANGE, j, q[j], lim.range_q[j])
        if abs(dq[j]) > lim.range_dq[j]:
            return _trip(g, TRIP_MEASUREMENT_RANGE, n + j, dq[j], lim.range_dq[j])
    if lim.stale > 0 and g.ints[G_STARTED]:
        same = True
        for j in range(n):
            if q[j] != g.q_last[j] or dq[j] != g.dq_last[j]:
                same = False
                break
        g.ints[G_STALE] = g.ints[G_STALE] + 1 if same else 0
        if g.ints[G_STALE] >= lim.stale:
            return _trip(g, TRIP_STALE, -1, float(g.ints[G_STALE]), float(lim.stale))
    for j in range(n):
        if q[j] < lim.q_lo[j]:
            return _trip(g, TRIP_POSITION, j, q[j], lim.q_lo[j])
        if q[j] > lim.q_hi[j]:
            return _trip(g, TRIP_POSITION, j, q[j], lim.q_hi[j])
        if abs(dq[j]) > lim.dq_max[j]:
            return _trip(g, TRIP_VELOCITY, j, dq[j], lim.dq_max[j])
    return TRIP_NONE


@njit(**JIT)
def _gravity_regressor(rob, rws, io):
    """yg, yg0 at the kinematics in rws: g(q; theta) = yg theta + yg0."""
    D.regressor(rob, rws, io.zero, io.zero, io.zero, io.yg, io.yg0)


@njit(**JIT)
def _gravity(io, theta, j):
    gj = io.yg0[j]
    for i in range(theta.shape[0]):
        gj += io.yg[j, i] * theta[i]
    return gj


@njit(**JIT)
def _limit_output(lim, out, g, io, e, period):
    """Contract 3 after the control sample, and the command (contract 4); io.tau holds the
    controller's torque and becomes the torque applied."""
    n = io.tau.shape[0]
    tau, cmd = io.tau, io.cmd
    if lim.on:
        for j in range(n):
            if abs(e[j]) > lim.e_max[j]:
                return _trip(g, TRIP_TRACKING, j, e[j], lim.e_max[j])
        for j in range(n):
            if not np.isfinite(tau[j]):
                return _trip(g, TRIP_NONFINITE_OUTPUT, j, tau[j], 0.0)
    for j in range(n):
        gj = _gravity(io, out.theta_robot, j) if out.gravity else 0.0
        if lim.on:
            if abs(tau[j]) > lim.tau_trip[j]:
                return _trip(g, TRIP_TORQUE, j, tau[j], lim.tau_trip[j])
            if abs(tau[j]) > lim.tau_max[j]:
                tau[j] = lim.tau_max[j] if tau[j] > 0 else -lim.tau_max[j]
                g.ints[G_CLIP_TAU] += 1
        c = tau[j] - gj
        if lim.on:
            d = c - g.cmd_prev[j]
            if abs(d) > lim.rate_trip[j] * period:
                return _trip(g, TRIP_TORQUE_RATE, j, d / period, lim.rate_trip[j])
            step = lim.rate_max[j] * period
            if abs(d) > step:
                c = g.cmd_prev[j] + (step if d > 0 else -step)
                tau[j] = c + gj
                g.ints[G_CLIP_RATE] += 1
        cmd[j] = c
    return TRIP_NONE


@njit(**JIT)
def _safe_action(rob, rws, lim, out, g, io, X, q, dq, t, period):
    """Contract 5 into io.cmd and io.tau."""
    n = q.shape[0]
    for j in range(n):  # the last finite measurement where this one is not
        if np.isfinite(q[j]):
            g.q_last[j] = q[j]
        if np.isfinite(dq[j]):
            g.dq_last[j] = dq[j]
    D.kinematics(rob, rws, g.q_last)
    _gravity_regressor(rob, rws, io)
    scale = 0.0
    if lim.action != ACTION_DAMP and lim.ramp_time > 0.0:
        scale = max(0.0, 1.0 - (t - g.reals[R_TTRIP]) / lim.ramp_time) if np.isfinite(t) else 0.0
    for j in range(n):
        if lim.action == ACTION_DAMP:
            c = -lim.damping[j] * g.dq_last[j]
            if not out.gravity:
                c += _gravity(io, X.theta_hat, j)
            if abs(c) > lim.tau_max[j]:
                c = lim.tau_max[j] if c > 0 else -lim.tau_max[j]
        else:
            c = scale * g.cmd_trip[j]
        step = lim.rate_max[j] * period  # the safe action within the command's rate limit too
        if c > g.cmd_prev[j] + step:
            c = g.cmd_prev[j] + step
        elif c < g.cmd_prev[j] - step:
            c = g.cmd_prev[j] - step
        io.cmd[j] = c
        io.tau[j] = c + _gravity(io, out.theta_robot, j) if out.gravity else c


@njit(**JIT)
def _latch(g, reason, k, t):
    """A new trip: latched with the command it started from (the ramp's)."""
    g.ints[G_LATCH] = reason
    g.ints[G_TRIPK] = k
    g.ints[G_NEW] = 1
    g.reals[R_TTRIP] = t
    copy_into(g.cmd_prev, g.cmd_trip)


@njit(**JIT)
def _log_row(log, g, ref, io, W, X, t, k, q, dq, controlled, v):
    rows = log.t.shape[0]
    if rows == 0:
        return
    r = g.ints[G_ROWS] % rows
    g.ints[G_ROWS] += 1
    n, p = q.shape[0], X.theta_hat.shape[0]
    valid = 0 <= k < ref.qd.shape[0]
    log.t[r] = t
    for j in range(n):
        log.q[r, j] = q[j]
        log.dq[r, j] = dq[j]
        qd = ref.qd[k, j] if valid else np.nan
        log.qd[r, j] = qd
        log.dqd[r, j] = ref.dqd[k, j] if valid else np.nan
        log.ddqd[r, j] = ref.ddqd[k, j] if valid else np.nan
        log.e[r, j] = W.e[j] if controlled else q[j] - qd
        log.s[r, j] = W.s[j] if controlled else np.nan
        log.tau[r, j] = io.tau[j]
        log.cmd[r, j] = io.cmd[j]
    for i in range(p):
        log.th[r, i] = W.th_used[i] if controlled else X.theta_hat[i]
    log.cand[r] = X.counters[0]
    log.v[r] = v
    log.code[r] = g.ints[G_LATCH]


@njit(**JIT)
def _log_switch(log, g, rec, k):
    m = log.sw_k.shape[0]
    if m == 0:
        return
    r = g.ints[G_SWITCHES] % m
    g.ints[G_SWITCHES] += 1
    log.sw_k[r] = k
    log.sw_src[r] = rec[1]
    log.sw_tgt[r] = rec[2]
    log.sw_vdot[r] = rec[3]
    log.sw_v[r] = rec[4]
    log.sw_from[r] = rec[5]
    log.sw_to[r] = rec[6]


@njit(**JIT)
def _control(rob, rws, P, X, W, ref, io, k, q, dq, tau_m, use_m):
    """The control sample (contracts 1, 2) into io.tau; returns (the switch record, V)."""
    if use_m:
        copy_into(tau_m, X.tau_prev)
    rec = S.control_sample_py(rob, rws, P, X, W, k, q, dq, ref.qd[k], ref.dqd[k], ref.ddqd[k], io.nan_p, io.tau)
    if not S.needs_mass_at_s(P):  # the hybrid's V needs M S anyway; the others' only for the log
        D.momentum(rob, rws, W.s, W.wsm, W.wsm0)
    v = L.lyapunov_value(W.s, W.wsm, W.wsm0, W.th_used)
    return rec, v


@njit(**JIT)
def _sizes_ok(box, q, dq, tau_m):
    n = box.io.tau.shape[0]
    return q.shape[0] == n and dq.shape[0] == n and tau_m.shape[0] == n


@njit(**LOOP)
def rt_step(box, t, q, dq, tau_m, use_m):
    """One sample of the robot's loop (module docstring); returns the latched reason, or
    -1 (nothing done) when q, q̇ or the measured torque has the wrong size."""
    if not _sizes_ok(box, q, dq, tau_m):
        return -1
    rob, rws, P, X, W = borrowed(box.rob), borrowed(box.rws), borrowed(box.P), borrowed(box.X), borrowed(box.W)
    ref, lim, out, g = borrowed(box.ref), borrowed(box.lim), borrowed(box.out), borrowed(box.guard)
    io, log = borrowed(box.io), borrowed(box.log)
    q, dq, tau_m = borrowed(q), borrowed(dq), borrowed(tau_m)
    period = P.period
    gi, gr = g.ints, g.reals
    gi[G_NEW] = 0
    k = int(np.rint(t / period)) if np.isfinite(t) else -1
    reason = gi[G_LATCH]
    if reason == TRIP_NONE and lim.on:
        reason = _finite_inputs(g, t, q, dq, tau_m, use_m)
        if reason == TRIP_NONE:
            reason = _timing(lim, g, t, k, period, ref.qd.shape[0])
        if reason == TRIP_NONE:
            reason = _state_checks(lim, g, q, dq)
    controlled = False
    v = np.nan
    if reason == TRIP_NONE:
        if gi[G_STARTED]:
            if k > gi[G_KPREV] + 1:
                gi[G_SKIPPED] += k - gi[G_KPREV] - 1
            dt = t - gr[R_TPREV]
            if dt > 1.5 * period:
                gi[G_LATE] += 1
            if dt > gr[R_MAXDT]:
                gr[R_MAXDT] = dt
        if not (0 <= k < ref.qd.shape[0]):  # no guard: outside the reference, the nearest sample
            k = 0 if k < 0 else ref.qd.shape[0] - 1
        rec, v = _control(rob, rws, P, X, W, ref, io, k, q, dq, tau_m, use_m)
        controlled = True
        if out.gravity:
            _gravity_regressor(rob, rws, io)
        reason = _limit_output(lim, out, g, io, W.e, period)
        copy_into(io.tau, X.tau_prev)
        if rec[0] == 1:
            _log_switch(log, g, rec, k)
    if reason != TRIP_NONE:
        if gi[G_LATCH] == TRIP_NONE:
            _latch(g, reason, k, t)
        _safe_action(rob, rws, lim, out, g, io, X, q, dq, t, period)
    else:
        copy_into(q, g.q_last)
        copy_into(dq, g.dq_last)
    copy_into(io.cmd, g.cmd_prev)
    if np.isfinite(t):
        gr[R_TPREV] = t
        gi[G_KPREV] = k
    gi[G_STARTED] = 1
    gi[G_STEPS] += 1
    _log_row(log, g, ref, io, W, X, t, k, q, dq, controlled, v)
    return gi[G_LATCH]
