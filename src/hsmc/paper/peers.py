"""Peer implementations: the adaptive-SMC closed loop as a control engineer would write
it today with scipy's ``solve_ivp`` or python-control's ``nlsys``.

They serve two purposes: the benchmark baselines of ``hsmc bench`` (our compiled path
vs these, over the same 40 s with output every 1 ms) and an independent cross-check
(tests/test_peers.py: the continuous-time loop and our sampled-data loop agree to the
order of the control period).  The law is written out here in plain numpy on purpose,
independently of ``hsmc._kernels``: it is the comparison, not our implementation.

Continuous time: states x = (q, q̇, θ̂, q_d, q̇_d); the controller acts without sampling,
τ = Y(q, q̇, q̇r, q̈r) θ̂ − Kd S − K sat(S/φ), θ̂̇ = Proj(θ̂, −Γ YᵀS) (Khalil), the
prefilter q̈_d = ωn² (r − q_d) − 2 ωn q̇_d with the square wave r(t).
"""

from __future__ import annotations

import numpy as np

__all__ = ["asmc_rhs_factory", "solve_ivp_asmc", "python_control_asmc"]


def asmc_rhs_factory(scenario):
    """The right-hand side f(t, x) of the continuous adaptive-SMC loop of a scenario
    (two-link plant, square-wave reference, adaptive_smc controller)."""
    cfg = scenario.config
    c, ref = cfg.controller, cfg.reference
    if c.kind != "adaptive_smc" or ref.kind != "square_prefilter":
        raise ValueError("the peers implement the adaptive-SMC loop on the square-wave reference only")
    v = lambda x, size: np.broadcast_to(np.asarray(x, float), (size,)).copy()  # noqa: E731
    lam, kd, k, phi = (v(getattr(c, name), 2) for name in ("lam", "kd", "k", "phi"))
    gamma, lo, hi, delta = (v(getattr(c, name), 2) for name in ("gamma", "lower", "upper", "delta"))
    events = sorted((ev.time, np.asarray(ev.theta, float)) for ev in cfg.events)
    theta0 = np.asarray(cfg.plant.theta, float)
    wn, amp, half = ref.wn, ref.amplitude, ref.period / 2.0

    def theta_at(t):
        th = theta0
        for te, tv in events:
            if t >= te:
                th = tv
        return th

    def rhs(t, x):
        q, dq, th_hat, qd, dqd = x[0:2], x[2:4], x[4:6], x[6:8], x[8:10]
        r = amp if int(np.floor(t / half + 1e-9)) % 2 == 0 else -amp
        ddqd = wn * wn * (r - qd) - 2 * wn * dqd
        e, de = q - qd, dq - dqd
        s = de + lam * e
        dqr, ddqr = dqd - lam * e, ddqd - lam * de
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        y = np.array([[ddqr[0], (2 + 2 * c2) * ddqr[0] + (1 + c2) * ddqr[1] - s2 * (dq[1] * dqr[0] + (dq[0] + dq[1]) * dqr[1])],
                      [0.0, (1 + c2) * ddqr[0] + ddqr[1] + s2 * dq[0] * dqr[0]]])
        tau = y @ th_hat - kd * s - k * np.clip(s / phi, -1, 1)
        rate = -gamma * (y.T @ s)
        scale = np.ones(2)
        up, down = (th_hat > hi) & (rate > 0), (th_hat < lo) & (rate < 0)
        scale[up] = 1 + (hi[up] - th_hat[up]) / delta[up]
        scale[down] = 1 + (th_hat[down] - lo[down]) / delta[down]
        th = theta_at(t)
        m = np.array([[th[0] + 2 * th[1] + 2 * th[1] * c2, th[1] * (1 + c2)], [th[1] * (1 + c2), th[1]]])
        h = th[1] * s2
        cdq = np.array([-h * dq[1] * (2 * dq[0] + dq[1]), h * dq[0] ** 2])
        ddq = np.linalg.solve(m, tau - cdq)
        return np.concatenate([dq, ddq, scale * rate, dqd, ddqd])

    x0 = np.concatenate([cfg.plant.q0, cfg.plant.dq0, v(c.theta_hat0, 2), [ref.initial] * 2, [0.0, 0.0]])
    return rhs, x0


def solve_ivp_asmc(scenario, rtol=1e-6, atol=1e-8):
    """(t, x) of the loop by scipy.integrate.solve_ivp (RK45), output every control period."""
    from scipy.integrate import solve_ivp
    rhs, x0 = asmc_rhs_factory(scenario)
    sim = scenario.config.simulation
    t_eval = np.arange(int(round(sim.duration / sim.control_period))) * sim.control_period
    sol = solve_ivp(rhs, (0.0, sim.duration), x0, t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return sol.t, sol.y.T


def python_control_asmc(scenario, rtol=1e-6, atol=1e-8):
    """(t, x) of the loop as a python-control ``nlsys`` simulated by ``input_output_response``."""
    import control as ct
    rhs, x0 = asmc_rhs_factory(scenario)
    sim = scenario.config.simulation
    t_eval = np.arange(int(round(sim.duration / sim.control_period))) * sim.control_period
    sys = ct.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=x0.size, outputs=x0.size,
                   name="asmc_loop")
    resp = ct.input_output_response(sys, t_eval, 0.0, x0, solve_ivp_kwargs=dict(rtol=rtol, atol=atol))
    return resp.time, np.asarray(resp.states).T
