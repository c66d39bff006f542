"""The control sample, compiled: the one sequencing of every built-in controller.

Every built-in law (computed torque, classical and adaptive SMC, the hybrid SMC with
either supervisor and either criterion) is one call of :func:`decide` per control
sample.  The readable path (``ComputedTorque.step``, ``AdaptiveSMC.step``,
``HybridSMC.step``) and the compiled loop (``sim._loop``) both call it; nothing else
sequences the hybrid logic.

Contract:

1. A control sample is three phases: (a) sliding variables from the measurement and
   the reference (``_laws.sliding_into``); (b) the robot's arrays at the measured state,
   all affine in theta (``models._dynamics.evaluate``: Y, y0 at (q̇r, q̈r); the momentum
   regressor at S for V; the filter regressors for the measured monitor); (c)
   :func:`decide`.  :func:`control_sample` does all three for a compiled robot; a Python
   robot supplies (b) from its methods and calls :func:`decide` itself.
1b. With friction in the model (``models.friction_model``; ``Law.fric_at`` < p), theta's
   entries from ``fric_at`` on are per-joint viscous F_v and/or Coulomb F_c friction, which
   enter the dynamics as F_v q̇ + F_c tanh(q̇ / eps): phase (b) writes their columns of Y
   and of the bias regressor W2 (:func:`model_friction`) at the measured q̇; the momentum
   regressors have none (friction is not inertia), so those columns stay 0.
2. :func:`decide` is, in order (Section III; docs/method.md): the monitor update (measured
   criterion, from the second sample on, with the torque of the previous period); the
   law of eq. (5) with the candidate in the loop; if the dwell has passed and
   max|S| > dead_zone, the resetting inequality dV/dt + sigma V <= 0 for the judged law;
   on a violation the supervisor's choice, and on a reset theta_hat = theta_i and the
   law again; then adaptation over the period (when Gamma > 0 and the controller adapts:
   always for adaptive SMC; for the hybrid when ``adapt`` or with the initial
   controller).  With ``Supervision.reevaluate`` off this is the paper's Algorithms, to
   the bit.
2b. The candidates are models of theta's first ``Law.fric_at`` entries (the payload).  The
   measured criterion scores candidate i by its profile cost: its payload with the friction
   the monitor's data prefer for that payload (``_laws.candidate_into``), and a reset to it
   sets theta_hat to that pair; with the oracle or Algorithm 1 (which rank no candidates by
   the data) a reset sets the payload and keeps the estimate's friction.  The "candidate"
   judge judges candidate i's law with its payload and the estimate's friction.  Without friction in the model
   fric_at = p: the same operations as before it existed.
2a. With ``Supervision.reevaluate`` on (Algorithm 2 with the measured criterion; not in
   the paper), before the adaptation: if the dwell has passed and the inequality did not
   decide at this sample, the re-evaluation (``_laws.hysteresis_target``: hysteresis
   switching on the monitoring signal, gated by the excitation of the switch, with no
   condition on |S|); its switch resets like the paper's, starts a new dwell and
   multiplies the monitor's moments by ``Supervision.discount``
   (``Instantaneous.switch_discount``).  A violation's choice of a *different*
   candidate must then pass the same test (and discounts too); a re-reset to the
   candidate in the loop keeps the paper's rule.  With ``Supervision.detect`` also, right
   after the monitor update (dwell passed): a change of plant detected on two horizons
   (``_laws.change_detected``) discounts the moments the same way, with no switch.
2c. A baseline (``registry`` kinds from ``pd_gravity`` on; docs/method.md section 10) is
   phase (c) by its own compiled sample instead (``control._baselines``, its contract),
   with its gains in ``Params.base`` and its state in ``State.base``.
2d. With ``Criterion.instruments`` (the measured criterion only; not in the paper): the
   monitor's moments come from an instrumental-variable fit instead of least squares.  The
   instruments Zf are the same filters of the momentum and bias regressors (and the
   model's friction columns) evaluated at the reference (qd, q̇d), which no measurement
   noise reaches; the moments R, b, c become those of the two-stage least-squares cost
   (``_laws.iv_moments_into``), so every decision above reads them unchanged.  The
   instruments' filters start at the first sample's instruments (k = 0).
3. Parameters are named bundles, one per component (:class:`Law` and :class:`Table`
   from the controller, :class:`Supervision` from the supervisor, :class:`Criterion` from
   the criterion, gathered in :class:`Params`), built by the component objects, which own
   their defaults and invariants.  The state is a :class:`State` of arrays, modified in
   place here; the Python objects copy it first, so their ``step`` stays pure.  Scratch
   is a :class:`Work`.  The entry points (the ``*_py`` functions here, ``sim._loop.run``)
   borrow every bundle once (``_jit.borrowed``); the kernels then read the bundles'
   fields directly, at no reference-counting cost.
4. :func:`decide` returns the switch record ``(switched, source, target, vdot, v,
   score_from, score_to)`` (switched 0/1; NaN where not computed: a re-evaluation switch
   has vdot = v = NaN, and its scores are those of the model in the loop and of the
   target, J - c) and writes the torque to hold and the estimate it used
   (``Work.th_used``, before adaptation).
5. The loop (``sim._loop.run``) inlines :func:`decide` (a call per sample would pass the
   bundles' hundreds of array fields as arguments: measured 10-20 % of a UR5 run).  The
   entry points from Python call it compiled once (:func:`decide_called`), where that cost
   is small beside numba's dispatch: numba types an inlined :func:`decide` in about 55 s
   of CPU, once per caller.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .._jit import JIT, LOOP, borrowed
from ..models import _dynamics as D
from ..registry import (CRIT_MEASURED, CRIT_ORACLE, CTRL_COMPUTED_TORQUE, CTRL_HYBRID, JUDGE_CANDIDATE, SUP_ALG1)
from . import _baselines as BL
from . import _laws as L


class Law(NamedTuple):
    """The base controller's law and adaptation (eqs. 2, 5; Section II)."""

    kind: int  # registry.CONTROLLER code
    boundary: int  # registry.BOUNDARY code
    lam: np.ndarray  # n
    kd: np.ndarray  # n
    tau_max: np.ndarray  # n (inf: no Sat)
    gamma: np.ndarray  # p
    lower: np.ndarray  # p, Omega
    upper: np.ndarray  # p
    delta: np.ndarray  # p, Omega_delta = [lower - delta, upper + delta]
    adapt: bool  # hybrid: candidates adapt too
    any_gamma: bool
    fric_at: int  # theta's first friction entry (contract 1b); p: no friction in the model
    fric_viscous: bool  # n entries F_v from fric_at
    fric_coulomb: bool  # then n entries F_c
    fric_eps: float  # rad/s, the smooth sign tanh(q̇ / eps)


class Table(NamedTuple):
    """Row 0: the initial controller; rows 1..N: the candidates (eq. 5)."""

    thetas: np.ndarray  # (N+1) x p
    k: np.ndarray  # (N+1) x n
    phi: np.ndarray  # (N+1) x n


class Supervision(NamedTuple):
    algorithm: int  # registry.SUPERVISOR code
    judge: int  # registry.JUDGE code
    dwell_steps: int
    max_resets: int  # -1: no limit (Algorithm 1)
    sigma: float
    dead_zone: float
    reevaluate: bool  # Algorithm 2 with the measured criterion: hysteresis re-evaluation (contract 2)
    hysteresis: float  # h of mu_best < (1 - h) mu_current
    floor2: float  # the monitoring signal's absolute floor, a mean square torque
    gate2: float  # excitation gate: least mean square torque per unit parameter along the switch
    discount: float  # the monitor's moments are multiplied by it at a re-evaluation switch (1: kept)
    detect: bool  # change detection on two horizons (contract 2a; _laws.change_detected)
    detect_beta: float  # e^{-rho_d T} of its short memory
    detect_ratio: float  # a change when the short mean residual > (1 + ratio) long mean + floor2


class Criterion(NamedTuple):
    kind: int  # registry.CRITERION code
    bandwidth: float  # a of a/(s+a)
    alpha: float  # the filter's exact discretisation (_laws.foh_coefficients)
    g0: float
    g1: float
    beta: float  # e^{-rho T}
    order: int  # 1 or 2: the order of the monitor's filters (a/(s+a))^order
    mu: float  # regularisation
    weight: np.ndarray  # p, the oracle's distance weights
    lower: np.ndarray  # p, Omega for the measured estimate
    upper: np.ndarray  # p
    instruments: bool  # the measured criterion's fit with instruments from the reference (contract 2d)


class Params(NamedTuple):
    law: Law
    table: Table
    sup: Supervision
    crit: Criterion
    period: float
    base: BL.Base  # a baseline's own gains (control._baselines); never read by the built-ins


class State(NamedTuple):
    theta_hat: np.ndarray  # p
    counters: np.ndarray  # int64: index in the loop, sample of the last decision, resets
    tau_prev: np.ndarray  # n, the torque held over the last period
    mnp: np.ndarray  # 6 x n x p, monitor (_laws.monitor_init)
    mn: np.ndarray  # 8 x n
    rmat: np.ndarray  # p x p
    bvec: np.ndarray  # p
    cval: np.ndarray  # 4: c; w, the forgotten data's total weight (R / w is their mean); the change
                      # detector's short-memory residual sum and weight
    mnz: np.ndarray  # 6 x n x p, the instruments' filters (_laws.instrument_init; contract 2d)
    ivr: np.ndarray  # 2 x p x p: R_zz, R_zy (_laws.iv_moments_update)
    ivb: np.ndarray  # p: b_z
    base: BL.BaseState  # a baseline's own state (control._baselines); empty for the built-ins


class Work(NamedTuple):
    e: np.ndarray
    de: np.ndarray
    s: np.ndarray
    dqr: np.ndarray
    ddqr: np.ndarray
    y: np.ndarray  # n x p, Slotine-Li regressor at (q̇r, q̈r)
    y0: np.ndarray  # n, its known part
    w1: np.ndarray  # n x p, momentum regressor at q̇
    w10: np.ndarray
    w2: np.ndarray  # n x p, bias regressor
    w20: np.ndarray
    wsm: np.ndarray  # n x p, momentum regressor at S (V = S^T M S / 2)
    wsm0: np.ndarray
    tau_i: np.ndarray
    rate: np.ndarray  # p
    th_est: np.ndarray  # p
    th_used: np.ndarray  # p, the estimate the law used (before adaptation)
    wa: np.ndarray  # p x p
    wl: np.ndarray  # p x p
    wr: np.ndarray  # p
    yf: np.ndarray  # n x p
    yf0: np.ndarray  # n
    th_cand: np.ndarray  # p, a candidate as the criterion sees it (contract 2b)
    zero: np.ndarray  # n zeros (PD plus gravity's regressor at rest)
    z1: np.ndarray  # n x p, the instruments: the momentum regressor at the reference (qd, q̇d)
    z10: np.ndarray  # n, its known part (not used)
    z2: np.ndarray  # n x p, the bias regressor at the reference
    z20: np.ndarray  # n (not used)
    zf: np.ndarray  # n x p, their filtered regressor


def new_state(n: int, p: int, params: Params | None = None) -> State:
    """A fresh state; a baseline's own arrays sized by ``params.base`` (none without ``params``)."""
    base = None if params is None else params.base
    return State(np.zeros(p), np.zeros(3, np.int64), np.zeros(n), np.zeros((6, n, p)), np.zeros((8, n)),
                 np.zeros((p, p)), np.zeros(p), np.zeros(4), np.zeros((6, n, p)), np.zeros((2, p, p)), np.zeros(p),
                 BL.new_base_state(n, p, base))


def copy_state(st: State) -> State:
    return State(*(np.array(a, copy=True) for a in st[:-1]), BL.BaseState(*(np.array(a, copy=True) for a in st.base)))


def new_work(n: int, p: int) -> Work:
    v = lambda: np.zeros(n)  # noqa: E731
    m = lambda: np.zeros((n, p))  # noqa: E731
    return Work(v(), v(), v(), v(), v(), m(), v(), m(), v(), m(), v(), m(), v(), v(), np.zeros(p), np.zeros(p),
                np.zeros(p), np.zeros((p, p)), np.zeros((p, p)), np.zeros(p), m(), v(), np.zeros(p), v(), m(), v(),
                m(), v(), m())


NO_SWITCH = (0, 0, 0, np.nan, np.nan, np.nan, np.nan)


@njit(**JIT)
def needs_filters(P):
    """The measured criterion filters the momentum and bias regressors, and so do the
    identifying baselines (``_baselines.uses_filters``)."""
    return (P.law.kind == CTRL_HYBRID and P.crit.kind == CRIT_MEASURED) or BL.uses_filters(P.law.kind)


@njit(**JIT)
def needs_mass_at_s(P):
    """The hybrid controller's V needs M S at every sample."""
    return P.law.kind == CTRL_HYBRID


@njit(**JIT)
def init_state(P, X, W):
    """The state at t = 0 (after the robot filled W.w1, w10, w2, w20 at the first
    measurement when :func:`needs_filters`): theta_hat0, the initial controller, no dwell
    elapsed, a fresh monitor."""
    L.copy_into(P.table.thetas[0], X.theta_hat)
    for i in range(X.counters.shape[0]):
        X.counters[i] = 0
    L.fill(X.tau_prev, 0.0)
    if needs_filters(P):
        L.monitor_init(W.w1, W.w10, W.w2, W.w20, X.mnp, X.mn, X.rmat, X.bvec, X.cval)
    else:
        X.mnp[:, :, :] = 0.0
        X.mn[:, :] = 0.0
        X.rmat[:, :] = 0.0
        L.fill(X.bvec, 0.0)
        L.fill(X.cval, 0.0)
    if BL.is_baseline(P.law.kind):
        BL.start(P, X, W)


@njit(**JIT)
def _reset(P, X, W, target, tau):
    """Estimator resetting: theta_hat = theta_target, candidate ``target`` in the loop, its
    law (eq. 5) recomputed into ``tau``; returns the new index."""
    X.counters[2] += 1
    X.counters[0] = target
    if P.law.fric_at < X.theta_hat.shape[0] and P.crit.kind == CRIT_MEASURED and P.sup.algorithm != SUP_ALG1:
        _candidate(P, X, W, target, W.th_cand)  # the payload and the friction its data prefer (2b)
        L.copy_into(W.th_cand, X.theta_hat)
    else:  # the payload's entries; the estimate keeps its friction (2b)
        L.payload_into(P.table.thetas, target, P.law.fric_at, X.theta_hat)
    BL.smc_law(P, W, X.theta_hat, target, tau)
    return target


@njit(**JIT)
def _judged(P, X, W, idx):
    """Candidate idx's own law tau^i(theta_i) of eq. (5) into W.tau_i; with friction in the model
    theta_i is its payload with the estimate's friction (the friction in the loop; 2b)."""
    L.copy_into(X.theta_hat, W.th_cand)
    L.payload_into(P.table.thetas, idx, P.law.fric_at, W.th_cand)
    BL.smc_law(P, W, W.th_cand, idx, W.tau_i)


@njit(**JIT)
def _candidate(P, X, W, i, out):
    """Candidate i as the measured criterion sees it (contract 2b) into ``out``."""
    L.candidate_into(P.table.thetas, i, X.theta_hat, P.law.fric_at, X.rmat, X.bvec, P.crit.mu, P.crit.lower,
                     P.crit.upper, W.wa, W.wl, W.wr, out)


@njit(**JIT)
def _hysteresis(P, X, W, idx):
    """The re-evaluation's test (``_laws.hysteresis_target``) on the measured monitor, whose
    data weigh w = cval[1] in all; (target or -1, score of the model in the loop, of the target)."""
    sup = P.sup
    return L.hysteresis_target(P.table.thetas, idx, X.theta_hat, P.law.fric_at, X.rmat, X.bvec, P.crit.mu, X.cval[1],
                               sup.hysteresis, sup.floor2, sup.gate2, P.crit.lower, P.crit.upper, W.wa, W.wl, W.wr,
                               W.th_est, W.th_cand)


@njit(**JIT)
def _discount(P, X):
    """After a change of candidate by the re-evaluation: the monitor's data so far weigh less
    (with instruments, their moments too: the cost's R, b, c scale with them)."""
    if P.sup.discount < 1.0:
        L.discount_moments(X.rmat, X.bvec, X.cval, P.sup.discount)
        if P.crit.instruments:
            L.discount_iv(X.ivr, X.ivb, P.sup.discount)


@njit(**JIT)
def _monitor(P, X, W):
    """The measured monitor one sample on, with the torque of the previous period: its
    filters of the order ``crit.order``, then its moments, by least squares on the filtered
    regressor, or (contract 2d) with the instruments' filtered regressor and the two-stage
    cost (``_laws.iv_moments_into``)."""
    crit = P.crit
    a, al, g0, g1 = crit.bandwidth, crit.alpha, crit.g0, crit.g1
    row = 5 if crit.order == 2 else 0
    if crit.order == 2:
        L.monitor_filter2(W.w1, W.w10, W.w2, W.w20, X.tau_prev, a, al, g0, g1, X.mnp, X.mn, W.yf, W.yf0)
    else:
        L.monitor_filter(W.w1, W.w10, W.w2, W.w20, X.tau_prev, a, al, g0, g1, X.mnp, X.mn, W.yf, W.yf0)
    if crit.instruments:
        _iv_moments(P, X, W)
    else:
        L._moments_update(W.yf, W.yf0, X.mn, row, crit.beta, P.period, X.rmat, X.bvec, X.cval)


@njit(**JIT)
def decide(P, X, W, k, theta_true, tau):
    """Phase (c) of a control sample (contract 2); returns the switch record (contract 4)."""
    lw, tab, sup, crit = P.law, P.table, P.sup, P.crit
    th = X.theta_hat
    ctr = X.counters
    if BL.is_baseline(lw.kind):  # its own sample (control._baselines)
        return BL.sample(P, X, W, k, tau)
    if lw.kind == CTRL_COMPUTED_TORQUE:  # simulation only: theta_hat = the plant's theta
        L.copy_into(theta_true, th)
        BL.smc_law(P, W, th, 0, tau)
        L.copy_into(th, W.th_used)
        L.copy_into(tau, X.tau_prev)
        return NO_SWITCH
    rec = NO_SWITCH
    idx = ctr[0]
    decided = False  # the resetting inequality was violated at this sample
    changed = False  # a change of candidate by the re-evaluation's test
    if lw.kind == CTRL_HYBRID:
        if crit.kind == CRIT_MEASURED and crit.instruments and k == 0:
            L.instrument_init(W.z1, W.z2, X.mnz)
        if crit.kind == CRIT_MEASURED and k > 0:
            _monitor(P, X, W)
            if sup.reevaluate and sup.detect and k - ctr[1] >= sup.dwell_steps:
                if L.change_detected(W.yf, W.yf0, X.mn, 5 if crit.order == 2 else 0, th, X.rmat, X.bvec, X.cval,
                                     sup.detect_beta, sup.detect_ratio, sup.floor2):
                    _discount(P, X)
                    X.cval[2] = 0.0
                    X.cval[3] = 0.0
        BL.smc_law(P, W, th, idx, tau)
        if L.check_due(k, ctr[1], sup.dwell_steps, W.s, sup.dead_zone):
            # which law the inequality judges: the torque applied ("estimate"), or candidate
            # i's own law tau^i(theta_i) of eq. (5) ("candidate"); the initial controller
            # is always judged by its estimate
            if idx > 0 and sup.judge == JUDGE_CANDIDATE:
                _judged(P, X, W, idx)
            else:
                L.copy_into(tau, W.tau_i)
            if crit.kind == CRIT_ORACLE:
                vdot = L.lyapunov_rate(W.s, W.tau_i, W.y, W.y0, theta_true)
                v = L.lyapunov_value(W.s, W.wsm, W.wsm0, theta_true)
            else:
                L.regularized_estimate_into(X.rmat, X.bvec, crit.mu, th, crit.lower, crit.upper, W.wa, W.wl, W.wr,
                                            W.th_est)
                vdot = L.lyapunov_rate(W.s, W.tau_i, W.y, W.y0, W.th_est)
                v = L.lyapunov_value(W.s, W.wsm, W.wsm0, W.th_est)
            if L.resetting_violated(vdot, v, sup.sigma):
                decided = True
                ctr[1] = k
                sc_from = np.nan
                sc_to = np.nan
                if sup.algorithm == SUP_ALG1:
                    target = L.prerouted_target(idx, tab.thetas.shape[0] - 1, ctr[2], sup.max_resets)
                else:
                    if crit.kind == CRIT_ORACLE:
                        best, sc_to = L.best_candidate_distance(tab.thetas, theta_true, crit.weight)
                        sc_from = L.weighted_distance(th, theta_true, crit.weight)
                    else:
                        best, sc_to = L.best_candidate_quadratic(tab.thetas, X.rmat, X.bvec, th, lw.fric_at, crit.mu,
                                                                 crit.lower, crit.upper, W.wa, W.wl, W.wr,
                                                                 W.th_cand)
                        sc_from = L.quadratic_cost(th, X.rmat, X.bvec)
                    target = L.instantaneous_target(best, sc_to, sc_from)
                    if sup.reevaluate and crit.kind == CRIT_MEASURED and target >= 0 and target != idx:
                        # with the re-evaluation on, every change of candidate passes its test (2a)
                        target, sc_from, sc_to = _hysteresis(P, X, W, idx)
                        changed = target >= 0
                if target >= 0:
                    rec = (1, idx, target, vdot, v, sc_from, sc_to)
                    idx = _reset(P, X, W, target, tau)
                    if changed:
                        _discount(P, X)
        if (sup.reevaluate and not decided and crit.kind == CRIT_MEASURED and k > 0
                and k - ctr[1] >= sup.dwell_steps):
            # the re-evaluation (contract 2a): hysteresis switching on the monitoring
            # signal, gated by the excitation of the switch, with no condition on |S|
            target, sc_from, sc_to = _hysteresis(P, X, W, idx)
            if target >= 0:
                ctr[1] = k
                rec = (1, idx, target, np.nan, np.nan, sc_from, sc_to)
                idx = _reset(P, X, W, target, tau)
                _discount(P, X)
    else:
        BL.smc_law(P, W, th, 0, tau)
    L.copy_into(th, W.th_used)
    if lw.any_gamma and (lw.kind != CTRL_HYBRID or lw.adapt or idx == 0):
        L.adaptation_rate_into(W.y, W.s, lw.gamma, W.rate)
        L.projection_flow_inplace(th, W.rate, lw.lower, lw.upper, lw.delta, P.period)
    L.copy_into(tau, X.tau_prev)
    return rec


@njit(**JIT)
def sliding(P, W, q, dq, qd, dqd, ddqd):
    """Phase (a): e, ė, S, q̇r, q̈r."""
    L.sliding_into(q, dq, qd, dqd, ddqd, P.law.lam, W.e, W.de, W.s, W.dqr, W.ddqr)


@njit(**JIT)
def measure_robot(rob, rws, P, W, q, dq, mass_at_s):
    """Phase (b) for a compiled robot at the measured (q, q̇): kinematics once, then the
    regressor at (q̇r, q̈r), the filter regressors if the criterion needs them, and the
    momentum regressor at S (for V) when ``mass_at_s``.  PD plus gravity reads the
    regressor at rest, q̇ = q̇r = q̈r = 0: g(q) (``_baselines`` contract 3)."""
    D.kinematics(rob, rws, q)
    at_rest = BL.gravity_only(P.law.kind)
    v = W.zero if at_rest else dq
    D.regressor(rob, rws, v, W.zero if at_rest else W.dqr, W.zero if at_rest else W.ddqr, W.y, W.y0)
    if needs_filters(P):
        D.momentum(rob, rws, dq, W.w1, W.w10)
        D.filter_bias(rob, rws, dq, W.w2, W.w20)
    if mass_at_s:
        D.momentum(rob, rws, W.s, W.wsm, W.wsm0)
    if P.law.fric_at < W.y.shape[1]:
        model_friction(P, W, v)


@njit(**LOOP)
def model_friction(P, W, dq):
    """Contract 1b: the model's friction columns of Y and W2 at the measured q̇ (diagonal:
    joint j's F_v or F_c acts on joint j only; the other entries are never written, so 0).
    Called, not inlined (compiled once, not once per caller of :func:`measure_robot`)."""
    lw = P.law
    D.friction_columns_into(dq, lw.fric_at, lw.fric_viscous, lw.fric_coulomb, lw.fric_eps, W.y)
    if needs_filters(P):
        D.friction_columns_into(dq, lw.fric_at, lw.fric_viscous, lw.fric_coulomb, lw.fric_eps, W.w2)


@njit(**LOOP)
def _iv_moments(P, X, W):
    """Contract 2d's moments one sample on, after the monitor's own filters gave Yf, yf0 and
    the filtered torque: the instruments' filters of the same order (Zf), the instrumental
    moments, then the two-stage least-squares R, b, c.  Called, not inlined: compiled once,
    not once per caller of :func:`decide`."""
    crit = P.crit
    if crit.order == 2:
        L.regressor_filter2(W.z1, W.z2, crit.bandwidth, crit.alpha, crit.g0, crit.g1, X.mnz, W.zf)
    else:
        L.regressor_filter(W.z1, W.z2, crit.bandwidth, crit.alpha, crit.g0, crit.g1, X.mnz, W.zf)
    L.iv_moments_update(W.zf, W.yf, W.yf0, X.mn, 5 if crit.order == 2 else 0, crit.beta, P.period, X.ivr, X.ivb,
                        X.cval)
    L.iv_moments_into(X.ivr, X.ivb, crit.mu, W.wa, W.wl, X.rmat, X.bvec, X.cval)


@njit(**JIT)
def measure(rob, rws, P, W, q, dq, qd, dqd, ddqd, log_v):
    """Phases (a) and (b) for a compiled robot.  With ``log_v`` the momentum regressor at S
    is computed even when the controller does not need it (the loop logs V from it)."""
    sliding(P, W, q, dq, qd, dqd, ddqd)
    if needs_instruments(P):
        instruments(rob, rws, P, W, qd, dqd)
    measure_robot(rob, rws, P, W, q, dq, log_v or needs_mass_at_s(P))


@njit(**JIT)
def needs_instruments(P):
    """The measured criterion with instruments (contract 2d)."""
    return P.law.kind == CTRL_HYBRID and P.crit.kind == CRIT_MEASURED and P.crit.instruments


@njit(**LOOP)
def instruments(rob, rws, P, W, qd, dqd):
    """Contract 2d's instruments for a compiled robot: the momentum and bias regressors (and
    the model's friction columns) at the reference (qd, q̇d) instead of the measured state.
    Before :func:`measure_robot`, which sets the robot's kinematics at the measured q again.
    Called, not inlined."""
    D.kinematics(rob, rws, qd)
    D.momentum(rob, rws, dqd, W.z1, W.z10)
    D.filter_bias(rob, rws, dqd, W.z2, W.z20)
    lw = P.law
    if lw.fric_at < W.y.shape[1]:
        D.friction_columns_into(dqd, lw.fric_at, lw.fric_viscous, lw.fric_coulomb, lw.fric_eps, W.z2)


@njit(**JIT)
def control_sample(rob, rws, P, X, W, k, q, dq, qd, dqd, ddqd, theta_true, tau, log_v):
    """A whole control sample for a compiled robot: phases (a), (b) (:func:`measure`), (c)."""
    measure(rob, rws, P, W, q, dq, qd, dqd, ddqd, log_v)
    return decide(P, X, W, k, theta_true, tau)


@njit(**JIT)
def start(rob, rws, P, X, W, q, dq):
    """The state at t = 0 for a compiled robot, measured at (q0, q̇0)."""
    if needs_filters(P):
        D.kinematics(rob, rws, q)
        D.momentum(rob, rws, dq, W.w1, W.w10)
        D.filter_bias(rob, rws, dq, W.w2, W.w20)
        if P.law.fric_at < W.y.shape[1]:
            model_friction(P, W, dq)
    init_state(P, X, W)


# ---- entry points from Python (not inlined); each borrows its arguments once ----


@njit(**LOOP)
def decide_called(P, X, W, k, theta_true, tau):
    """:func:`decide` compiled once as a function of its own, which the Python entry points
    call instead of each inlining it (contract 5)."""
    return decide(P, X, W, k, theta_true, tau)


@njit(**LOOP)
def control_sample_py(rob, rws, P, X, W, k, q, dq, qd, dqd, ddqd, theta_true, tau):
    """:func:`control_sample` (phases (a) and (b) inlined, (c) called: contract 5)."""
    rob, rws, P, X, W = borrowed(rob), borrowed(rws), borrowed(P), borrowed(X), borrowed(W)
    measure(rob, rws, P, W, q, dq, qd, dqd, ddqd, False)
    return decide_called(P, X, W, k, theta_true, tau)


@njit(**LOOP)
def decide_py(P, X, W, k, theta_true, tau):
    """Phase (c) alone, for a Python robot that filled ``W``'s robot arrays itself."""
    P, X, W = borrowed(P), borrowed(X), borrowed(W)
    return decide_called(P, X, W, k, theta_true, tau)


@njit(**LOOP)
def start_py(rob, rws, P, X, W, q, dq):
    rob, rws, P, X, W = borrowed(rob), borrowed(rws), borrowed(P), borrowed(X), borrowed(W)
    start(rob, rws, P, X, W, q, dq)


@njit(**LOOP)
def init_state_py(P, X, W):
    P, X, W = borrowed(P), borrowed(X), borrowed(W)
    init_state(P, X, W)


@njit(**LOOP)
def sliding_py(P, W, q, dq, qd, dqd, ddqd):
    P, W = borrowed(P), borrowed(W)
    sliding(P, W, q, dq, qd, dqd, ddqd)
