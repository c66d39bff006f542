"""Compiled control laws of the paper: the pieces of one control sample (Sections II, III).

Every equation that runs inside the closed loop is written here once, as a small numba
function that writes into caller-supplied buffers; ``control._step`` sequences them
into a control sample, which both simulation paths call.

1. Conventions: n joints, p parameters, float64; out-buffers are the last arguments and
   are fully overwritten.
2. The robot enters only through arrays that are affine in theta (``models._dynamics``):
   Y theta + y0 = M a + C v + g (the Slotine-Li regressor with a known part y0), M x =
   W theta + w0, and the filter regressors.  y0 = w0 = 0 for a robot whose every
   parameter is uncertain (the paper's arm); a URDF arm with an unknown payload has the
   rest of its dynamics in them.
3. Equation numbers refer to Islam & Liu, "Robust Tracking Using Hybrid Control System"
   (docs/method.md).
4. Not in the paper: Algorithm 2's re-evaluation by hysteresis switching on the measured
   monitoring signal (``hysteresis_target``) and the discount of the monitor's memory at
   such a switch (``discount_moments``); ``control._step.decide`` runs them only when the
   supervisor's ``reevaluate`` is on, so the paper's laws are unchanged to the bit
   without it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit import JIT, LOOP, copy_into, fill  # noqa: F401  (re-exported for control._step)
from ..registry import BOUNDARY_SAT, BOUNDARY_SIGN


@njit(**JIT)
def sliding_into(q, dq, qd, dqd, ddqd, lam, e, de, s, dqr, ddqr):
    """e = q - qd, de = dq - dqd, S = de + lam e, dqr = dqd - lam e, ddqr = ddqd - lam de."""
    for j in range(q.shape[0]):
        e[j] = q[j] - qd[j]
        de[j] = dq[j] - dqd[j]
        s[j] = de[j] + lam[j] * e[j]
        dqr[j] = dqd[j] - lam[j] * e[j]
        ddqr[j] = ddqd[j] - lam[j] * de[j]


@njit(**JIT)
def smc_law_into(y, y0, theta_hat, s, kd, k, phi, boundary, tau_max, out):
    """tau = Sat[Y theta_hat + y0 - Kd S - K sw(S/phi)], eqs. (2) and (5).

    sw is sgn (eq. 2), sat (boundary layer) or the identity (the known-theta regulator
    of Section II.A); Sat clips each joint to +-tau_max (inf: no limit).
    """
    n = s.shape[0]
    for j in range(n):
        acc = y0[j]
        for i in range(theta_hat.shape[0]):
            acc += y[j, i] * theta_hat[i]
        x = s[j] / phi[j]
        if boundary == BOUNDARY_SIGN:
            sw = 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
        elif boundary == BOUNDARY_SAT:
            sw = min(1.0, max(-1.0, x))
        else:
            sw = x
        u = acc - kd[j] * s[j] - k[j] * sw
        out[j] = min(tau_max[j], max(-tau_max[j], u))


@njit(**JIT)
def projection_flow_inplace(theta, rate, lo, hi, delta, horizon):
    """Advance theta_hat by ``horizon`` along the projected adaptive law, exactly.

    The law is d(theta_hat)/dt = Proj(theta_hat, Gamma Psi) with Psi = -Y^T S held over the
    control period (ZOH).  Per component, Khalil's smooth projection reads
    r                              inside [a, b], or when r points back inside,
    r (1 + (b - theta)/delta)      above b with r > 0,
    r (1 + (theta - a)/delta)      below a with r < 0,
    with r = gamma Psi.  With r held this ODE is piecewise linear in theta, so its flow
    has a closed form: linear motion up to the bound, then exponential approach to
    b + delta (or a - delta), which it never crosses.  Hence theta_hat stays in Omega_delta
    for any input sequence, not only in the limit of small steps.
    """
    for i in range(theta.shape[0]):
        r = rate[i]
        x = theta[i]
        t = horizon
        if r > 0.0:
            if x < hi[i]:
                t_hit = (hi[i] - x) / r
                if t <= t_hit:
                    theta[i] = x + r * t
                    continue
                x = hi[i]
                t -= t_hit
            top = hi[i] + delta[i]
            theta[i] = top - (top - x) * np.exp(-r * t / delta[i])
        elif r < 0.0:
            if x > lo[i]:
                t_hit = (lo[i] - x) / r
                if t <= t_hit:
                    theta[i] = x + r * t
                    continue
                x = lo[i]
                t -= t_hit
            bottom = lo[i] - delta[i]
            theta[i] = bottom + (x - bottom) * np.exp(r * t / delta[i])


@njit(**JIT)
def psi_into(y, s, out):
    """Psi = -Y^T S, the regressor term of the adaptive law of Section II."""
    for i in range(y.shape[1]):
        acc = 0.0
        for j in range(y.shape[0]):
            acc += y[j, i] * s[j]
        out[i] = -acc


@njit(**JIT)
def adaptation_rate_into(y, s, gamma, out):
    """Unprojected rate Gamma Psi with Psi = -Y^T S (the adaptive law of Section II)."""
    psi_into(y, s, out)
    for i in range(out.shape[0]):
        out[i] = gamma[i] * out[i]


@njit(**JIT)
def quad_form(m, s):
    """s^T m s."""
    acc = 0.0
    for i in range(s.shape[0]):
        for j in range(s.shape[0]):
            acc += s[i] * m[i, j] * s[j]
    return acc


@njit(**JIT)
def lyapunov_value(s, ws, ws0, theta):
    """V = S^T M(q; theta) S / 2 (eq. 3) from the momentum regressor at S: M S = W_S theta + w_S0."""
    acc = 0.0
    for j in range(s.shape[0]):
        ms = ws0[j]
        for i in range(theta.shape[0]):
            ms += ws[j, i] * theta[i]
        acc += s[j] * ms
    return 0.5 * acc


@njit(**JIT)
def lyapunov_rate(s, tau, y, y0, theta):
    """dV/dt of V = S^T M S / 2 (eq. 3) along the plant: S^T (tau - Y(q, dq, dqr, ddqr) theta - y0).

    Uses M dS/dt = tau - Y theta - C S and the skew-symmetry of dM/dt - 2C.
    """
    acc = 0.0
    for j in range(s.shape[0]):
        yt = y0[j]
        for i in range(theta.shape[0]):
            yt += y[j, i] * theta[i]
        acc += s[j] * (tau[j] - yt)
    return acc


@njit(**JIT)
def check_due(k, last, dwell_steps, s, dead_zone):
    """Whether the resetting inequality is checked at sample k: the dwell since the last
    decision has passed and max_j |S_j| > dead_zone.

    Inside a small neighbourhood of the sliding surface the sign of dV/dt is decided by
    terms of the size of the discretisation and the adaptation drift; checking there makes
    Algorithm 1 judged by its estimate cycle (Fig. 1 with judge="estimate", dead_zone=0:
    273 resets, ending on candidate 27; NOTES.md saw the same).
    """
    if k - last < dwell_steps:
        return False
    big = 0.0
    for j in range(s.shape[0]):
        big = max(big, abs(s[j]))
    return big > dead_zone


@njit(**JIT)
def resetting_violated(vdot, v, sigma):
    """The resetting inequality dV/dt + sigma V <= 0 is violated (checked when ``check_due``)."""
    return vdot + sigma * v > 0.0


@njit(**JIT)
def foh_coefficients(a, period):
    """Exact discretisation of x' = a (u - x) over one period for u linear between samples.

    x_k = alpha x_{k-1} + g0 u_{k-1} + g1 u_k; for a held (ZOH) input use g0 + g1 on u_{k-1}.
    """
    alpha = np.exp(-a * period)
    g1 = 1.0 - (1.0 - alpha) / (a * period)
    g0 = 1.0 - alpha - g1
    return alpha, g0, g1


@njit(**JIT)
def monitor_init(w1, w10, w2, w20, mnp, mn, rmat, bvec, cval):
    """Initial state of the measured monitor: every filter of W1 starts at W1(0), so the
    derivative filters a s / (s + a) and a^2 s / (s + a)^2 of p = W1 theta + w10 start at
    zero (the arm was at rest before t = 0, or its momentum constant).

    Layout (first-order filters, ``monitor_update``): mnp[0..3] = W1_f, W2_f, W1 and W2 of
    the previous sample (n x p each); mn[0..4] = tau_f, w10_f, w20_f, w10 and w20 of the
    previous sample (n each), the known parts of the momentum and bias (zero for a robot
    without one).  Second-order filters (``monitor_filter2``) add mnp[4..5] = W1_ff, W2_ff
    and mn[5..7] = tau_ff, w10_ff, w20_ff.  The moments R, b and cval = [c, w] start at
    zero.
    """
    regressor_filter_init(w1, w2, mnp)
    mn[:, :] = 0.0
    for k in (1, 3, 6):
        mn[k, :] = w10
    mn[4, :] = w20
    rmat[:, :] = 0.0
    bvec[:] = 0.0
    cval[0] = 0.0
    cval[1] = 0.0


@njit(**JIT)
def regressor_filter_init(w1, w2, mnp):
    """The regressor filters' part of ``monitor_init`` (mnp): W1's filters at W1(0), W2's at zero."""
    mnp[:, :, :] = 0.0
    for k in (0, 2, 4):
        mnp[k, :, :] = w1
    mnp[3, :, :] = w2


@njit(**JIT)
def monitor_update(w1, w10, w2, w20, tau_prev, a, alpha, g0, g1, beta, period, mnp, mn, rmat, bvec, cval, yf, yf0):
    """One sample of the measured monitoring signal (docs/method.md).

    Filters (a/(s+a)) of W1 and W2 (first-order hold: they are sampled continuous
    signals) and of the applied torque (zero-order hold: it is held), the filtered
    regressor Yf = a (W1 - W1_f) + W2_f and known part yf0 = a (w10 - w10_f) + w20_f, with
    tau_f = Yf theta + yf0 for the true plant, and the exponentially forgotten moments
    R = int e^{-rho(t-s)} Yf^T Yf, b = int ... Yf^T (tau_f - yf0), c = int ... |tau_f - yf0|^2
    (beta = e^{-rho T}), and their total weight w = int e^{-rho(t-s)} ds (cval = [c, w]).
    A candidate's cost is then J(theta) = theta^T R theta - 2 theta^T b + c, for any
    number of candidates in O(p^2) each.
    """
    monitor_filter(w1, w10, w2, w20, tau_prev, a, alpha, g0, g1, mnp, mn, yf, yf0)
    _moments_update(yf, yf0, mn, 0, beta, period, rmat, bvec, cval)


@njit(**JIT)
def monitor_filter(w1, w10, w2, w20, tau_prev, a, alpha, g0, g1, mnp, mn, yf, yf0):
    """``monitor_update``'s filters alone: Yf, yf0 and tau_f = mn[0] one sample on."""
    n = w1.shape[0]
    for j in range(n):
        mn[0, j] = alpha * mn[0, j] + (g0 + g1) * tau_prev[j]
        mn[1, j] = alpha * mn[1, j] + g0 * mn[3, j] + g1 * w10[j]
        mn[2, j] = alpha * mn[2, j] + g0 * mn[4, j] + g1 * w20[j]
        yf0[j] = a * (w10[j] - mn[1, j]) + mn[2, j]
        mn[3, j] = w10[j]
        mn[4, j] = w20[j]
    regressor_filter(w1, w2, a, alpha, g0, g1, mnp, yf)


@njit(**JIT)
def regressor_filter(w1, w2, a, alpha, g0, g1, mnp, yf):
    """The regressor part of ``monitor_filter``: Yf = a (W1 - W1_f) + W2_f, with the filter
    states in mnp[0..3] (``monitor_init``'s layout); the instruments' filters too
    (``instrument_init``)."""
    n, p = w1.shape
    for j in range(n):
        for i in range(p):
            mnp[0, j, i] = alpha * mnp[0, j, i] + g0 * mnp[2, j, i] + g1 * w1[j, i]
            mnp[1, j, i] = alpha * mnp[1, j, i] + g0 * mnp[3, j, i] + g1 * w2[j, i]
            yf[j, i] = a * (w1[j, i] - mnp[0, j, i]) + mnp[1, j, i]
            mnp[2, j, i] = w1[j, i]
            mnp[3, j, i] = w2[j, i]


@njit(**JIT)
def _moments_update(yf, yf0, mn, row, beta, period, rmat, bvec, cval):
    """R, b, c, w <- the forgotten moments with one more sample (``monitor_update``); the
    filtered torque is mn[row]."""
    n, p = yf.shape
    for i in range(p):
        acc = 0.0
        for j in range(n):
            acc += yf[j, i] * (mn[row, j] - yf0[j])
        bvec[i] = beta * bvec[i] + period * acc
        for l in range(p):
            acc = 0.0
            for j in range(n):
                acc += yf[j, i] * yf[j, l]
            rmat[i, l] = beta * rmat[i, l] + period * acc
    acc = 0.0
    for j in range(n):
        r = mn[row, j] - yf0[j]
        acc += r * r
    cval[0] = beta * cval[0] + period * acc
    cval[1] = beta * cval[1] + period


@njit(**JIT)
def monitor_filter2(w1, w10, w2, w20, tau_prev, a, alpha, g0, g1, mnp, mn, yf, yf0):
    """``monitor_filter`` with second-order filters (a/(s+a))^2 (docs/method.md §7): Yf, yf0
    and tau_ff = mn[5] one sample on (the moments follow from ``_moments_update`` with row 5).

    The regressor is Yf = a (W1_f - W1_ff) + W2_ff, the image of dp/dt under
    a^2 s/(s+a)^2, and the target tau_ff.  With the first-order filter the regressor holds
    a W1 itself, so white noise in the measured q̇ enters it with gain a, and with it the
    least-squares errors-in-variables bias toward theta = 0; here that noise is low-passed
    (state-variable filters of an order above the derivative's: Young, Automatica 17(1),
    1981; Garnier & Wang (eds.), Identification of Continuous-time Models from Sampled
    Data, Springer 2008).  The second stage is the same first-order-hold recursion on the
    first stage's samples.  Layout: ``monitor_init``.
    """
    n = w1.shape[0]
    for j in range(n):
        f0 = alpha * mn[0, j] + (g0 + g1) * tau_prev[j]
        f1 = alpha * mn[1, j] + g0 * mn[3, j] + g1 * w10[j]
        f2 = alpha * mn[2, j] + g0 * mn[4, j] + g1 * w20[j]
        mn[5, j] = alpha * mn[5, j] + g0 * mn[0, j] + g1 * f0
        mn[6, j] = alpha * mn[6, j] + g0 * mn[1, j] + g1 * f1
        mn[7, j] = alpha * mn[7, j] + g0 * mn[2, j] + g1 * f2
        mn[0, j] = f0
        mn[1, j] = f1
        mn[2, j] = f2
        mn[3, j] = w10[j]
        mn[4, j] = w20[j]
        yf0[j] = a * (f1 - mn[6, j]) + mn[7, j]
    regressor_filter2(w1, w2, a, alpha, g0, g1, mnp, yf)


@njit(**JIT)
def regressor_filter2(w1, w2, a, alpha, g0, g1, mnp, yf):
    """The regressor part of ``monitor_filter2`` (states in mnp[0..5]); the instruments' too."""
    n, p = w1.shape
    for j in range(n):
        for i in range(p):
            h1 = alpha * mnp[0, j, i] + g0 * mnp[2, j, i] + g1 * w1[j, i]
            h2 = alpha * mnp[1, j, i] + g0 * mnp[3, j, i] + g1 * w2[j, i]
            mnp[4, j, i] = alpha * mnp[4, j, i] + g0 * mnp[0, j, i] + g1 * h1
            mnp[5, j, i] = alpha * mnp[5, j, i] + g0 * mnp[1, j, i] + g1 * h2
            mnp[0, j, i] = h1
            mnp[1, j, i] = h2
            mnp[2, j, i] = w1[j, i]
            mnp[3, j, i] = w2[j, i]
            yf[j, i] = a * (h1 - mnp[4, j, i]) + mnp[5, j, i]


@njit(**JIT)
def spd_solve_into(a, rhs, work, out):
    """Solve a x = rhs for symmetric positive definite a by Cholesky, without allocating
    (a and rhs are left untouched; work is p x p)."""
    spd_solve_block(a, rhs, rhs.shape[0], work, out, 0)


@njit(**JIT)
def spd_solve_block(a, rhs, p, work, out, at):
    """:func:`spd_solve_into` on the leading p x p block of a and the first p entries of rhs,
    the solution into out[at:at + p]."""
    cholesky_block(a, p, 0.0, work)
    for i in range(p):  # forward: L y = rhs
        acc = rhs[i]
        for l in range(i):
            acc -= work[i, l] * out[at + l]
        out[at + i] = acc / work[i, i]
    for i in range(p - 1, -1, -1):  # backward: L^T x = y
        acc = out[at + i]
        for l in range(i + 1, p):
            acc -= work[l, i] * out[at + l]
        out[at + i] = acc / work[i, i]


@njit(**JIT)
def cholesky_block(a, p, shift, work):
    """work's lower triangle = L with L L^T = a + shift I, on a's leading p x p block (a is
    left untouched)."""
    for i in range(p):
        for j in range(i + 1):
            acc = a[i, j] + (shift if i == j else 0.0)
            for l in range(j):
                acc -= work[i, l] * work[j, l]
            if i == j:
                work[i, i] = np.sqrt(acc)
            else:
                work[i, j] = acc / work[j, j]


@njit(**JIT)
def regularized_estimate_into(rmat, bvec, mu, prior, lo, hi, work_a, work_l, work_r, out):
    """theta_est = clip((R + mu I)^-1 (b + mu prior), Omega): the plant as the data see it.

    With little excitation R is small and the estimate falls back to ``prior`` (the
    estimate in the loop), so the measured trigger does not fire on no evidence.
    work_a, work_l are p x p and work_r is p scratch buffers.
    """
    regularized_fit_into(rmat, bvec, mu, prior, work_a, work_l, work_r, out)
    for i in range(bvec.shape[0]):
        out[i] = min(hi[i], max(lo[i], out[i]))


@njit(**JIT)
def regularized_fit_into(rmat, bvec, mu, prior, work_a, work_l, work_r, out):
    """(R + mu I)^-1 (b + mu prior), unclipped: the data's own regularised least-squares fit
    (``regularized_estimate_into`` clips it to Omega; ``hysteresis_target`` takes its cost)."""
    p = bvec.shape[0]
    for i in range(p):
        for j in range(p):
            work_a[i, j] = rmat[i, j]
        work_a[i, i] += mu
        work_r[i] = bvec[i] + mu * prior[i]
    spd_solve_into(work_a, work_r, work_l, out)


@njit(**JIT)
def quadratic_cost(theta, rmat, bvec):
    """J(theta) - c = theta^T R theta - 2 theta^T b (the constant c does not rank models)."""
    acc = 0.0
    p = theta.shape[0]
    for i in range(p):
        acc -= 2.0 * theta[i] * bvec[i]
        for l in range(p):
            acc += theta[i] * rmat[i, l] * theta[l]
    return acc


@njit(**JIT)
def weighted_distance(theta, ref, weight):
    """(theta - ref)^T diag(weight) (theta - ref): the oracle's exact model distance."""
    acc = 0.0
    for i in range(theta.shape[0]):
        d = theta[i] - ref[i]
        acc += weight[i] * d * d
    return acc


@njit(**JIT)
def payload_into(thetas, i, keep, out):
    """out[:keep] = candidate i's first ``keep`` entries (its payload; ``control._step``
    contract 2b); the rest of ``out`` is left as it is."""
    for a in range(keep):
        out[a] = thetas[i, a]


@njit(**JIT)
def candidate_into(thetas, i, theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, out):
    """Candidate i as the measured criterion sees it, into ``out``: its first ``keep`` entries
    (the payload), and for the rest (the model's friction, ``control._step`` contract 2b) the
    friction the data prefer for that payload (:func:`friction_profile_into`).  keep = p: the
    candidate as it is.  work_a, work_l are p x p and work_r p scratch buffers."""
    payload_into(thetas, i, keep, out)
    if keep < bvec.shape[0]:
        friction_profile_into(theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, out)


@njit(**LOOP)
def friction_profile_into(theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, out):
    """out[keep:] = f* = clip((R_ff + mu I)^-1 (b_f + mu f̂ - R_fa a), [lo, hi]) for the payload
    a = out[:keep] and f̂ = theta_hat[keep:]: the regularised minimiser of J over the friction
    entries (the candidate's profile cost), then clipped entry by entry (when a bound is
    active that is not the box-constrained minimiser; the candidate is scored at the clipped
    vector, so the criterion's guarantees hold for what is applied).  Called, not inlined: one
    compiled copy of the Cholesky solve however many callers inline :func:`candidate_into`."""
    p = bvec.shape[0]
    nf = p - keep
    for r in range(nf):
        acc = bvec[keep + r] + mu * theta_hat[keep + r]
        for a in range(keep):
            acc -= rmat[keep + r, a] * out[a]
        work_r[r] = acc
        for c in range(nf):
            work_a[r, c] = rmat[keep + r, keep + c]
        work_a[r, r] += mu
    spd_solve_block(work_a, work_r, nf, work_l, out, keep)
    for a in range(keep, p):
        out[a] = min(hi[a], max(lo[a], out[a]))


@njit(**JIT)
def best_candidate_quadratic(thetas, rmat, bvec, theta_hat, keep, mu, lo, hi, work_a, work_l, work_r, vec):
    """argmin over candidates 1..N (rows 1.. of ``thetas``) of the monitoring cost, each as
    :func:`candidate_into` composes it (``vec``: p scratch)."""
    best = 1
    best_val = np.inf
    for i in range(1, thetas.shape[0]):
        candidate_into(thetas, i, theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, vec)
        v = quadratic_cost(vec, rmat, bvec)
        if v < best_val:
            best_val = v
            best = i
    return best, best_val


@njit(**JIT)
def best_candidate_distance(thetas, ref, weight):
    """argmin over candidates 1..N of the exact distance to the plant (oracle)."""
    best = 1
    best_val = np.inf
    for i in range(1, thetas.shape[0]):
        v = weighted_distance(thetas[i], ref, weight)
        if v < best_val:
            best_val = v
            best = i
    return best, best_val


@njit(**JIT)
def prerouted_next(index, n_candidates):
    """Algorithm 1: the next candidate in order; from the initial controller (0) to 1,
    after the last back to 1 (the paper is silent on wrap-around)."""
    return 1 if index >= n_candidates else index + 1


@njit(**JIT)
def prerouted_target(index, n_candidates, n_resets, max_resets):
    """Algorithm 1's decision on a violation: the next candidate, or -1 (stay) once
    ``max_resets`` (max_passes x N; negative: no limit) resets have been made."""
    if max_resets >= 0 and n_resets >= max_resets:
        return -1
    return prerouted_next(index, n_candidates)


@njit(**JIT)
def instantaneous_target(best, best_score, current_score):
    """Algorithm 2's decision on a violation: the best candidate if it scores better than
    the estimate in the loop (the criterion never increases at a reset), else -1 (stay)."""
    return best if best_score < current_score else -1


# ---- re-evaluation by hysteresis switching on the monitoring signal (Algorithm 2, option) ----


@njit(**JIT)
def hysteresis_target(thetas, idx, theta_hat, keep, rmat, bvec, mu, w, h, floor2, gate2, lo, hi, work_a, work_l,
                      work_r, th_ls, vec):
    """Algorithm 2's re-evaluation: hysteresis switching on the monitoring signal, gated by
    the excitation of the switch (Morse, Mayne & Goodwin, IEEE TAC 37(9), 1992; Hespanha,
    Liberzon & Morse, Automatica 39(2), 2003).  Returns (target or -1, score of the model
    in the loop, score of the best candidate), scores as J - c (``quadratic_cost``).

    With J(theta) = theta^T R theta - 2 theta^T b + c the monitor's forgotten cost and w
    the total weight of its data (``monitor_update``; R / w is their mean):

    1. current: the one of the candidate in the loop theta_idx and the adapted estimate
       theta_hat that the data prefer (they coincide right after a reset; afterwards
       adaptation must be beaten if it improved on theta_idx, and drift away from it does
       not by itself trigger a switch);
    2. excess cost E(theta) = (J(theta) - J_ref) / w, from the cost J_ref of the data's own
       least-squares fit (R + mu I)^-1 (b + mu theta_hat) (unclipped; J_ref is lowered to
       the smaller of the scores, so E >= 0): what no single model explains (noise, the
       plant before a jump) is common to every model and does not rank them.  E is the
       mean square of the filtered torque the model mispredicts beyond the best fit (N^2 m^2
       for an arm);
    3. excitation gate: d^T (R / w) d >= gate2 |d|^2, d = theta_best - theta_current: the
       torque predictions are sensitive to theta along the switch by at least sqrt(gate2)
       (RMS torque per unit parameter; the smallest eigenvalue of R / w is its worst case
       over directions);
    4. hysteresis: the monitoring signal is mu(theta) = E(theta) + floor2; switch iff
       mu_best < (1 - h) mu_current (a relative margin h and an absolute floor floor2;
       h = 0 and floor2 = 0 take any strictly better candidate).
    A switch implies J(best) < J(theta_hat): it never increases the criterion of the
    estimate in the loop (the non-increasing sequence of the proof of Theorem 2).
    Every candidate is as :func:`candidate_into` composes it (keep = p: as it is; with friction
    in the model, its payload with the friction its data prefer).  work_a, work_l are p x p,
    work_r, th_ls and vec p scratch buffers.
    """
    best, jb = best_candidate_quadratic(thetas, rmat, bvec, theta_hat, keep, mu, lo, hi, work_a, work_l, work_r, vec)
    je = quadratic_cost(theta_hat, rmat, bvec)
    candidate_into(thetas, idx, theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, vec)
    ji = quadratic_cost(vec, rmat, bvec)
    use_candidate = ji < je
    jc = ji if use_candidate else je
    if not w > 0.0:
        return -1, jc, jb
    regularized_fit_into(rmat, bvec, mu, theta_hat, work_a, work_l, work_r, th_ls)
    p = bvec.shape[0]
    jr = min(quadratic_cost(th_ls, rmat, bvec), min(jb, jc))
    # the switch's direction d = best - current: vec holds the model in the loop's candidate
    # (still), th_ls now the best candidate
    candidate_into(thetas, best, theta_hat, keep, rmat, bvec, mu, lo, hi, work_a, work_l, work_r, th_ls)
    g = 0.0
    dd = 0.0
    for i in range(p):
        di = th_ls[i] - (vec[i] if use_candidate else theta_hat[i])
        dd += di * di
        for j in range(p):
            dj = th_ls[j] - (vec[j] if use_candidate else theta_hat[j])
            g += di * rmat[i, j] * dj
    if not g >= gate2 * w * dd:
        return -1, jc, jb
    eb = (jb - jr) / w
    ec = (jc - jr) / w
    if eb + floor2 < (1.0 - h) * (ec + floor2):
        return best, jc, jb
    return -1, jc, jb


@njit(**JIT)
def change_detected(yf, yf0, mn, row, theta, rmat, bvec, cval, beta_d, ratio, floor2):
    """A change of plant, detected on the monitor's two horizons (Algorithm 2's
    re-evaluation, option ``detect_forgetting``): True iff the mean square filtered torque
    residual of ``theta`` over a short memory (beta_d = e^{-rho_d T}) exceeds
    (1 + ratio) times its mean over the monitor's own memory, plus ``floor2``.

    The short mean is kept in cval[2] (forgotten sum) and cval[3] (its weight); it counts
    once its weight reaches 1/2 (ln 2 / rho_d seconds after a start or a detection).  The
    long mean is (J(theta) - c + c) / w from the moments.  A two-window test for an abrupt
    change of the residual's level (Basseville & Nikiforov, Detection of Abrupt Changes,
    Prentice Hall, 1993, ch. 2); on a detection the caller discounts the moments, as in
    variable forgetting driven by the prediction error (Fortescue, Kershenbaum & Ydstie,
    Automatica 17(6), 1981), so that the data after the change decide, whatever the
    monitor's memory.  The filtered torque is mn[row] (``monitor_update``).
    """
    n, p = yf.shape
    res = 0.0
    for j in range(n):
        r = mn[row, j] - yf0[j]
        for i in range(p):
            r -= yf[j, i] * theta[i]
        res += r * r
    cval[2] = beta_d * cval[2] + (1.0 - beta_d) * res
    cval[3] = beta_d * cval[3] + (1.0 - beta_d)
    w = cval[1]
    if not (w > 0.0 and cval[3] >= 0.5):
        return False
    slow = (quadratic_cost(theta, rmat, bvec) + cval[0]) / w
    return cval[2] / cval[3] > (1.0 + ratio) * slow + floor2


@njit(**JIT)
def discount_moments(rmat, bvec, cval, factor):
    """R, b, c, w <- factor (R, b, c, w): the data before a detected change weigh ``factor``
    less against the data to come (their means R / w etc. are unchanged)."""
    p = bvec.shape[0]
    for i in range(p):
        bvec[i] *= factor
        for j in range(p):
            rmat[i, j] *= factor
    cval[0] *= factor
    cval[1] *= factor


# ---- the measured criterion with instruments (an instrumental-variable fit; docs/method.md) ----


@njit(**LOOP)
def instrument_init(z1, z2, mnz):
    """Initial state of the instruments' filters, ``monitor_init``'s layout for the regressor
    part: the momentum regressor's filters start at Z1(0), so the instrument's derivative
    filter starts at zero; Z2's at zero."""
    regressor_filter_init(z1, z2, mnz)


@njit(**LOOP)
def discount_iv(ivr, ivb, factor):
    """The instrumental moments R_zz, R_zy, b_z <- factor x themselves (``discount_moments``)."""
    p = ivb.shape[0]
    for i in range(p):
        ivb[i] *= factor
        for j in range(p):
            ivr[0, i, j] *= factor
            ivr[1, i, j] *= factor


@njit(**JIT)
def iv_moments_update(zf, yf, yf0, mn, row, beta, period, ivr, ivb, cval):
    """The instrumental moments with one more sample (forgetting beta = e^{-rho T}):
    R_zz = ivr[0] = int e^{-rho(t-s)} Zf^T Zf, R_zy = ivr[1] = int ... Zf^T Yf,
    b_z = ivb = int ... Zf^T (tau_f - yf0), and the data's total weight w = cval[1]; the
    filtered torque is mn[row] (``monitor_update``)."""
    n, p = yf.shape
    for i in range(p):
        acc = 0.0
        for j in range(n):
            acc += zf[j, i] * (mn[row, j] - yf0[j])
        ivb[i] = beta * ivb[i] + period * acc
        for l in range(p):
            azz = 0.0
            azy = 0.0
            for j in range(n):
                azz += zf[j, i] * zf[j, l]
                azy += zf[j, i] * yf[j, l]
            ivr[0, i, l] = beta * ivr[0, i, l] + period * azz
            ivr[1, i, l] = beta * ivr[1, i, l] + period * azy
    cval[1] = beta * cval[1] + period


@njit(**JIT)
def iv_moments_into(ivr, ivb, mu, work_a, work_l, rmat, bvec, cval):
    """The monitor's moments R, b, c of the two-stage least-squares cost
    J(theta) = |b_z - R_zy theta|^2 over (R_zz + mu I)^-1, the squared norm of the part of the
    filtered torque residual that the instruments explain (Zf's span):
    with R_zz + mu I = L L^T, U = L^-1 R_zy and u = L^-1 b_z, R = U^T U, b = U^T u and c = u^T u,
    so J(theta) = theta^T R theta - 2 theta^T b + c = |u - U theta|^2 >= 0, and its minimiser
    (R + mu' I)^-1 b tends, as mu' -> 0, to the instrumental-variable estimate R_zy^-1 b_z.
    Noise in the measured regressor Yf that is uncorrelated with the instruments does not
    bias it (Soderstrom & Stoica, System Identification, Prentice Hall, 1989, ch. 8).
    work_a (U) and work_l (L) are p x p scratch."""
    p = ivb.shape[0]
    cholesky_block(ivr[0], p, mu, work_l)
    for c in range(p + 1):  # forward substitutions: column c of U (c < p), then u (c = p)
        for i in range(p):
            acc = ivr[1, i, c] if c < p else ivb[i]
            for l in range(i):
                acc -= work_l[i, l] * (work_a[l, c] if c < p else bvec[l])
            if c < p:
                work_a[i, c] = acc / work_l[i, i]
            else:
                bvec[i] = acc / work_l[i, i]  # u, for now
    cc = 0.0
    for i in range(p):
        cc += bvec[i] * bvec[i]
    for i in range(p):
        for l in range(i + 1):
            acc = 0.0
            for j in range(p):
                acc += work_a[j, i] * work_a[j, l]
            rmat[i, l] = acc
            rmat[l, i] = acc
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += work_a[j, i] * bvec[j]
        work_l[i, 0] = acc  # b, for now (L is no longer needed)
    for i in range(p):
        bvec[i] = work_l[i, 0]
    cval[0] = cc
