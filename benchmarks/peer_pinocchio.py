"""A lean Python peer of hsmc's compiled loop: the same closed loop in plain Python and
numpy, with every rigid-body quantity from Pinocchio's C++ at every step.

It is the loop a careful engineer would write without hsmc: adaptive SMC with Khalil's
projection as the base law, Algorithm 2 (instantaneous resets, dwell, dead zone) with the
measured criterion over the candidate family, RK4 of the plant with the torque held
(zero-order hold), payload jumps.  Nothing of hsmc runs inside the loop: :func:`simulate`
reads the *settings* of an :class:`hsmc.Components` (gains, candidates, timing, events,
the reference samples) and the payload map pi(theta) = pi0 + A theta of the
:class:`~hsmc.models.serial_chain.SerialChain`, then calls only numpy and Pinocchio.

Per control sample (one RK4 step of dt = T here), the Pinocchio calls are:

* plant: ``pin.aba`` for each of the 4 RK4 stages, on a model whose last-body inertia is
  nominal + point payload (``model.inertias[last]`` rewritten when the payload changes);
* Slotine-Li regressor by polarisation of ``pin.computeJointTorqueRegressor``:
  Y(q, q̇, v, a) = Y_pin(q, 0, a) + [Y_pin(q, q̇ + v, 0) - Y_pin(q, q̇ - v, 0)] / 4
  (3 calls), then the payload columns Y_full A and the known part Y_full pi0;
* M(q) x for x = q̇ (the monitor's momentum regressor) and x = S (V = S^T M S / 2): one
  ``pin.crba`` per column of the parameter map, since M is linear in pi: on a model with
  inertias pi0 (the known part) and on one with pi0 + A[:, c] for each column c (the
  column is the difference; a model with inertias A[:, c] alone has massless bodies, on
  which Pinocchio's inertias are NaN);
* the filter bias -C^T q̇ + g per column of the map, the same way:
  ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity``.

With p = 1 (a payload mass) that is 4 + 3 + 2 + 2 + 2 = 13 Pinocchio calls per sample.
The monitor, estimate and decision are the equations of hsmc's ``control._laws``
(``monitor_update``, ``regularized_estimate_into``, ``best_candidate_quadratic``,
``projection_flow_inplace``), written out in numpy.  It need not match hsmc bit for bit
(a different Coriolis factorisation, different rounding); ``hsmc bench`` checks that the
two track alike (RMS error) and times them.

Run alone: ``python benchmarks/peer_pinocchio.py [duration]`` (UR5 payload scenario).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import pinocchio as pin

__all__ = ["simulate", "ur5_components"]


def _column_models(model, pi0, A):
    """One Pinocchio model per column of the map pi = pi0 + A theta: inertias pi0, then
    pi0 + A[:, c] (whose dynamics minus pi0's are column c's)."""
    nb = model.njoints - 1
    out = []
    for col in [pi0] + [pi0 + A[:, c] for c in range(A.shape[1])]:
        m = pin.Model(model)
        for i in range(1, nb + 1):
            m.inertias[i] = pin.Inertia.FromDynamicParameters(np.ascontiguousarray(col[10 * (i - 1):10 * i]))
        out.append((m, m.createData()))
    return out


def _project_flow(th, rate, lo, hi, delta, horizon):
    """theta_hat advanced by ``horizon`` along Khalil's projected law with the rate held
    (closed form: linear up to the bound, then exponential approach to bound + delta)."""
    for i in range(th.shape[0]):
        r = rate[i]
        x = th[i]
        t = horizon
        if r > 0.0:
            if x < hi[i]:
                t_hit = (hi[i] - x) / r
                if t <= t_hit:
                    th[i] = x + r * t
                    continue
                x = hi[i]
                t -= t_hit
            top = hi[i] + delta[i]
            th[i] = top - (top - x) * math.exp(-r * t / delta[i])
        elif r < 0.0:
            if x > lo[i]:
                t_hit = (lo[i] - x) / r
                if t <= t_hit:
                    th[i] = x + r * t
                    continue
                x = lo[i]
                t -= t_hit
            bottom = lo[i] - delta[i]
            th[i] = bottom + (x - bottom) * math.exp(r * t / delta[i])


def simulate(comp, duration: float | None = None) -> dict:
    """Run the closed loop of ``comp`` (an :class:`hsmc.Components` whose robot is a
    :class:`SerialChain` and whose controller is an ``HybridSMC`` with the
    ``Instantaneous`` supervisor and the ``MeasuredCriterion``; ``adapt`` as set) for
    ``duration`` seconds (default: the components' own).

    Returns {"t", "q", "e", "tau", "theta_hat", "candidate"} arrays (N rows) and
    "switches" [(t, source, target)].
    """
    robot, ctrl, timing = comp.robot, comp.controller, comp.timing
    base, fam, sup, crit = ctrl.base, ctrl.candidates, ctrl.supervisor, ctrl.criterion
    if type(sup).__name__ != "Instantaneous" or type(crit).__name__ != "MeasuredCriterion":
        raise ValueError("the peer implements Algorithm 2 with the measured criterion only")
    if base.boundary != "sat" or np.isfinite(base.tau_max).any():
        raise ValueError("the peer implements the sat boundary layer without torque limits")
    T, dt, m = timing.control_period, timing.dt, timing.substeps
    duration = timing.duration if duration is None else duration
    N = int(round(duration / T))
    n, p = robot.n, robot.p
    last = robot.nb  # the payload's body (SerialChain.example: the last joint)

    # ---- settings, as plain arrays ----------------------------------------------------
    lam, kd = base.lam.copy(), base.kd.copy()
    gamma, lo, hi, delta = base.gamma.copy(), base.lower.copy(), base.upper.copy(), base.delta.copy()
    thetas = np.vstack([base.theta_hat0, fam.thetas])  # row 0: the initial controller
    k_tab = np.vstack([base.k, fam.k])
    phi_tab = np.vstack([base.phi, fam.phi])
    cand = thetas[1:]
    adapt, any_gamma = bool(ctrl.adapt), bool(np.any(gamma > 0))
    dwell = max(1, int(round(sup.dwell / T)))
    sigma, dead_zone = float(sup.sigma), float(sup.dead_zone)
    a_f = float(crit.filter_bandwidth)
    alpha = math.exp(-a_f * T)
    g1 = 1.0 - (1.0 - alpha) / (a_f * T)
    g0 = 1.0 - alpha - g1
    beta = math.exp(-crit.forgetting * T)
    mu = float(crit.regularization)
    clo, chi = np.asarray(crit.lower, float), np.asarray(crit.upper, float)
    eye_p = np.eye(p)
    qd, dqd, ddqd = (np.ascontiguousarray(x) for x in comp.reference.sample(np.arange(N) * T))
    events = sorted(comp.events, key=lambda ev: ev.time)
    ev_steps = [int(math.ceil(ev.time / dt - 1e-9)) for ev in events]
    ev_thetas = [np.asarray(ev.theta, float) for ev in events]

    # ---- Pinocchio models ----------------------------------------------------------------
    pi0, A = robot.pi0, robot.A
    plant = pin.Model(robot.pinocchio_model)
    pdata = plant.createData()
    reg_data = plant.createData()  # the regressor does not depend on the inertias
    cols = _column_models(robot.pinocchio_model, pi0, A)
    pi0_last, A_last = pi0[10 * (last - 1):10 * last], A[10 * (last - 1):10 * last]

    def set_payload(theta):
        plant.inertias[last] = pin.Inertia.FromDynamicParameters(np.ascontiguousarray(pi0_last + A_last @ theta))

    def regressor(q, dq, v, a):
        yf = pin.computeJointTorqueRegressor(plant, reg_data, q, zeros, a).copy()
        yf += 0.25 * pin.computeJointTorqueRegressor(plant, reg_data, q, dq + v, zeros)
        yf -= 0.25 * pin.computeJointTorqueRegressor(plant, reg_data, q, dq - v, zeros)
        return yf @ A, yf @ pi0

    def mass_and_bias(q, dq, s, w1, w2, ws, kn):
        """Columns c of M(q) dq, M(q) S, -C^T dq + g for each column model (kn: the known part)."""
        for c, (mc, dc) in enumerate(cols):
            M = pin.crba(mc, dc, q)
            C = pin.computeCoriolisMatrix(mc, dc, q, dq)
            g = pin.computeGeneralizedGravity(mc, dc, q)
            if c == 0:
                kn[0] = M @ dq
                kn[1] = g - C.T @ dq
                kn[2] = M @ s
            else:
                w1[:, c - 1] = M @ dq - kn[0]
                w2[:, c - 1] = g - C.T @ dq - kn[1]
                ws[:, c - 1] = M @ s - kn[2]

    # ---- state and buffers -----------------------------------------------------------------
    zeros = np.zeros(n)
    q, dq = comp.q0.astype(float).copy(), comp.dq0.astype(float).copy()
    theta_now = comp.theta.astype(float).copy()
    set_payload(theta_now)
    th = thetas[0].copy()
    idx, last_dec = 0, 0
    tau_prev = np.zeros(n)
    w1, w2, wsm = np.zeros((n, p)), np.zeros((n, p)), np.zeros((n, p))
    kn = np.zeros((3, n))  # w10, w20, wsm0
    mass_and_bias(q, dq, zeros, w1, w2, wsm, kn)
    # monitor (hsmc.control._laws.monitor_init): W1_f(0) = W1(0)
    w1f, w2f, w1p, w2p = w1.copy(), np.zeros((n, p)), w1.copy(), w2.copy()
    tauf, w10f, w20f, w10p, w20p = np.zeros(n), kn[0].copy(), np.zeros(n), kn[0].copy(), kn[1].copy()
    R, b = np.zeros((p, p)), np.zeros(p)
    log_q, log_e, log_tau = np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
    log_th, log_c = np.empty((N, p)), np.zeros(N, np.int64)
    switches = []
    next_ev = 0

    def law(y, y0, theta, s, i):
        return y @ theta + y0 - kd * s - k_tab[i] * np.minimum(np.maximum(s / phi_tab[i], -1.0), 1.0)

    def estimate(R, b, th):
        """clip((R + mu I)^-1 (b + mu theta_hat), Omega) (a scalar division when p = 1)."""
        x = (b + mu * th) / (R[0] + mu) if p == 1 else np.linalg.solve(R + mu * eye_p, b + mu * th)
        return np.minimum(np.maximum(x, clo), chi)

    for k in range(N):
        step0 = k * m
        while next_ev < len(ev_steps) and ev_steps[next_ev] <= step0:
            theta_now = ev_thetas[next_ev]
            set_payload(theta_now)
            next_ev += 1
        # sliding variables
        e = q - qd[k]
        de = dq - dqd[k]
        s = de + lam * e
        dqr = dqd[k] - lam * e
        ddqr = ddqd[k] - lam * de
        # robot quantities at the measurement
        y, y0 = regressor(q, dq, dqr, ddqr)
        mass_and_bias(q, dq, s, w1, w2, wsm, kn)
        w10, w20, wsm0 = kn[0], kn[1], kn[2]
        # measured monitor (hsmc.control._laws.monitor_update)
        if k > 0:
            tauf *= alpha
            tauf += (g0 + g1) * tau_prev
            w10f = alpha * w10f + g0 * w10p + g1 * w10
            w20f = alpha * w20f + g0 * w20p + g1 * w20
            yf0 = a_f * (w10 - w10f) + w20f
            w1f = alpha * w1f + g0 * w1p + g1 * w1
            w2f = alpha * w2f + g0 * w2p + g1 * w2
            yf = a_f * (w1 - w1f) + w2f
            r = tauf - yf0
            b = beta * b + T * (yf.T @ r)
            R = beta * R + T * (yf.T @ yf)
        np.copyto(w10p, w10)
        np.copyto(w20p, w20)
        np.copyto(w1p, w1)
        np.copyto(w2p, w2)
        # the law of eq. (5) with the candidate in the loop
        tau = law(y, y0, th, s, idx)
        # Algorithm 2: dwell, dead zone, resetting inequality with the data's model
        if k - last_dec >= dwell and np.abs(s).max() > dead_zone:
            th_est = estimate(R, b, th)
            vdot = s @ (tau - y @ th_est - y0)
            v = 0.5 * (s @ (wsm @ th_est + wsm0))
            if vdot + sigma * v > 0.0:
                last_dec = k
                costs = np.einsum("ij,jl,il->i", cand, R, cand) - 2.0 * (cand @ b)
                best = int(np.argmin(costs))
                sc_from = th @ R @ th - 2.0 * th @ b
                if costs[best] < sc_from:
                    switches.append((k * T, idx, best + 1))
                    idx = best + 1
                    th = thetas[idx].copy()
                    tau = law(y, y0, th, s, idx)
        log_q[k] = q
        log_e[k] = e
        log_tau[k] = tau
        log_th[k] = th
        log_c[k] = idx
        # adaptation over the period (the rate held)
        if any_gamma and (adapt or idx == 0):
            _project_flow(th, -gamma * (y.T @ s), lo, hi, delta, T)
        tau_prev = tau
        # plant: m RK4 steps with the torque held
        for j in range(m):
            while next_ev < len(ev_steps) and ev_steps[next_ev] <= step0 + j:
                theta_now = ev_thetas[next_ev]
                set_payload(theta_now)
                next_ev += 1
            k1 = pin.aba(plant, pdata, q, dq, tau)
            v2 = dq + 0.5 * dt * k1
            k2 = pin.aba(plant, pdata, q + 0.5 * dt * dq, v2, tau)
            v3 = dq + 0.5 * dt * k2
            k3 = pin.aba(plant, pdata, q + 0.5 * dt * v2, v3, tau)
            v4 = dq + dt * k3
            k4 = pin.aba(plant, pdata, q + dt * v3, v4, tau)
            q = q + (dt / 6.0) * (dq + 2.0 * v2 + 2.0 * v3 + v4)
            dq = dq + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not (np.isfinite(q).all() and np.isfinite(dq).all()) or max(np.abs(q).max(), np.abs(dq).max()) > \
                comp.state_bound:
            raise RuntimeError(f"the peer diverged at t = {(k + 1) * T:g} s")
    return {"t": np.arange(N) * T, "q": log_q, "e": log_e, "tau": log_tau, "theta_hat": log_th, "candidate": log_c,
            "switches": switches}


def ur5_components(duration: float = 20.0):
    """The UR5 payload scenario of ``hsmc bench`` (same as ``hsmc.bench.ur5_components``)."""
    from hsmc.bench import ur5_components as build
    return build(duration)


if __name__ == "__main__":
    dur = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
    comp = ur5_components(dur)
    t0 = time.perf_counter()
    out = simulate(comp)
    el = time.perf_counter() - t0
    print(f"{dur:g} s simulated in {el:.2f} s ({el / dur * 1e3:.0f} ms per simulated second); "
          f"RMS error {np.sqrt(np.mean(out['e'] ** 2)):.4g} rad; {len(out['switches'])} resets; "
          f"final theta_hat {out['theta_hat'][-1]}")
