"""The baselines' laws, compiled: one control sample of each, called by the control sample.

Each baseline of docs/method.md section 10 has its readable numpy law in its own file
under ``control/`` (``pd_gravity.py``, ``super_twisting.py``, ``composite_adaptive.py``,
``switching_tuning.py``, ``concurrent_learning.py``), which the general path runs, and
here the same law for the compiled path.  Contract:

1. A baseline's sample is phase (c) of the control sample (``control._step`` contract 1):
   :func:`start` at t = 0 and :func:`sample` at every sample dispatch on ``P.law.kind``
   to the baseline's own pair (``_start_*`` / ``_sample_*``).  They read the control
   sample's bundles (``P.law``: lam, K_d, Sat, Gamma, Omega_delta; ``P.table``: row 0 the
   estimate at t = 0 with the base K, phi, then switching and tuning's fixed models;
   ``P.sup``: its dwell and hysteresis; ``P.crit``: the filters' a/(s + a)) and their own
   :class:`Base` (``P.base``), and keep their state in :class:`BaseState` (``X.base``),
   ``X.theta_hat``, ``X.counters`` (the model in the loop, the sample of the last switch,
   the switches) and the measured monitor's filters ``X.mnp`` / ``X.mn``
   (``_laws.monitor_update``: the same filters as ``control._baseline.filter_update``).
2. The operations are the numpy law's, in compiled form; tests/test_baselines_compiled.py
   holds the two paths to 1e-9 on the paper's arm and the UR5, with each baseline's
   non-idealities and friction in the model.
3. Phase (b) (``_step.measure_robot``) gives them Y, y0 at (q̇r, q̈r), for PD plus gravity
   at q̇ = q̇r = q̈r = 0 (the gravity g(q): :func:`gravity_only`), and the filter
   regressors W1, w10, W2, w20 to the three that identify (:func:`uses_filters`).
4. Each writes the held torque to ``tau``, the estimate its law used to ``W.th_used`` and
   the torque to ``X.tau_prev``; :func:`sample` returns the control sample's switch record
   (switching and tuning's switch: (1, from, to, NaN, NaN, J_from, J_to)).
5. :func:`sample` and :func:`start` are compiled once, not inlined into each caller: the
   loop's specialisations compile one call each, whatever the number of baselines.
6. A sample allocates nothing for p = 1 (the payload mass; element loops, 1 x 1 inverse,
   norm and eigenvalue in closed form); for p > 1 only LAPACK's factorisations allocate
   (composite adaptation's inverse and norm, the affine flow, the stack's eigenvalues).
   Scratch is the built-ins' part of ``Work`` (``rate``, ``th_est``, ``wr``: p; ``wa``,
   ``wl``: p x p; ``tau_i``: n), which no baseline reads across samples, and
   ``BaseState.yi``, ``ui``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .._jit import JIT, LOOP, copy_into, fill
from ..registry import (CTRL_COMPOSITE, CTRL_CONCURRENT, CTRL_PD_GRAVITY, CTRL_SUPER_TWISTING,
                        CTRL_SWITCHING_TUNING)
from . import _laws as L

NO_SWITCH = (0, 0, 0, np.nan, np.nan, np.nan, np.nan)


class Base(NamedTuple):
    """A baseline's own gains (zeros and empty sizes for the built-in controllers)."""

    k1: np.ndarray  # n, super-twisting's k1 |S|^(1/2) sgn(S)
    k2: np.ndarray  # n, v' = -k2 sgn(S)
    weight: float  # composite: the prediction error's weight w
    forgetting: float  # composite: l0 of the bounded-gain forgetting
    gain_bound: float  # composite: k0
    alpha: float  # switching and tuning: J = alpha |e|^2 + beta I
    beta: float
    beta_t: float  # e^{-rho T}
    fixed: int  # models 1..fixed are the fixed ones (the candidates)
    free_running: bool  # the last model adapts and is never re-initialised
    models: int  # switching and tuning: identification models
    window: int  # concurrent learning: D in samples
    every: int  # a pair offered every ... samples
    stack_size: int
    cl_gain: float
    novelty: float
    min_norm: float


class BaseState(NamedTuple):
    v: np.ndarray  # n, super-twisting's integral term
    p_inv: np.ndarray  # p x p, composite: P^-1
    integral: np.ndarray  # models, switching and tuning: I_i
    score: np.ndarray  # models, J_i (scratch)
    models: np.ndarray  # models x p: row 0 the re-initialised adaptive model, [last: the free-running one]
    ring_w1: np.ndarray  # (window + 1) x n x p, concurrent learning: W1 at the last samples
    ring_w10: np.ndarray  # (window + 1) x n
    ring_cw2: np.ndarray  # (window + 1) x n x p: int_0^t W2
    ring_c0: np.ndarray  # (window + 1) x n: int_0^t (tau - w20)
    w2: np.ndarray  # n x p, W2 and w20 of the previous sample (trapezoid)
    w20: np.ndarray
    stack_y: np.ndarray  # stack_size x n x p, the history stack
    stack_u: np.ndarray  # stack_size x n
    count: np.ndarray  # int64 (1,), pairs in the stack
    yi: np.ndarray  # n x p, scratch: the pair offered to the stack
    ui: np.ndarray  # n


def no_base(n: int) -> Base:
    """The Base of a built-in controller (never read)."""
    return Base(np.zeros(n), np.zeros(n), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0, False, 0, 0, 1, 0, 0.0, 0.0, 0.0)


def new_base_state(n: int, p: int, base: Base | None = None) -> BaseState:
    m = 0 if base is None else base.models
    r = 0 if base is None or base.window == 0 else base.window + 1
    s = 0 if base is None else base.stack_size
    return BaseState(np.zeros(n), np.zeros((p, p)), np.zeros(m), np.zeros(m), np.zeros((m, p)), np.zeros((r, n, p)),
                     np.zeros((r, n)), np.zeros((r, n, p)), np.zeros((r, n)), np.zeros((n, p)), np.zeros(n),
                     np.zeros((s, n, p)), np.zeros((s, n)), np.zeros(1, np.int64), np.zeros((n, p)), np.zeros(n))


@njit(**JIT)
def is_baseline(kind):
    """A baseline's law (``computed_torque_nominal`` is built as adaptive SMC's, so never this kind)."""
    return kind >= CTRL_PD_GRAVITY


@njit(**JIT)
def uses_filters(kind):
    """Contract 3: the baselines that identify read the filter regressors."""
    return kind == CTRL_COMPOSITE or kind == CTRL_SWITCHING_TUNING or kind == CTRL_CONCURRENT


@njit(**JIT)
def gravity_only(kind):
    """Contract 3: PD plus gravity reads Y, y0 at q̇ = q̇r = q̈r = 0."""
    return kind == CTRL_PD_GRAVITY


@njit(**LOOP)
def start(P, X, W):
    """The baseline's state at t = 0 (after ``_step.init_state`` set theta_hat0, the counters
    and, for :func:`uses_filters`, the filters at the first measurement)."""
    b, kind = X.base, P.law.kind
    fill(b.v, 0.0)
    if kind == CTRL_COMPOSITE:
        b.p_inv[:, :] = 0.0
        for i in range(b.p_inv.shape[0]):
            b.p_inv[i, i] = 1.0 / P.law.gamma[i]
    elif kind == CTRL_SWITCHING_TUNING:
        fill(b.integral, 0.0)
        for m in range(b.models.shape[0]):
            copy_into(P.table.thetas[m], b.models[m])
    elif kind == CTRL_CONCURRENT:
        b.ring_w1[:, :, :] = 0.0
        b.ring_w10[:, :] = 0.0
        b.ring_cw2[:, :, :] = 0.0
        b.ring_c0[:, :] = 0.0
        b.ring_w1[0, :, :] = W.w1
        b.ring_w10[0, :] = W.w10
        b.w2[:, :] = W.w2
        copy_into(W.w20, b.w20)
        b.count[0] = 0


@njit(**LOOP)
def sample(P, X, W, k, tau):
    """Phase (c) for a baseline (contract 1); returns the switch record (contract 4)."""
    kind = P.law.kind
    rec = NO_SWITCH
    if kind == CTRL_PD_GRAVITY:
        _sample_pd(P, W, tau)
        copy_into(P.table.thetas[0], W.th_used)
    elif kind == CTRL_SUPER_TWISTING:
        _sample_st(P, X, W, tau)
        copy_into(P.table.thetas[0], W.th_used)
    elif kind == CTRL_COMPOSITE:
        _sample_composite(P, X, W, k, tau)
    elif kind == CTRL_SWITCHING_TUNING:
        rec = _sample_switching(P, X, W, k, tau)
    else:
        _sample_concurrent(P, X, W, k, tau)
    copy_into(tau, X.tau_prev)
    return rec


# ----- PD plus gravity, super-twisting ---------------------------------------------------------
@njit(**JIT)
def _clip(u, limit):
    return min(limit, max(-limit, u))


@njit(**JIT)
def _dot_row(y, j, theta):
    acc = 0.0
    for i in range(theta.shape[0]):
        acc += y[j, i] * theta[i]
    return acc


@njit(**JIT)
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(**JIT)
def _sample_pd(P, W, tau):
    """tau = Sat[g(q; theta_hat) - lam K_d e - K_d ė] (``pd_gravity.py`` contract 1)."""
    lw, th = P.law, P.table.thetas[0]
    for j in range(tau.shape[0]):
        g = _dot_row(W.y, j, th) + W.y0[j]
        tau[j] = _clip(g - lw.lam[j] * lw.kd[j] * W.e[j] - lw.kd[j] * W.de[j], lw.tau_max[j])


@njit(**JIT)
def _sample_st(P, X, W, tau):
    """tau = Sat[Y theta_hat + y0 - K_d S - k1 |S|^(1/2) sgn S + v], v <- v - k2 T sgn S within
    +-tau_max (``super_twisting.py`` contracts 1-2)."""
    lw, b, th = P.law, P.base, P.table.thetas[0]
    v = X.base.v
    for j in range(tau.shape[0]):
        s = W.s[j]
        sg = _sign(s)
        u = _dot_row(W.y, j, th) + W.y0[j] - lw.kd[j] * s - b.k1[j] * np.sqrt(abs(s)) * sg + v[j]
        tau[j] = _clip(u, lw.tau_max[j])
        v[j] = _clip(v[j] - b.k2[j] * P.period * sg, lw.tau_max[j])


# ----- the identifying baselines' shared pieces ----------------------------------------------
@njit(**JIT)
def _filters(P, X, W):
    """The measured criterion's filters one sample on: W.yf, W.yf0 and tau_f = X.mn[0]."""
    cr = P.crit
    L.monitor_update(W.w1, W.w10, W.w2, W.w20, X.tau_prev, cr.bandwidth, cr.alpha, cr.g0, cr.g1, cr.beta, P.period,
                     X.mnp, X.mn, X.rmat, X.bvec, X.cval, W.yf, W.yf0)


@njit(**JIT)
def smc_law(P, W, theta, i, out):
    """Eq. (5) with theta and table row i's K_i, phi_i: the control sample's law, which the
    built-ins (``control._step``) and the SMC-based baselines here share."""
    lw = P.law
    L.smc_law_into(W.y, W.y0, theta, W.s, lw.kd, P.table.k[i], P.table.phi[i], lw.boundary, lw.tau_max, out)


@njit(**JIT)
def _nonzero(a):
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if a[i, j] != 0.0:
                return True
    return False


@njit(**JIT)
def affine_flow_inplace(theta, pm, info, c, period, lw, rate):
    """theta after ``period`` of theta' = -P info theta + c (held), exactly, then through the
    smooth projection (``control._baseline.affine_flow``, the same steps); ``rate`` is
    scratch (p).  Allocation-free for p = 1; for p > 1 LAPACK's factorisations allocate."""
    p = theta.shape[0]
    if not _nonzero(info):
        L.projection_flow_inplace(theta, c, lw.lower, lw.upper, lw.delta, period)
        return
    if p == 1:  # the same flow in closed form, no LAPACK call: mu = P info, free = e^{-x} theta + gain c
        m = max(pm[0, 0] * info[0, 0], 0.0)
        x = m * period
        gain = -np.expm1(-x) / m if x > 1e-12 else period
        rate[0] = (np.exp(-x) * theta[0] + gain * c[0] - theta[0]) / period
        L.projection_flow_inplace(theta, rate, lw.lower, lw.upper, lw.delta, period)
        return
    lo = np.linalg.cholesky(0.5 * (pm + pm.T))
    mu, vec = np.linalg.eigh(lo.T @ info @ lo)
    to_u = vec.T @ np.linalg.inv(lo)
    u = to_u @ theta
    d = to_u @ c
    z = np.empty(p)
    for i in range(p):
        m = max(mu[i], 0.0)
        x = m * period
        gain = -np.expm1(-x) / m if x > 1e-12 else period
        z[i] = np.exp(-x) * u[i] + gain * d[i]
    free = (lo @ vec) @ z
    for i in range(p):
        rate[i] = (free[i] - theta[i]) / period
    L.projection_flow_inplace(theta, rate, lw.lower, lw.upper, lw.delta, period)


# ----- composite adaptation -------------------------------------------------------------------
@njit(**JIT)
def _sample_composite(P, X, W, k, tau):
    """``composite_adaptive.py`` contracts 1-5.  Scratch (contract 6): P in W.wa, the
    information matrix in W.wl, the flow's constant c in W.wr, Y^T S in W.rate, the
    prediction term in W.th_est."""
    lw, b, th = P.law, P.base, X.theta_hat
    smc_law(P, W, th, 0, tau)
    copy_into(th, W.th_used)
    p_inv, pm, info, c = X.base.p_inv, W.wa, W.wl, W.wr
    p = th.shape[0]
    if p == 1:  # no LAPACK call for a 1 x 1 inverse
        pm[0, 0] = 1.0 / p_inv[0, 0]
    else:
        pm[:, :] = np.linalg.inv(p_inv)
    L.psi_into(W.y, W.s, W.rate)
    for i in range(p):  # c = P Psi = -(P Y^T S)
        acc = 0.0
        for m in range(p):
            acc += pm[i, m] * W.rate[m]
        c[i] = acc
    info[:, :] = 0.0
    if k > 0:
        _filters(P, X, W)
        w = b.weight
        n = W.yf.shape[0]
        u = W.th_est
        for i in range(p):  # info = w Yf^T Yf; u = Yf^T (yf0 - tau_f)
            for m in range(p):
                acc = 0.0
                for j in range(n):
                    acc += W.yf[j, i] * W.yf[j, m]
                info[i, m] = w * acc
            acc = 0.0
            for j in range(n):
                acc += W.yf[j, i] * (W.yf0[j] - X.mn[0, j])
            u[i] = acc
        for i in range(p):  # c -= w P u
            acc = 0.0
            for m in range(p):
                acc += pm[i, m] * u[m]
            c[i] = c[i] - w * acc
        _gain_update(p_inv, pm, info, b, P.period)
    affine_flow_inplace(th, pm, info, c, P.period, lw, W.th_est)


@njit(**JIT)
def _gain_update(p_inv, pm, info, b, period):
    """P^-1 after the period, d(P^-1)/dt = -l P^-1 + info, l = l0 (1 - |P|_2 / k0) held."""
    p = pm.shape[0]
    norm = abs(pm[0, 0]) if p == 1 else np.linalg.norm(pm, 2)
    lam = max(0.0, b.forgetting * (1.0 - norm / b.gain_bound))
    exact = lam * period < 1e-12
    decay = 1.0 if exact else np.exp(-lam * period)
    g = 0.0 if exact else (1.0 - decay) / lam
    for i in range(p):  # P^-1 = sym(decay P^-1 + g info), or P^-1 + T info
        for m in range(i, p):
            if exact:
                a = p_inv[i, m] + period * info[i, m]
                z = p_inv[m, i] + period * info[m, i]
            else:
                a = decay * p_inv[i, m] + g * info[i, m]
                z = decay * p_inv[m, i] + g * info[m, i]
            p_inv[i, m] = 0.5 * (a + z)
            p_inv[m, i] = p_inv[i, m]


# ----- switching and tuning -------------------------------------------------------------------
@njit(**JIT)
def _sample_switching(P, X, W, k, tau):
    """``switching_tuning.py`` contracts 1-5; the model in the loop is X.counters[0]."""
    b, bs, ctr = P.base, X.base, X.counters
    models = bs.models
    rec = NO_SWITCH
    if k > 0:
        _filters(P, X, W)
        best = _monitor(P, X, W)
        sigma = ctr[0]
        if best != sigma and k - ctr[1] >= P.sup.dwell_steps and \
                (1.0 + P.sup.hysteresis) * bs.score[best] < bs.score[sigma]:
            rec = (1, sigma, best, np.nan, np.nan, bs.score[sigma], bs.score[best])
            ctr[0] = best
            ctr[1] = k
            ctr[2] += 1
            if 1 <= best <= b.fixed:  # a fixed model won: re-initialise the adaptive one
                copy_into(models[best], models[0])
                bs.integral[0] = bs.integral[best]
    sigma = ctr[0]
    smc_law(P, W, models[sigma], sigma, tau)
    copy_into(models[sigma], W.th_used)
    if k > 0 and P.law.any_gamma:
        _tune(P, W, X.mn[0], models[0])
        if b.free_running:
            _tune(P, W, X.mn[0], models[models.shape[0] - 1])
    return rec


@njit(**JIT)
def _monitor(P, X, W):
    """J_i = alpha |e_i|^2 + beta I_i of every model into X.base.score; the first argmin."""
    b, bs = P.base, X.base
    n, p = W.yf.shape
    best = 0
    for m in range(bs.models.shape[0]):
        e2 = 0.0
        for j in range(n):
            acc = 0.0
            for i in range(p):
                acc += W.yf[j, i] * bs.models[m, i]
            e = (X.mn[0, j] - W.yf0[j]) - acc
            e2 += e * e
        bs.integral[m] = b.beta_t * bs.integral[m] + P.period * e2
        bs.score[m] = b.alpha * e2 + b.beta * bs.integral[m]
        if bs.score[m] < bs.score[best]:
            best = m
    return best


@njit(**JIT)
def _tune(P, W, tauf, theta):
    """theta' = Proj(Gamma Yf^T e / (1 + |Yf|^2)), e = tau_f - yf0 - Yf theta, held over the
    period.  Scratch (contract 6): e in W.tau_i, the rate in W.rate."""
    lw = P.law
    n, p = W.yf.shape
    e, rate = W.tau_i, W.rate
    norm2 = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(p):
            acc += W.yf[j, i] * theta[i]
            norm2 += W.yf[j, i] * W.yf[j, i]
        e[j] = tauf[j] - W.yf0[j] - acc
    for i in range(p):
        acc = 0.0
        for j in range(n):
            acc += W.yf[j, i] * e[j]
        rate[i] = lw.gamma[i] * acc / (1.0 + norm2)
    L.projection_flow_inplace(theta, rate, lw.lower, lw.upper, lw.delta, P.period)


# ----- concurrent learning --------------------------------------------------------------------
@njit(**JIT)
def _sample_concurrent(P, X, W, k, tau):
    """``concurrent_learning.py`` contracts 1-4.  Scratch (contract 6): the rate in W.rate,
    the stack's information in W.wl, diag(Gamma) in W.wa, Gamma times the rate in W.wr."""
    lw, b, bs, th = P.law, P.base, X.base, X.theta_hat
    smc_law(P, W, th, 0, tau)
    copy_into(th, W.th_used)
    m = b.window
    if k > 0:
        _integrate(bs, W, X.tau_prev, k, m, P.period)
    if k >= m and k % b.every == 0:
        _offer(b, bs, W, k, m)
    n, p = W.y.shape
    info, rate, pm, c = W.wl, W.rate, W.wa, W.wr
    info[:, :] = 0.0
    L.psi_into(W.y, W.s, rate)
    for s in range(bs.count[0]):
        for i in range(p):
            for j in range(n):
                rate[i] += b.cl_gain * bs.stack_y[s, j, i] * bs.stack_u[s, j]
                for l in range(p):
                    info[i, l] += b.cl_gain * bs.stack_y[s, j, i] * bs.stack_y[s, j, l]
    pm[:, :] = 0.0
    for i in range(p):
        pm[i, i] = lw.gamma[i]
        c[i] = lw.gamma[i] * rate[i]
    affine_flow_inplace(th, pm, info, c, P.period, lw, W.th_est)


@njit(**JIT)
def _integrate(bs, W, tau_prev, k, m, period):
    """The ring buffers with sample k (``concurrent_learning.py`` contract 2)."""
    i, j = k % (m + 1), (k - 1) % (m + 1)
    n, p = W.w1.shape
    for a in range(n):
        bs.ring_w10[i, a] = W.w10[a]
        bs.ring_c0[i, a] = bs.ring_c0[j, a] + period * tau_prev[a] - 0.5 * period * (bs.w20[a] + W.w20[a])
        bs.w20[a] = W.w20[a]
        for c in range(p):
            bs.ring_w1[i, a, c] = W.w1[a, c]
            bs.ring_cw2[i, a, c] = bs.ring_cw2[j, a, c] + 0.5 * period * (bs.w2[a, c] + W.w2[a, c])
            bs.w2[a, c] = W.w2[a, c]


@njit(**JIT)
def _offer(b, bs, W, k, m):
    """The history stack after offering the window's pair (Yi, Ui) (contract 3 of
    ``concurrent_learning.py``), built in ``bs.yi``, ``bs.ui``.  With a full stack the
    pair replaces the one whose replacement most raises the least eigenvalue of the
    stack's sum of Yi^T Yi (W.wa, the trial in W.wl; p = 1 in closed form)."""
    i, j = k % (m + 1), (k - m) % (m + 1)
    yi, ui = bs.yi, bs.ui
    n, p = yi.shape
    size = 0.0
    for a in range(n):
        ui[a] = bs.ring_c0[i, a] - bs.ring_c0[j, a] - (bs.ring_w10[i, a] - bs.ring_w10[j, a])
        for c in range(p):
            yi[a, c] = bs.ring_w1[i, a, c] - bs.ring_w1[j, a, c] + bs.ring_cw2[i, a, c] - bs.ring_cw2[j, a, c]
            size += yi[a, c] * yi[a, c]
    if size <= b.min_norm ** 2:
        return
    count = bs.count[0]
    if count < b.stack_size:
        if count > 0 and _distance2(yi, bs.stack_y[count - 1]) < b.novelty * size:
            return
        _store(bs, yi, ui, count)
        bs.count[0] = count + 1
        return
    gram, trial = W.wa, W.wl
    _gram_into(bs.stack_y, count, gram)
    current = _least_eigenvalue(gram)
    best, top = 0, -np.inf
    for s in range(count):
        for r in range(p):
            for c in range(p):
                old, add = 0.0, 0.0
                for a in range(n):
                    old += bs.stack_y[s, a, r] * bs.stack_y[s, a, c]
                    add += yi[a, r] * yi[a, c]
                trial[r, c] = gram[r, c] - old + add  # the numpy law's order
        value = _least_eigenvalue(trial)
        if value > top:
            best, top = s, value
    if top <= current * (1.0 + 1e-9):
        return
    _store(bs, yi, ui, best)


@njit(**JIT)
def _distance2(a, b):
    acc = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            d = a[i, j] - b[i, j]
            acc += d * d
    return acc


@njit(**JIT)
def _store(bs, yi, ui, slot):
    for a in range(yi.shape[0]):
        bs.stack_u[slot, a] = ui[a]
        for c in range(yi.shape[1]):
            bs.stack_y[slot, a, c] = yi[a, c]


@njit(**JIT)
def _gram_into(stack, count, out):
    """out = sum over the first ``count`` of stack[s]^T stack[s]."""
    n, p = stack.shape[1], stack.shape[2]
    for r in range(p):
        for c in range(p):
            acc = 0.0
            for s in range(count):
                for a in range(n):
                    acc += stack[s, a, r] * stack[s, a, c]
            out[r, c] = acc


@njit(**JIT)
def _least_eigenvalue(a):
    """The least eigenvalue of the symmetric ``a`` (p = 1: its entry; else LAPACK, which allocates)."""
    if a.shape[0] == 1:
        return a[0, 0]
    return np.linalg.eigvalsh(a)[0]
