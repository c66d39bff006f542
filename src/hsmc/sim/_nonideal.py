"""Plant and sensor non-idealities, compiled: the stages between the controller and the plant.

The settings are ``sim.nonideal.NonIdealities`` (units, presets, checks); this module is what
both simulation paths run of them, one implementation: the compiled loop (``sim._loop``) and
the general path (``sim.simulator``) call the same stage functions.  The RK4 with friction
(:func:`rk4_friction`) is called, not inlined, so it is compiled once per process whichever of
the loop's specialisations runs (inlined, it added a second RK4 and four forward dynamics to
each specialisation's compile).  The small stages (:func:`sense`, :func:`feedback`,
:func:`command`, :func:`lag_step`, :func:`end_period`) are inlined: called, passing their
bundles cost about 0.3 µs per control sample, more than their work.

Contract:

1. Three bundles: :class:`Stage` (constants, ``NonIdealities.bundle``), :class:`Carry` (the
   state carried from sample to sample and from one segment of a run to the next) and
   :class:`Feed` (a call's seeded signals and its logs; 0 rows where unused).  With
   ``Stage.on`` False no kernel here is called: every run without non-idealities is the
   same to the bit as before they existed.
2. One control sample k (kg = the run's index), in this order:
   a. :func:`sense`, after the measurement noise: q rounded to the encoder's step; q̇
      replaced by the first-order low-pass of the backward difference of that q
      (v_k = a v_{k-1} + (1 - a)(q_k - q_{k-1}) / T, a = exp(-2 pi f_c T); v_0 = the
      measured q̇0).
   b. :func:`feedback`: the torque the measured criterion reads as applied over the last
      period (the commanded one, or the actuator's mean output), plus the seeded noise.
   c. the controller's sample; then :func:`command`: its torque enters a delay line of d
      periods (the torque of sample k arrives at k + d; before the first arrives the
      actuator holds the first command), a dropped sample keeps the last received command,
      the rate limit moves it at most ``rate_step`` from the last period's u, the saturation
      clips it: u, held over the period (the rate limiter starts from u, so it does not wind
      up beyond the limit).  At kg = 0 the rate limiter and the lag start at the first u.
   d. each integration step: :func:`lag_step`, the first-order lag x' = (u - x)/T_a
      integrated exactly over the step (the step holds the lag's mean output over it);
      then :func:`rk4_friction`, RK4 of the plant with that torque minus the friction torque
      of each RK4 stage's velocity (:func:`friction`), or without friction the plant's own
      RK4 (``models._dynamics.rk4``) with that torque.
   e. :func:`end_period`: the means over the period's integration steps of the applied
      torque and of the friction torque at each step's start, logged.
3. Friction, per joint: F_v q̇ + F_c tanh(q̇/eps) + F_s tanh(q̇/eps) exp(-(q̇/v_s)^2)
   + phi1/(1 + exp(-phi2 (q̇ + phi3))) - phi1/(1 + exp(-phi2 phi3)) (the last the sigmoid
   model of Gaz et al. 2019, zero at rest).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .._jit import JIT, LOOP
from ..models import _dynamics as D


class Stage(NamedTuple):
    on: bool  # any non-ideality (False: the loop does not call this module)
    friction: bool
    fv: np.ndarray  # n, N m s/rad
    fc: np.ndarray  # n, N m
    eps: np.ndarray  # n, rad/s
    fs: np.ndarray  # n, N m (Stribeck: the static excess over F_c)
    vs: np.ndarray  # n, rad/s
    s1: np.ndarray  # n, N m (sigmoid phi1)
    s2: np.ndarray  # n, s/rad
    s3: np.ndarray  # n, rad/s
    actuate: bool  # the command stage (delay, drops, rate, saturation, lag) acts
    delay: int  # control periods
    rate_on: bool
    rate_step: np.ndarray  # n, N m per control period
    limit_on: bool
    limit: np.ndarray  # n, N m
    lag_on: bool
    lag_alpha: float  # exp(-dt / T_a)
    lag_mean: float  # (1 - alpha) T_a / dt: the step's mean output is u + (x0 - u) lag_mean
    quant_on: bool
    quant: np.ndarray  # n, rad per encoder count
    diff_on: bool
    diff_a: float  # the velocity filter's exp(-2 pi f_c T) (0: the plain backward difference)
    period: float
    feedback: bool  # the criterion's torque is rewritten (applied, or with noise)
    applied: bool  # ... with the actuator's mean output instead of the command


class Carry(NamedTuple):
    hist: np.ndarray  # (d + 1) x n, the delay line
    cmd: np.ndarray  # n, the last command received
    act: np.ndarray  # n, the last u (after the rate limit and the saturation)
    u: np.ndarray  # n, the actuator's input held over the period
    lag: np.ndarray  # n, the lag's state
    out: np.ndarray  # n, the torque of the current integration step
    qprev: np.ndarray  # n, the last measured q (velocity by difference)
    vf: np.ndarray  # n, the filtered velocity
    acc: np.ndarray  # 2 x n, sums over the period: applied torque, friction torque
    mean: np.ndarray  # 2 x n, their means over the last period
    rk: np.ndarray  # 9 x n, RK4 scratch with friction


class Feed(NamedTuple):
    drop: np.ndarray  # bool N (0: none dropped)
    noise_tau: np.ndarray  # N x n (0 x n: none)
    tau_applied: np.ndarray  # N x n logs (0 rows: not logged)
    tau_friction: np.ndarray
    q_meas: np.ndarray
    dq_meas: np.ndarray


@njit(**JIT)
def friction(st, v, out):
    """out = the friction torque at joint velocities v (contract 3)."""
    for j in range(v.shape[0]):
        x = v[j]
        f = st.fv[j] * x
        if st.fc[j] != 0.0 or st.fs[j] != 0.0:
            sg = np.tanh(x / st.eps[j])
            f += st.fc[j] * sg
            if st.fs[j] != 0.0:
                r = x / st.vs[j]
                f += st.fs[j] * sg * np.exp(-r * r)
        if st.s1[j] != 0.0:
            f += st.s1[j] / (1.0 + np.exp(-st.s2[j] * (x + st.s3[j]))) - st.s1[j] / (1.0 + np.exp(-st.s2[j] * st.s3[j]))
        out[j] = f


@njit(**JIT)
def sense(st, c, qm, dqm, kg):
    """Contract 2a, in place on the measurement (qm, dqm)."""
    for j in range(qm.shape[0]):
        if st.quant_on:
            qm[j] = st.quant[j] * np.rint(qm[j] / st.quant[j])
        if st.diff_on:
            if kg == 0:
                c.vf[j] = dqm[j]
            else:
                c.vf[j] = st.diff_a * c.vf[j] + (1.0 - st.diff_a) * (qm[j] - c.qprev[j]) / st.period
            c.qprev[j] = qm[j]
            dqm[j] = c.vf[j]


@njit(**JIT)
def feedback(st, c, feed, tau_prev, kg, k):
    """Contract 2b: tau_prev (the criterion's applied torque of the last period) rewritten."""
    if kg == 0 or not st.feedback:
        return
    noisy = feed.noise_tau.shape[0] > 0
    for j in range(tau_prev.shape[0]):
        x = c.mean[0, j] if st.applied else tau_prev[j]
        if noisy:
            x += feed.noise_tau[k, j]
        tau_prev[j] = x


@njit(**JIT)
def command(st, c, feed, tau, kg, k):
    """Contract 2c: the actuator's input ``c.u`` from the controller's torque of sample kg."""
    n = tau.shape[0]
    slots = c.hist.shape[0]
    if kg == 0:
        for i in range(slots):
            for j in range(n):
                c.hist[i, j] = tau[j]
    else:
        for j in range(n):
            c.hist[kg % slots, j] = tau[j]
    arrive = (kg + 1) % slots  # written at kg - d (or, before that, the first command)
    dropped = kg > 0 and feed.drop.shape[0] > 0 and feed.drop[k]
    for j in range(n):
        if not dropped:
            c.cmd[j] = c.hist[arrive, j]
        x = c.cmd[j]
        if st.rate_on and kg > 0:  # from the torque applied last period: no wind-up beyond the limit
            x = min(max(x, c.act[j] - st.rate_step[j]), c.act[j] + st.rate_step[j])
        if st.limit_on:
            x = min(max(x, -st.limit[j]), st.limit[j])
        c.act[j] = x
        c.u[j] = x
        if kg == 0:
            c.lag[j] = x


@njit(**JIT)
def lag_step(st, c):
    """Contract 2d's lag: ``c.out`` = the torque of this integration step."""
    for j in range(c.u.shape[0]):
        if st.lag_on:
            x0 = c.lag[j]
            c.lag[j] = c.u[j] + (x0 - c.u[j]) * st.lag_alpha
            c.out[j] = c.u[j] + (x0 - c.u[j]) * st.lag_mean
        else:
            c.out[j] = c.u[j]
        c.acc[0, j] += c.out[j]


@njit(**JIT)
def _stage_torque(st, c, tau, v, te, first):
    friction(st, v, te)
    if first:
        for j in range(v.shape[0]):
            c.acc[1, j] += te[j]
    for j in range(v.shape[0]):
        te[j] = tau[j] - te[j]


@njit(**LOOP)
def rk4_friction(rob, rws, q, dq, tau, theta, h, st, c):
    """Classical RK4 of M q̈ + C q̇ + g = tau - friction(q̇), the friction at each stage's q̇."""
    n = q.shape[0]
    r = c.rk
    a1, a2, a3, a4, qs, vs, v2, v3, te = r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]
    _stage_torque(st, c, tau, dq, te, True)
    D.forward(rob, rws, q, dq, te, theta, a1)
    for j in range(n):
        qs[j] = q[j] + 0.5 * h * dq[j]
        vs[j] = dq[j] + 0.5 * h * a1[j]
        v2[j] = vs[j]
    _stage_torque(st, c, tau, vs, te, False)
    D.forward(rob, rws, qs, vs, te, theta, a2)
    for j in range(n):
        qs[j] = q[j] + 0.5 * h * v2[j]
        vs[j] = dq[j] + 0.5 * h * a2[j]
        v3[j] = vs[j]
    _stage_torque(st, c, tau, vs, te, False)
    D.forward(rob, rws, qs, vs, te, theta, a3)
    for j in range(n):
        qs[j] = q[j] + h * v3[j]
        vs[j] = dq[j] + h * a3[j]
    _stage_torque(st, c, tau, vs, te, False)
    D.forward(rob, rws, qs, vs, te, theta, a4)
    w = h / 6.0
    for j in range(n):
        q[j] = q[j] + w * (dq[j] + 2.0 * v2[j] + 2.0 * v3[j] + vs[j])
        dq[j] = dq[j] + w * (a1[j] + 2.0 * a2[j] + 2.0 * a3[j] + a4[j])


@njit(**JIT)
def end_period(st, c, feed, q, dq, qm, dqm, m, k):
    """Contract 2e: the period's mean applied and friction torques (kept for 2b, logged)."""
    for j in range(q.shape[0]):
        c.mean[0, j] = c.acc[0, j] / m
        c.mean[1, j] = c.acc[1, j] / m
        c.acc[0, j] = 0.0
        c.acc[1, j] = 0.0
        if feed.tau_applied.shape[0] > 0:
            feed.tau_applied[k, j] = c.mean[0, j]
        if feed.tau_friction.shape[0] > 0:
            feed.tau_friction[k, j] = c.mean[1, j]
        if feed.q_meas.shape[0] > 0:
            feed.q_meas[k, j] = qm[j]
            feed.dq_meas[k, j] = dqm[j]


@njit(**JIT)
def _vec(a, m):
    return a.shape[0] == m


@njit(**JIT)
def sizes_are(n, st, c, feed):
    """Every n-sized dimension of the bundles is n (the loop's size check, ``sim._loop``)."""
    ok = (_vec(st.fv, n) and _vec(st.fc, n) and _vec(st.eps, n) and _vec(st.fs, n) and _vec(st.vs, n)
          and _vec(st.s1, n) and _vec(st.s2, n) and _vec(st.s3, n) and _vec(st.rate_step, n)
          and _vec(st.limit, n) and _vec(st.quant, n) and c.hist.shape[1] == n and _vec(c.cmd, n)
          and _vec(c.act, n) and _vec(c.u, n) and _vec(c.lag, n) and _vec(c.out, n) and _vec(c.qprev, n)
          and _vec(c.vf, n) and c.acc.shape[1] == n and c.mean.shape[1] == n and c.rk.shape[1] == n
          and c.rk.shape[0] >= 9 and c.hist.shape[0] == st.delay + 1 and feed.noise_tau.shape[1] == n)
    for a in (feed.tau_applied, feed.tau_friction, feed.q_meas, feed.dq_meas):
        ok = ok and a.shape[1] == n
    return ok


# ----- the general path's entry points (sim.simulator) beside the kernels above, which it calls directly
@njit(**LOOP)
def stage_torque_py(st, c, tau, v, te, first):
    _stage_torque(st, c, tau, v, te, first)


@njit(**LOOP)
def friction_py(st, v, out):
    friction(st, v, out)
