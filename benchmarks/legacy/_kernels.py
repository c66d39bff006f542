"""Compiled kernels: the one implementation of every law in hsmc.

Every equation of the paper that runs inside the closed loop lives here exactly once,
as a small numba function that writes into caller-supplied buffers.  Both simulation
paths call these functions:

* the readable path (``hsmc.simulator``) calls them one by one from Python objects
  (robots, controllers, criteria, supervisors), so every piece can be inspected,
  replaced or branched;
* the fast path (``run_twolink`` at the end of this module, driven by
  ``hsmc.fastpath``) calls the very same functions from one compiled loop, so the two
  paths agree to rounding (the equivalence tests check 1e-9; they agree bit for bit).

Why one file: numba's on-disk cache is keyed on the source file of each function, and
a cached caller is *not* invalidated when a callee in another file changes.  Keeping
the callees of the compiled loop in one module makes any edit invalidate them together.

Conventions: ``n`` joints, ``p`` parameters, float64 everywhere; out-buffers are the
last arguments and are fully overwritten.  Equation numbers refer to
Islam & Liu, "Robust Tracking Using Hybrid Control System" (``docs/method.md``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# nogil: batches run scenarios on threads, one per core (hsmc.batch).  error_model="numpy":
# IEEE semantics for x / 0 (inf, nan; the simulator detects them) and no per-division check.
# inline="always": the kernels are inlined into the compiled loop, which removes a call
# and the reference counting of every array argument per call (measured: ~40% of a step).
_JIT = dict(cache=True, nogil=True, error_model="numpy", inline="always")
_LOOP = dict(cache=True, nogil=True, error_model="numpy")

BOUNDARY_SIGN = 0  # K sgn(S), eq. (2)
BOUNDARY_SAT = 1  # K sat(S/phi), the boundary-layer version (Section II)
BOUNDARY_LINEAR = 2  # K S/phi, the paper's feedback-linearizing regulator (II.A)


# --------------------------------------------------------------------------------------
# Two-link planar arm in the horizontal plane, eq. (4), theta = (m1 l^2, m2 l^2).
# C is the Christoffel form (NOTES.md): C = [[-h dq2, -h (dq1 + dq2)], [h dq1, 0]],
# h = theta2 sin q2, so that dM/dt - 2C is skew-symmetric ("property 2").
# --------------------------------------------------------------------------------------


@njit(**_JIT)
def twolink_mass_into(q, theta, out):
    """M(q) of eq. (4): m11 = th1 + 2 th2 + 2 th2 cos q2, m12 = m21 = th2 (1 + cos q2), m22 = th2."""
    _twolink_mass_c(np.cos(q[1]), theta, out)


# The *_c / *_cs variants take cos q2 (and sin q2) precomputed: the compiled loop
# evaluates the trigonometry of the current q once per sample and shares it.
@njit(**_JIT)
def _twolink_mass_c(c, theta, out):
    out[0, 0] = theta[0] + 2.0 * theta[1] + 2.0 * theta[1] * c
    out[0, 1] = theta[1] * (1.0 + c)
    out[1, 0] = out[0, 1]
    out[1, 1] = theta[1]


@njit(**_JIT)
def twolink_coriolis_into(q, dq, theta, out):
    """C(q, dq), Christoffel form (not the paper's printed C, see docs/method.md)."""
    h = theta[1] * np.sin(q[1])
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


@njit(**_JIT)
def twolink_regressor_into(q, dq, v, a, out):
    """Slotine-Li regressor: Y(q, dq, v, a) theta = M(q) a + C(q, dq) v (no gravity)."""
    _twolink_regressor_cs(np.cos(q[1]), np.sin(q[1]), dq, v, a, out)


@njit(**_JIT)
def _twolink_regressor_cs(c, s, dq, v, a, out):
    out[0, 0] = a[0]
    out[0, 1] = (2.0 + 2.0 * c) * a[0] + (1.0 + c) * a[1] - s * (dq[1] * v[0] + (dq[0] + dq[1]) * v[1])
    out[1, 0] = 0.0
    out[1, 1] = (1.0 + c) * a[0] + a[1] + s * dq[0] * v[0]


@njit(**_JIT)
def twolink_filter_regressors_into(q, dq, w1, w2):
    """Regressors of the momentum and of the rest of the dynamics, for filtering.

    The dynamics are tau = d/dt(M dq) - (dM/dt) dq + C dq + g.  With p = M dq = W1 theta
    and -(dM/dt) dq + C dq + g = -C^T dq + g = W2 theta (using dM/dt = C + C^T), a
    first-order filter a/(s+a) applied to both sides gives tau_f = (a (W1 - W1_f) + W2_f)
    theta, with no joint acceleration (docs/method.md, measured criterion).
    """
    _twolink_filter_regressors_cs(np.cos(q[1]), np.sin(q[1]), dq, w1, w2)


@njit(**_JIT)
def _twolink_filter_regressors_cs(c, s, dq, w1, w2):
    w1[0, 0] = dq[0]
    w1[0, 1] = (2.0 + 2.0 * c) * dq[0] + (1.0 + c) * dq[1]
    w1[1, 0] = 0.0
    w1[1, 1] = (1.0 + c) * dq[0] + dq[1]
    w2[0, 0] = 0.0
    w2[0, 1] = 0.0
    w2[1, 0] = 0.0
    w2[1, 1] = s * dq[0] * (dq[0] + dq[1])


@njit(**_JIT)
def _twolink_accel(q1, q2, v1, v2, tau1, tau2, th1, th2):
    # Forward dynamics of eq. (4): ddq = M^-1 (tau - C dq); 2x2 solve by Cramer's rule.
    return _twolink_accel_cs(np.cos(q2), np.sin(q2), v1, v2, tau1, tau2, th1, th2)


@njit(**_JIT)
def _twolink_accel_cs(c, s, v1, v2, tau1, tau2, th1, th2):
    h = th2 * s
    m11 = th1 + 2.0 * th2 + 2.0 * th2 * c
    m12 = th2 * (1.0 + c)
    m22 = th2
    r1 = tau1 + h * v2 * (2.0 * v1 + v2)
    r2 = tau2 - h * v1 * v1
    inv = 1.0 / (m11 * m22 - m12 * m12)
    return (m22 * r1 - m12 * r2) * inv, (m11 * r2 - m12 * r1) * inv


@njit(**_JIT)
def twolink_forward_into(q, dq, tau, theta, out):
    """Forward dynamics ddq = M(q)^-1 (tau - C(q, dq) dq) of eq. (4)."""
    a1, a2 = _twolink_accel(q[0], q[1], dq[0], dq[1], tau[0], tau[1], theta[0], theta[1])
    out[0] = a1
    out[1] = a2


@njit(**_JIT)
def twolink_rk4_inplace(q, dq, tau, theta, h):
    """One classical RK4 step of length h of eq. (4) with the torque held (ZOH)."""
    _twolink_rk4_cs(q, dq, tau, theta, h, np.cos(q[1]), np.sin(q[1]))


@njit(**_JIT)
def _cos_sin_shifted(x, c, s, d):
    """(cos(x + d), sin(x + d)) from c = cos x, s = sin x by angle addition.

    An RK4 stage moves q2 by d = O(h |dq2|), tiny at a 1 ms step: then cos d and sin d come
    from their Taylor polynomials (for |d| < 0.05 the first neglected terms are below
    1e-17, under the rounding of double precision), which is several times cheaper than
    libm's cos and sin; larger steps fall back to them.
    """
    if abs(d) < 0.05:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 * (1.0 / 362880.0)))))
        return c * cd - s * sd, s * cd + c * sd
    return np.cos(x + d), np.sin(x + d)


@njit(**_JIT)
def _twolink_rk4_cs(q, dq, tau, theta, h, c, s):
    t1, t2, th1, th2 = tau[0], tau[1], theta[0], theta[1]
    x1, x2, v1, v2 = q[0], q[1], dq[0], dq[1]
    a1, a2 = _twolink_accel_cs(c, s, v1, v2, t1, t2, th1, th2)
    k1 = (v1, v2, a1, a2)
    cb, sb = _cos_sin_shifted(x2, c, s, 0.5 * h * k1[1])
    b1, b2 = _twolink_accel_cs(cb, sb, v1 + 0.5 * h * a1, v2 + 0.5 * h * a2, t1, t2, th1, th2)
    k2 = (v1 + 0.5 * h * a1, v2 + 0.5 * h * a2, b1, b2)
    cc, sc = _cos_sin_shifted(x2, c, s, 0.5 * h * k2[1])
    c1, c2 = _twolink_accel_cs(cc, sc, v1 + 0.5 * h * b1, v2 + 0.5 * h * b2, t1, t2, th1, th2)
    k3 = (v1 + 0.5 * h * b1, v2 + 0.5 * h * b2, c1, c2)
    cd, sd = _cos_sin_shifted(x2, c, s, h * k3[1])
    d1, d2 = _twolink_accel_cs(cd, sd, v1 + h * c1, v2 + h * c2, t1, t2, th1, th2)
    k4 = (v1 + h * c1, v2 + h * c2, d1, d2)
    w = h / 6.0
    q[0] = x1 + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    q[1] = x2 + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    dq[0] = v1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    dq[1] = v2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])


@njit(**_JIT)
def square_wave(t, amplitude, period):
    """r(t) = +amplitude on [0, P/2), -amplitude on [P/2, P), ... (edges robust to rounding)."""
    phase = np.floor(t * (2.0 / period) + 1e-9)
    return amplitude if np.fmod(phase, 2.0) == 0.0 else -amplitude


@njit(**_LOOP)
def prefiltered_square_into(t, amplitude, period, phi, gam, x0, wn, out):
    """The square wave through the critically damped prefilter on a uniform grid t:
    x_{k+1} = phi x_k + gam r_k (exact for r held between samples), out[k] = (q_d, q̇_d,
    q̈_d) with q̈_d = wn^2 (r - q_d) - 2 wn q̇_d (Section II.A)."""
    x0_, x1_ = x0[0], x0[1]
    for k in range(t.shape[0]):
        r = square_wave(t[k], amplitude, period)
        out[k, 0] = x0_
        out[k, 1] = x1_
        out[k, 2] = wn * wn * (r - x0_) - 2.0 * wn * x1_
        a = phi[0, 0] * x0_ + phi[0, 1] * x1_ + gam[0] * r
        b = phi[1, 0] * x0_ + phi[1, 1] * x1_ + gam[1] * r
        x0_, x1_ = a, b


# --------------------------------------------------------------------------------------
# Sliding variables and control laws (Section II, eqs. 2 and 5)
# --------------------------------------------------------------------------------------


@njit(**_JIT)
def sliding_into(q, dq, qd, dqd, ddqd, lam, e, de, s, dqr, ddqr):
    """e = q - qd, de = dq - dqd, S = de + lam e, dqr = dqd - lam e, ddqr = ddqd - lam de."""
    for j in range(q.shape[0]):
        e[j] = q[j] - qd[j]
        de[j] = dq[j] - dqd[j]
        s[j] = de[j] + lam[j] * e[j]
        dqr[j] = dqd[j] - lam[j] * e[j]
        ddqr[j] = ddqd[j] - lam[j] * de[j]


@njit(**_JIT)
def smc_law_into(y, theta_hat, s, kd, k, phi, boundary, tau_max, out):
    """tau = Sat[Y theta_hat - Kd S - K sw(S/phi)], eqs. (2) and (5).

    sw is sgn (eq. 2), sat (boundary layer) or the identity (the known-theta regulator
    of Section II.A); Sat clips each joint to +-tau_max (inf: no limit).
    """
    n = s.shape[0]
    for j in range(n):
        acc = 0.0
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


@njit(**_JIT)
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


@njit(**_JIT)
def adaptation_rate_into(y, s, gamma, out):
    """Unprojected rate Gamma Psi with Psi = -Y^T S (the adaptive law of Section II)."""
    for i in range(y.shape[1]):
        acc = 0.0
        for j in range(y.shape[0]):
            acc += y[j, i] * s[j]
        out[i] = -gamma[i] * acc


# --------------------------------------------------------------------------------------
# Lyapunov quantities (eq. 3) and resetting criteria (Section III)
# --------------------------------------------------------------------------------------


@njit(**_JIT)
def quad_form(m, s):
    """s^T m s."""
    acc = 0.0
    for i in range(s.shape[0]):
        for j in range(s.shape[0]):
            acc += s[i] * m[i, j] * s[j]
    return acc


@njit(**_JIT)
def lyapunov_rate(s, tau, y, theta):
    """dV/dt of V = S^T M S / 2 (eq. 3) along the plant: S^T (tau - Y(q, dq, dqr, ddqr) theta).

    Uses M dS/dt = tau - Y theta - C S and the skew-symmetry of dM/dt - 2C.
    """
    acc = 0.0
    for j in range(s.shape[0]):
        yt = 0.0
        for i in range(theta.shape[0]):
            yt += y[j, i] * theta[i]
        acc += s[j] * (tau[j] - yt)
    return acc


@njit(**_JIT)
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


@njit(**_JIT)
def resetting_violated(vdot, v, sigma):
    """The resetting inequality dV/dt + sigma V <= 0 is violated (checked when ``check_due``)."""
    return vdot + sigma * v > 0.0


@njit(**_JIT)
def foh_coefficients(a, period):
    """Exact discretisation of x' = a (u - x) over one period for u linear between samples.

    x_k = alpha x_{k-1} + g0 u_{k-1} + g1 u_k; for a held (ZOH) input use g0 + g1 on u_{k-1}.
    """
    alpha = np.exp(-a * period)
    g1 = 1.0 - (1.0 - alpha) / (a * period)
    g0 = 1.0 - alpha - g1
    return alpha, g0, g1


@njit(**_JIT)
def monitor_init(w1, w1f, w2f, tauf, w1p, w2p, w2, rmat, bvec, cval):
    """Initial state of the measured monitor: W1_f(0) = W1(0), so a (W1 - W1_f) filters dp/dt exactly."""
    w1f[:, :] = w1
    w2f[:, :] = 0.0
    tauf[:] = 0.0
    w1p[:, :] = w1
    w2p[:, :] = w2
    rmat[:, :] = 0.0
    bvec[:] = 0.0
    cval[0] = 0.0


@njit(**_JIT)
def monitor_update(w1, w2, tau_prev, a, alpha, g0, g1, beta, period,
                   w1f, w2f, tauf, w1p, w2p, yf, rmat, bvec, cval):
    """One sample of the measured monitoring signal (docs/method.md).

    Filters (a/(s+a)) of W1 and W2 (first-order hold: they are sampled continuous
    signals) and of the applied torque (zero-order hold: it is held), the filtered
    regressor Yf = a (W1 - W1_f) + W2_f with tau_f = Yf theta for the true plant, and the
    exponentially forgotten moments R = int e^{-rho(t-s)} Yf^T Yf, b = int ... Yf^T tau_f,
    c = int ... tau_f^T tau_f (beta = e^{-rho T}).  A candidate's cost is then
    J(theta) = theta^T R theta - 2 theta^T b + c, for any number of candidates in O(p^2) each.
    """
    n, p = w1.shape
    for j in range(n):
        tauf[j] = alpha * tauf[j] + (g0 + g1) * tau_prev[j]
        for i in range(p):
            w1f[j, i] = alpha * w1f[j, i] + g0 * w1p[j, i] + g1 * w1[j, i]
            w2f[j, i] = alpha * w2f[j, i] + g0 * w2p[j, i] + g1 * w2[j, i]
            yf[j, i] = a * (w1[j, i] - w1f[j, i]) + w2f[j, i]
            w1p[j, i] = w1[j, i]
            w2p[j, i] = w2[j, i]
    for i in range(p):
        acc = 0.0
        for j in range(n):
            acc += yf[j, i] * tauf[j]
        bvec[i] = beta * bvec[i] + period * acc
        for l in range(p):
            acc = 0.0
            for j in range(n):
                acc += yf[j, i] * yf[j, l]
            rmat[i, l] = beta * rmat[i, l] + period * acc
    acc = 0.0
    for j in range(n):
        acc += tauf[j] * tauf[j]
    cval[0] = beta * cval[0] + period * acc


@njit(**_JIT)
def spd_solve_into(a, rhs, work, out):
    """Solve a x = rhs for symmetric positive definite a by Cholesky, without allocating
    (a and rhs are left untouched; work is p x p)."""
    p = rhs.shape[0]
    for i in range(p):
        for j in range(i + 1):
            acc = a[i, j]
            for l in range(j):
                acc -= work[i, l] * work[j, l]
            if i == j:
                work[i, i] = np.sqrt(acc)
            else:
                work[i, j] = acc / work[j, j]
    for i in range(p):  # forward: L y = rhs
        acc = rhs[i]
        for l in range(i):
            acc -= work[i, l] * out[l]
        out[i] = acc / work[i, i]
    for i in range(p - 1, -1, -1):  # backward: L^T x = y
        acc = out[i]
        for l in range(i + 1, p):
            acc -= work[l, i] * out[l]
        out[i] = acc / work[i, i]


@njit(**_JIT)
def regularized_estimate_into(rmat, bvec, mu, prior, lo, hi, work_a, work_l, work_r, out):
    """theta_est = clip((R + mu I)^-1 (b + mu prior), Omega): the plant as the data see it.

    With little excitation R is small and the estimate falls back to ``prior`` (the
    estimate in the loop), so the measured trigger does not fire on no evidence.
    work_a, work_l are p x p and work_r is p scratch buffers.
    """
    p = bvec.shape[0]
    for i in range(p):
        for j in range(p):
            work_a[i, j] = rmat[i, j]
        work_a[i, i] += mu
        work_r[i] = bvec[i] + mu * prior[i]
    spd_solve_into(work_a, work_r, work_l, out)
    for i in range(p):
        out[i] = min(hi[i], max(lo[i], out[i]))


@njit(**_JIT)
def quadratic_cost(theta, rmat, bvec):
    """J(theta) - c = theta^T R theta - 2 theta^T b (the constant c does not rank models)."""
    acc = 0.0
    p = theta.shape[0]
    for i in range(p):
        acc -= 2.0 * theta[i] * bvec[i]
        for l in range(p):
            acc += theta[i] * rmat[i, l] * theta[l]
    return acc


@njit(**_JIT)
def weighted_distance(theta, ref, weight):
    """(theta - ref)^T diag(weight) (theta - ref): the oracle's exact model distance."""
    acc = 0.0
    for i in range(theta.shape[0]):
        d = theta[i] - ref[i]
        acc += weight[i] * d * d
    return acc


@njit(**_JIT)
def best_candidate_quadratic(thetas, rmat, bvec):
    """argmin over candidates 1..N (rows 1.. of ``thetas``) of the monitoring cost."""
    best = 1
    best_val = np.inf
    for i in range(1, thetas.shape[0]):
        v = quadratic_cost(thetas[i], rmat, bvec)
        if v < best_val:
            best_val = v
            best = i
    return best, best_val


@njit(**_JIT)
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


@njit(**_JIT)
def prerouted_next(index, n_candidates):
    """Algorithm 1: the next candidate in order; from the initial controller (0) to 1,
    after the last back to 1 (the paper is silent on wrap-around)."""
    return 1 if index >= n_candidates else index + 1


@njit(**_JIT)
def prerouted_target(index, n_candidates, n_resets, max_resets):
    """Algorithm 1's decision on a violation: the next candidate, or -1 (stay) once
    ``max_resets`` (max_passes x N; negative: no limit) resets have been made."""
    if max_resets >= 0 and n_resets >= max_resets:
        return -1
    return prerouted_next(index, n_candidates)


@njit(**_JIT)
def instantaneous_target(best, best_score, current_score):
    """Algorithm 2's decision on a violation: the best candidate if it scores better than
    the estimate in the loop (the criterion never increases at a reset), else -1 (stay)."""
    return best if best_score < current_score else -1


# --------------------------------------------------------------------------------------
# Metrics (hsmc.metrics): one pass over a trajectory's arrays
# --------------------------------------------------------------------------------------


@njit(**_LOOP)
def trajectory_sums(e, tau, cand, i_after, win, e2_w, abs_w, peak_w):
    """Sums behind hsmc.metrics in one pass.

    Returns (sum e^2 per joint, sum |e| per joint, max |e| over rows >= i_after,
    sum tau^T tau, sum |tau_{k+1} - tau_k| per joint, max |tau| per joint, number of
    candidate changes); fills, per window w = rows [win[w, 0], win[w, 1]), e2_w[w] and
    abs_w[w] (per joint) and peak_w[w].
    """
    n_rows, n = e.shape
    e2 = np.zeros(n)
    ab = np.zeros(n)
    dtau = np.zeros(n)
    peak_tau = np.zeros(n)
    peak_after = -np.inf
    effort = 0.0
    switches = 0
    for k in range(n_rows):
        for j in range(n):
            x = e[k, j]
            e2[j] += x * x
            a = abs(x)
            ab[j] += a
            if k >= i_after and a > peak_after:
                peak_after = a
            u = tau[k, j]
            effort += u * u
            if abs(u) > peak_tau[j]:
                peak_tau[j] = abs(u)
            if k > 0:
                dtau[j] += abs(u - tau[k - 1, j])
        if k > 0 and cand[k] != cand[k - 1]:
            switches += 1
    for w in range(win.shape[0]):
        peak_w[w] = -np.inf
        for j in range(n):
            e2_w[w, j] = 0.0
            abs_w[w, j] = 0.0
        for k in range(win[w, 0], win[w, 1]):
            for j in range(n):
                x = e[k, j]
                e2_w[w, j] += x * x
                abs_w[w, j] += abs(x)
                if abs(x) > peak_w[w]:
                    peak_w[w] = abs(x)
    return e2, ab, peak_after, effort, dtau, peak_tau, switches


# --------------------------------------------------------------------------------------
# The fast path: the whole closed loop of hsmc.simulator for the built-in pieces, in one
# compiled function.  It calls the kernels above in the same order as the readable path
# (controllers.HybridSMC.step, AdaptiveSMC.step, ComputedTorque.step, simulator.simulate).
# --------------------------------------------------------------------------------------

CTRL_COMPUTED_TORQUE = 0
CTRL_ADAPTIVE = 1
CTRL_HYBRID = 2
CRIT_ORACLE = 0
CRIT_MEASURED = 1
JUDGE_ESTIMATE = 0
JUDGE_CANDIDATE = 1


@njit(**_JIT)
def _lyapunov_pair(crit, c2, s, tau_i, y, theta_hat, theta_now, rmat, bvec, mu, lo, hi, weight_a,
                   weight_l, weight_r, th_est, mwork):
    # criteria.OracleCriterion.lyapunov / MeasuredCriterion.lyapunov (c2 = cos q2)
    if crit == CRIT_ORACLE:
        _twolink_mass_c(c2, theta_now, mwork)
        return lyapunov_rate(s, tau_i, y, theta_now), 0.5 * quad_form(mwork, s)
    regularized_estimate_into(rmat, bvec, mu, theta_hat, lo, hi, weight_a, weight_l, weight_r, th_est)
    _twolink_mass_c(c2, th_est, mwork)
    return lyapunov_rate(s, tau_i, y, th_est), 0.5 * quad_form(mwork, s)


@njit(**_LOOP)
def run_twolink(theta0, ev_steps, ev_thetas, q0, dq0, dt, substeps, qd, dqd, ddqd,
                ctrl, lam, kd, boundary, tau_max, thetas, k_table, phi_table,
                gamma, adapt, lo, hi, delta,
                sup, judge, dwell_steps, sigma, dead_zone, max_resets,
                crit, a_f, alpha, g0, g1, beta, mu, weight, state_bound, full_log, noisy, noise_q, noise_dq,
                log_q, log_dq, log_e, log_s, log_tau, log_th_hat, log_theta, log_cand, log_v,
                sw_k, sw_from, sw_to, sw_vdot, sw_v, sw_sf, sw_st):
    """Simulate the two-link closed loop; returns (samples done, diverged flag, resets,
    final q, final dq).  With ``full_log`` False only e, tau, theta_hat and the candidate
    are logged (what the metrics need; the other log buffers may be empty).  With
    ``noisy`` the controller sees q + noise_q[k], dq + noise_dq[k] (simulator.simulate);
    the logged q, dq and e = q - q_d are the plant's true ones."""
    n_samples = qd.shape[0]
    period = dt * substeps
    n, p = 2, theta0.shape[0]
    q = q0.copy()
    dq = dq0.copy()
    theta_now = theta0.copy()
    theta_hat = thetas[0].copy()
    e = np.empty(n); de = np.empty(n); s = np.empty(n); dqr = np.empty(n); ddqr = np.empty(n)
    y = np.empty((n, p)); tau = np.empty(n); tau_i = np.empty(n); tau_prev = np.zeros(n)
    rate = np.empty(p); mwork = np.empty((n, n)); th_est = np.empty(p)
    wa = np.empty((p, p)); wl = np.empty((p, p)); wr = np.empty(p)
    w1 = np.empty((n, p)); w2 = np.empty((n, p)); yf = np.empty((n, p))
    w1f = np.empty((n, p)); w2f = np.empty((n, p)); tauf = np.empty(n)
    w1p = np.empty((n, p)); w2p = np.empty((n, p))
    rmat = np.zeros((p, p)); bvec = np.zeros(p); cval = np.zeros(1)
    q_meas = np.empty(n); dq_meas = np.empty(n)
    any_gamma = False
    for i in range(p):
        if gamma[i] > 0.0:
            any_gamma = True
    if ctrl == CTRL_HYBRID and crit == CRIT_MEASURED:
        if noisy:
            for j in range(n):
                q_meas[j] = q[j] + noise_q[0, j]
                dq_meas[j] = dq[j] + noise_dq[0, j]
            twolink_filter_regressors_into(q_meas, dq_meas, w1, w2)
        else:
            twolink_filter_regressors_into(q, dq, w1, w2)
        monitor_init(w1, w1f, w2f, tauf, w1p, w2p, w2, rmat, bvec, cval)
    index = 0
    last = 0
    n_sw = 0
    next_ev = 0
    n_ev = ev_steps.shape[0]
    for k in range(n_samples):
        step0 = k * substeps
        while next_ev < n_ev and ev_steps[next_ev] <= step0:
            theta_now[:] = ev_thetas[next_ev]
            next_ev += 1
        for j in range(n):  # what the controller measures (copied, not aliased: aliasing slows the loop 4x)
            q_meas[j] = q[j] + noise_q[k, j] if noisy else q[j]
            dq_meas[j] = dq[j] + noise_dq[k, j] if noisy else dq[j]
        c2 = np.cos(q_meas[1])  # the trigonometry of this sample, shared by every kernel below
        s2 = np.sin(q_meas[1])
        if noisy:  # the plant's own, for RK4 and V
            c2p = np.cos(q[1])
            s2p = np.sin(q[1])
        else:
            c2p = c2
            s2p = s2
        sliding_into(q_meas, dq_meas, qd[k], dqd[k], ddqd[k], lam, e, de, s, dqr, ddqr)
        _twolink_regressor_cs(c2, s2, dq_meas, dqr, ddqr, y)
        if ctrl == CTRL_COMPUTED_TORQUE:
            theta_hat[:] = theta_now
            smc_law_into(y, theta_hat, s, kd, k_table[0], phi_table[0], boundary, tau_max, tau)
        elif ctrl == CTRL_ADAPTIVE:
            smc_law_into(y, theta_hat, s, kd, k_table[0], phi_table[0], boundary, tau_max, tau)
        else:
            if crit == CRIT_MEASURED and k > 0:
                _twolink_filter_regressors_cs(c2, s2, dq_meas, w1, w2)
                monitor_update(w1, w2, tau_prev, a_f, alpha, g0, g1, beta, period,
                               w1f, w2f, tauf, w1p, w2p, yf, rmat, bvec, cval)
            smc_law_into(y, theta_hat, s, kd, k_table[index], phi_table[index], boundary, tau_max, tau)
            if check_due(k, last, dwell_steps, s, dead_zone):
                if index > 0 and judge == JUDGE_CANDIDATE:
                    smc_law_into(y, thetas[index], s, kd, k_table[index], phi_table[index], boundary, tau_max, tau_i)
                else:
                    tau_i[:] = tau
                vdot, v = _lyapunov_pair(crit, c2, s, tau_i, y, theta_hat, theta_now, rmat, bvec, mu, lo, hi,
                                         wa, wl, wr, th_est, mwork)
                if resetting_violated(vdot, v, sigma):
                    last = k
                    target = -1
                    sc_from = np.nan
                    sc_to = np.nan
                    if sup == 1:
                        target = prerouted_target(index, thetas.shape[0] - 1, n_sw, max_resets)
                    else:
                        if crit == CRIT_ORACLE:
                            best, sc_to = best_candidate_distance(thetas, theta_now, weight)
                            sc_from = weighted_distance(theta_hat, theta_now, weight)
                        else:
                            best, sc_to = best_candidate_quadratic(thetas, rmat, bvec)
                            sc_from = quadratic_cost(theta_hat, rmat, bvec)
                        target = instantaneous_target(best, sc_to, sc_from)
                    if target >= 0:
                        sw_k[n_sw] = k
                        sw_from[n_sw] = index
                        sw_to[n_sw] = target
                        sw_vdot[n_sw] = vdot
                        sw_v[n_sw] = v
                        sw_sf[n_sw] = sc_from
                        sw_st[n_sw] = sc_to
                        n_sw += 1
                        index = target
                        theta_hat[:] = thetas[target]
                        smc_law_into(y, theta_hat, s, kd, k_table[index], phi_table[index], boundary, tau_max, tau)
        # log sample k (simulator._record)
        for j in range(n):  # element loops: row-slice assignment costs ~4x more here
            log_e[k, j] = q[j] - qd[k, j] if noisy else e[j]  # the true tracking error
            log_tau[k, j] = tau[j]
        for i in range(p):
            log_th_hat[k, i] = theta_hat[i]
        log_cand[k] = index
        if full_log:
            for j in range(n):
                log_q[k, j] = q[j]
                log_dq[k, j] = dq[j]
                log_s[k, j] = s[j]
            for i in range(p):
                log_theta[k, i] = theta_now[i]
            _twolink_mass_c(c2p, theta_now, mwork)
            log_v[k] = 0.5 * quad_form(mwork, s)
        # adapt over [t_k, t_k + T) (AdaptiveSMC.adapt; HybridSMC adapts when adapt or index 0)
        if ctrl != CTRL_COMPUTED_TORQUE and any_gamma and (ctrl == CTRL_ADAPTIVE or adapt or index == 0):
            adaptation_rate_into(y, s, gamma, rate)
            projection_flow_inplace(theta_hat, rate, lo, hi, delta, period)
        tau_prev[:] = tau
        for j in range(substeps):
            while next_ev < n_ev and ev_steps[next_ev] <= step0 + j:
                theta_now[:] = ev_thetas[next_ev]
                next_ev += 1
            if j == 0:  # q is still the sample's q
                _twolink_rk4_cs(q, dq, tau, theta_now, dt, c2p, s2p)
            else:
                twolink_rk4_inplace(q, dq, tau, theta_now, dt)
        bad = False
        for j in range(n):
            if not (np.isfinite(q[j]) and np.isfinite(dq[j])) or abs(q[j]) > state_bound or abs(dq[j]) > state_bound:
                bad = True
        if bad:
            return k + 1, True, n_sw, q, dq
    return n_samples, False, n_sw, q, dq
