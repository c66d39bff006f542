"""The compiled closed loop: one implementation for every compiled robot and controller.

Generic in n (joints) and p (parameters); the robot enters as a compiled record
(``models._dynamics``), the controller as its parameter bundles (``control._step``).
It is the loop of ``sim.simulator.simulate`` (whose module docstring states the timing)
with every component compiled:

    for k in 0..N-1:
        apply the events due at the sample's first integration step
        measure: q + n_q[k], q̇ + n_q̇[k] (or the true state without noise)
        [non-idealities: the sensors; the criterion's applied torque]
        control_sample (sliding, robot arrays, decide): the torque held over [t_k, t_k + T)
        [non-idealities: the command through delay, drops, rate limit, saturation]
        log row k (q, q̇, e = q - q_d and V are the plant's true values)
        m RK4 steps of dt, applying the events due at each [with the lag and friction]
        stop, marked diverged, when the state is non-finite or leaves the bound

Contract:

1. Inputs are bundles checked by the driver (``sim.compiled``), which owns all shape
   checks; :func:`run` trusts them.  It returns (samples done, diverged, resets).
2. ``run(..., two_link=True)`` is the same loop compiled for the paper's arm.  numba
   compiles ``run`` once per argument type and caches each; a process compiles only the
   ones it calls.  With ``two_link`` given, ``run`` first checks that the robot is the
   two-link form and that every n- or p-sized dimension of the bundles is 2
   (:func:`sizes_are`; if not, it returns (-1, False, 0) and does nothing).  Past that
   check the compiler knows the form and the sizes as constants: it drops the serial
   chain's branches and unrolls every loop over joints and parameters, instead of
   looping over sizes read from the arrays.  The operations and their order are the
   same, so the trajectory is the same to the bit.  On Fig. 3 a control sample then
   costs about 96 ns, against 140 ns with the sizes read at run time and 108 ns in the
   legacy two-link loop (``benchmarks/fig3_loop_ratio.py``).  The loop is written once,
   in :func:`run`, after the branch that sets n and p: each specialisation then compiles
   one copy of it (a cold compile of either costs about what the loop did before the
   specialisation; an inlined loop called from both branches took 2.5 times as long).
3. A run can be cut into segments of consecutive samples, one call each (a long run with
   the memory of one segment: ``sim.compiled.simulate_fast_segments``).  A call computes
   the run's samples k0 .. k0 + N - 1 (N the rows of ``sig``; ``run_.k0``): events and
   switches are numbered on the run's grid, the signals and the log by the call's rows.
   With k0 > 0 it starts from the state the previous call left in B, X and W (the plant's
   q, q̇ and theta, the controller's state) instead of the initial state, and skips the
   events before step k0 m, which that call applied.  The same operations in
   the same order: the segments' rows are the whole run's, bit for bit.
4. The plant's and sensors' non-idealities are the stages of ``sim._nonideal`` (its
   contract 2 is their order), called only when ``st.on``: without them the loop runs
   the operations it ran before they existed, so those runs are the same to the bit.
   Their state (``c``) is carried across segments like B, X and W.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .._jit import JIT, LOOP, borrowed, copy_into
from ..control import _laws as L
from ..control import _step as S
from ..models import _dynamics as D
from ..registry import FORM_TWOLINK
from . import _nonideal as NI


class Plant(NamedTuple):
    theta0: np.ndarray  # p
    q0: np.ndarray  # n
    dq0: np.ndarray  # n
    ev_steps: np.ndarray  # int64, integration step of each event
    ev_thetas: np.ndarray  # events x p


class Run(NamedTuple):
    dt: float
    substeps: int
    state_bound: float
    full_log: bool
    noisy: bool
    k0: int = 0  # the run's sample index of this call's first sample; > 0: continue (contract 3)


class Signals(NamedTuple):
    qd: np.ndarray  # N x n, the reference on the control grid
    dqd: np.ndarray
    ddqd: np.ndarray
    noise_q: np.ndarray  # N x n (0 x n without noise)
    noise_dq: np.ndarray


class Log(NamedTuple):
    q: np.ndarray  # N x n (0 rows without full_log)
    dq: np.ndarray
    e: np.ndarray  # N x n, always
    s: np.ndarray
    tau: np.ndarray  # always
    theta_hat: np.ndarray  # N x p, always
    theta: np.ndarray
    candidate: np.ndarray  # int64 N, always
    v: np.ndarray
    q_end: np.ndarray  # n, the state when the loop stopped
    dq_end: np.ndarray


class Switches(NamedTuple):
    k: np.ndarray  # int64
    source: np.ndarray  # int64
    target: np.ndarray  # int64
    vdot: np.ndarray
    v: np.ndarray
    score_from: np.ndarray
    score_to: np.ndarray


class Buffers(NamedTuple):
    """The loop's own arrays (allocated by the caller, which owns them: ``_jit.borrowed``)."""

    q: np.ndarray  # n, the plant's state
    dq: np.ndarray
    theta_now: np.ndarray  # p, the plant's parameters
    qm: np.ndarray  # n, what the controller measures
    dqm: np.ndarray
    tau: np.ndarray  # n, the held torque
    wv: np.ndarray  # n x p, the momentum regressor at the plant's q (V with noise)
    wv0: np.ndarray
    rk: np.ndarray  # 6 x n, RK4 stages


def new_buffers(n: int, p: int) -> Buffers:
    return Buffers(np.zeros(n), np.zeros(n), np.zeros(p), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, p)),
                   np.zeros(n), np.zeros((6, n)))


@njit(**JIT)
def apply_events(plant, next_ev, step, theta_now):
    """theta of every event due at integration step ``step``; returns the next event's index."""
    while next_ev < plant.ev_steps.shape[0] and plant.ev_steps[next_ev] <= step:
        copy_into(plant.ev_thetas[next_ev], theta_now)
        next_ev += 1
    return next_ev


@njit(**JIT)
def out_of_bounds(q, dq, bound):
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])) or abs(q[j]) > bound or abs(dq[j]) > bound:
            return True
    return False


@njit(**JIT)
def measure(q, dq, noisy, noise_q, noise_dq, k, qm, dqm):
    """What the controller measures at sample k: q + n_q[k], q̇ + n_q̇[k] (copied, not aliased)."""
    for j in range(q.shape[0]):
        qm[j] = q[j] + noise_q[k, j] if noisy else q[j]
        dqm[j] = dq[j] + noise_dq[k, j] if noisy else dq[j]


@njit(**JIT)
def _vec(a, m):
    return a.shape[0] == m


@njit(**JIT)
def _mat(a, r, c):
    return a.shape[0] == r and a.shape[1] == c


@njit(**JIT)
def _cols(a, c):
    return a.shape[1] == c


@njit(**JIT)
def sizes_are(n, p, P, X, W, B, plant, sig, log, st, c, feed):
    """Every n- or p-sized dimension of the loop's arrays is n or p (leading dimensions that
    count samples, candidates or monitor slots are not checked)."""
    lw, cr = P.law, P.crit
    return (_vec(W.e, n) and _vec(W.de, n) and _vec(W.s, n) and _vec(W.dqr, n) and _vec(W.ddqr, n)
            and _mat(W.y, n, p) and _vec(W.y0, n) and _mat(W.w1, n, p) and _vec(W.w10, n) and _mat(W.w2, n, p)
            and _vec(W.w20, n) and _mat(W.wsm, n, p) and _vec(W.wsm0, n) and _vec(W.tau_i, n) and _vec(W.rate, p)
            and _vec(W.th_est, p) and _vec(W.th_used, p) and _mat(W.wa, p, p) and _mat(W.wl, p, p)
            and _vec(W.wr, p) and _mat(W.yf, n, p) and _vec(W.yf0, n)
            and _mat(W.z1, n, p) and _vec(W.z10, n) and _mat(W.z2, n, p) and _vec(W.z20, n) and _mat(W.zf, n, p)
            and X.mnz.shape[1] == n and X.mnz.shape[2] == p and _mat(X.ivr[0], p, p) and _vec(X.ivb, p)
            and _vec(X.theta_hat, p) and _vec(X.tau_prev, n) and X.mnp.shape[1] == n and X.mnp.shape[2] == p
            and _cols(X.mn, n) and _mat(X.rmat, p, p) and _vec(X.bvec, p)
            and _vec(B.q, n) and _vec(B.dq, n) and _vec(B.theta_now, p) and _vec(B.qm, n) and _vec(B.dqm, n)
            and _vec(B.tau, n) and _mat(B.wv, n, p) and _vec(B.wv0, n) and _cols(B.rk, n)
            and _vec(lw.lam, n) and _vec(lw.kd, n) and _vec(lw.tau_max, n) and _vec(lw.gamma, p)
            and _vec(lw.lower, p) and _vec(lw.upper, p) and _vec(lw.delta, p)
            and _vec(P.base.k1, n) and _vec(P.base.k2, n) and _vec(X.base.v, n) and _mat(X.base.p_inv, p, p)
            and _cols(X.base.models, p) and _vec(X.base.w20, n) and _mat(X.base.w2, n, p)
            and _mat(X.base.yi, n, p) and _vec(X.base.ui, n)
            and _cols(P.table.thetas, p) and _cols(P.table.k, n) and _cols(P.table.phi, n)
            and _vec(cr.weight, p) and _vec(cr.lower, p) and _vec(cr.upper, p)
            and _vec(plant.q0, n) and _vec(plant.dq0, n) and _vec(plant.theta0, p) and _cols(plant.ev_thetas, p)
            and _cols(sig.qd, n) and _cols(sig.dqd, n) and _cols(sig.ddqd, n) and _cols(sig.noise_q, n)
            and _cols(sig.noise_dq, n)
            and _cols(log.q, n) and _cols(log.dq, n) and _cols(log.e, n) and _cols(log.s, n) and _cols(log.tau, n)
            and _cols(log.theta_hat, p) and _cols(log.theta, p) and _vec(log.q_end, n) and _vec(log.dq_end, n)
            and NI.sizes_are(n, st, c, feed))


@njit(**LOOP)
def run(rob, rws, P, X, W, B, plant, run_, sig, log, sw, st, c, feed, two_link=None):
    """The loop of the module docstring.  Returns (samples done, diverged, resets).

    ``two_link``: None (any robot) or True (the paper's arm, contract 2).
    """
    rob, rws, P, X, W, B = borrowed(rob), borrowed(rws), borrowed(P), borrowed(X), borrowed(W), borrowed(B)
    plant, sig, log, sw = borrowed(plant), borrowed(sig), borrowed(log), borrowed(sw)
    st, c, feed = borrowed(st), borrowed(c), borrowed(feed)
    if isinstance(two_link, bool):  # decided when numba compiles: only one branch is compiled
        if not (rob[0] == FORM_TWOLINK and sizes_are(2, 2, P, X, W, B, plant, sig, log, st, c, feed)):
            return -1, False, 0
        n = 2
        p = 2
    else:
        n = plant.q0.shape[0]
        p = plant.theta0.shape[0]
    n_samples = sig.qd.shape[0]
    noisy = run_.noisy
    staged = st.on
    exact_q = not noisy and not (staged and st.quant_on)  # the controller measures the plant's own q
    q, dq, theta_now, qm, dqm, tau = B.q, B.dq, B.theta_now, B.qm, B.dqm, B.tau
    m = run_.substeps
    k0 = run_.k0
    if k0 == 0:  # the run's start; else continue from the buffers (contract 3)
        copy_into(plant.q0, q)
        copy_into(plant.dq0, dq)
        copy_into(plant.theta0, theta_now)
        measure(q, dq, noisy, sig.noise_q, sig.noise_dq, 0, qm, dqm)
        if staged:
            NI.sense(st, c, qm, dqm, 0)
        S.start(rob, rws, P, X, W, qm, dqm)
    log_v = run_.full_log and exact_q
    next_ev = 0
    while next_ev < plant.ev_steps.shape[0] and plant.ev_steps[next_ev] < k0 * m:  # applied before (contract 3)
        next_ev += 1
    n_sw = 0
    for k in range(n_samples):
        step0 = (k0 + k) * m
        next_ev = apply_events(plant, next_ev, step0, theta_now)
        measure(q, dq, noisy, sig.noise_q, sig.noise_dq, k, qm, dqm)
        if staged:
            NI.sense(st, c, qm, dqm, k0 + k)
            NI.feedback(st, c, feed, X.tau_prev, k0 + k, k)
        kin_at_q = exact_q  # the sample's kinematics are the plant's own q
        rec = S.control_sample(rob, rws, P, X, W, k0 + k, qm, dqm, sig.qd[k], sig.dqd[k], sig.ddqd[k], theta_now, tau,
                               log_v)
        if staged:
            NI.command(st, c, feed, tau, k0 + k, k)
        if rec[0] == 1:
            sw.k[n_sw] = k0 + k
            sw.source[n_sw] = rec[1]
            sw.target[n_sw] = rec[2]
            sw.vdot[n_sw] = rec[3]
            sw.v[n_sw] = rec[4]
            sw.score_from[n_sw] = rec[5]
            sw.score_to[n_sw] = rec[6]
            n_sw += 1
        for j in range(n):
            log.e[k, j] = W.e[j] if exact_q else q[j] - sig.qd[k, j]  # the true tracking error
            log.tau[k, j] = tau[j]
        for i in range(p):
            log.theta_hat[k, i] = W.th_used[i]
        log.candidate[k] = X.counters[0]
        if run_.full_log:
            for j in range(n):
                log.q[k, j] = q[j]
                log.dq[k, j] = dq[j]
                log.s[k, j] = W.s[j]
            for i in range(p):
                log.theta[k, i] = theta_now[i]
            if not exact_q:  # V with the plant's own q
                D.kinematics(rob, rws, q)
                kin_at_q = True
                D.momentum(rob, rws, W.s, B.wv, B.wv0)
                log.v[k] = L.lyapunov_value(W.s, B.wv, B.wv0, theta_now)
            else:
                log.v[k] = L.lyapunov_value(W.s, W.wsm, W.wsm0, theta_now)
        for j in range(m):
            next_ev = apply_events(plant, next_ev, step0 + j, theta_now)
            if staged:
                NI.lag_step(st, c)
            if staged and st.friction:
                NI.rk4_friction(rob, rws, q, dq, c.out, theta_now, run_.dt, st, c)
            else:  # one RK4 in the loop: the held torque, or the actuator's (sim._nonideal contract 2d)
                D.rk4(rob, rws, q, dq, c.out if staged else tau, theta_now, run_.dt, B.rk, kin_at_q and j == 0)
        if staged:
            NI.end_period(st, c, feed, q, dq, qm, dqm, m, k)
        if out_of_bounds(q, dq, run_.state_bound):
            copy_into(q, log.q_end)
            copy_into(dq, log.dq_end)
            return k + 1, True, n_sw
    copy_into(q, log.q_end)
    copy_into(dq, log.dq_end)
    return n_samples, False, n_sw
