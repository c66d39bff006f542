"""The compiled fast path of commit 45cae70 (``src/hsmc/fastpath.py``), kept to time the
previous loop (``_kernels.run_twolink``, frozen in ``_kernels.py`` next to this file).

Changes from 45cae70, none of which touches the loop: the relative imports now name
today's public classes (``hsmc.control``, ``hsmc.models``, ``hsmc.sim``); the boundary
code comes from today's registry (same numbering as the old ``BOUNDARIES`` dict); the
divergence helpers are today's.  ``flatten`` reads the same attributes as before
(``lam``, ``kd``, ``tau_max``, ``gamma``, ``lower``, ``upper``, ``delta`` of the base law;
``thetas``, ``k_table``, ``phi_table`` of the hybrid; the supervisor's and criterion's
settings), so the old loop runs today's components unchanged.
"""

from __future__ import annotations

import numpy as np

from hsmc.control.controllers import AdaptiveSMC, ComputedTorque, HybridSMC, SwitchRecord
from hsmc.control.criteria import MeasuredCriterion, OracleCriterion
from hsmc.control.supervisors import Instantaneous, PreRouted
from hsmc.models.robot import TwoLinkPlanar
from hsmc.registry import BOUNDARY
from hsmc.sim.results import Trajectory
from hsmc.sim.simulator import DivergenceError, divergence_message, event_schedule

from . import _kernels as K

__all__ = ["unsupported_reason", "simulate_fast", "flatten"]

BOUNDARIES = {name: BOUNDARY.code(name) for name in BOUNDARY.names}
assert BOUNDARIES == {"sign": K.BOUNDARY_SIGN, "sat": K.BOUNDARY_SAT, "linear": K.BOUNDARY_LINEAR}


def unsupported_reason(comp) -> str | None:
    """None when the fast path can run these components, else why not."""
    if type(comp.robot) is not TwoLinkPlanar:
        return f"robot {type(comp.robot).__name__} has no compiled form (only TwoLinkPlanar)"
    c = comp.controller
    if type(c) in (ComputedTorque, AdaptiveSMC):
        model = c.model
    elif type(c) is HybridSMC:
        model = c.model
        if type(c.supervisor) not in (PreRouted, Instantaneous):
            return f"supervisor {type(c.supervisor).__name__} is not built in"
        if type(c.criterion) not in (OracleCriterion, MeasuredCriterion):
            return f"criterion {type(c.criterion).__name__} is not built in"
        if type(c.base) is not AdaptiveSMC:
            return "the hybrid controller's base is not the built-in AdaptiveSMC"
        if type(c.criterion) is MeasuredCriterion and not (
                np.array_equal(np.asarray(c.criterion.lower, float), c.base.lower)
                and np.array_equal(np.asarray(c.criterion.upper, float), c.base.upper)):
            return "the measured criterion's Omega differs from the controller's (the loop uses one Omega)"
    else:
        return f"controller {type(c).__name__} is not built in"
    if type(model) is not TwoLinkPlanar:
        return f"controller model {type(model).__name__} has no compiled form"
    return None


def flatten(comp, reference_samples=None) -> dict:
    """The keyword arguments of ``_kernels.run_twolink`` (without the output buffers);
    ``reference_samples`` (qd, dqd, ddqd) on the control grid, if already sampled."""
    c = comp.controller
    timing = comp.timing
    T = timing.control_period
    if reference_samples is None:
        reference_samples = comp.reference.sample(timing.grid())
    qd, dqd, ddqd = reference_samples
    ev_steps, ev_thetas = event_schedule(comp.theta, comp.events, timing)
    p = comp.robot.p
    f = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    args = dict(theta0=f(comp.theta), ev_steps=ev_steps, ev_thetas=f(ev_thetas), q0=f(comp.q0), dq0=f(comp.dq0),
                dt=float(timing.dt), substeps=timing.substeps, qd=f(qd), dqd=f(dqd), ddqd=f(ddqd),
                state_bound=float(comp.state_bound))
    # neutral settings for the pieces a controller does not have
    args.update(gamma=np.zeros(p), adapt=False, lo=np.full(p, -np.inf), hi=np.full(p, np.inf), delta=np.ones(p),
                sup=0, judge=0, dwell_steps=1, sigma=0.0, dead_zone=0.0, max_resets=-1, crit=0, a_f=1.0, alpha=0.0,
                g0=0.0, g1=0.0, beta=0.0, mu=1.0, weight=np.ones(p))
    base = c.base if isinstance(c, HybridSMC) else c
    args.update(lam=f(base.lam), kd=f(base.kd), boundary=BOUNDARIES[base.boundary], tau_max=f(base.tau_max))
    if isinstance(c, ComputedTorque):
        args.update(ctrl=K.CTRL_COMPUTED_TORQUE, thetas=f(comp.theta[None, :]), k_table=f(c.k[None, :]),
                    phi_table=f(c.phi[None, :]))
        return args
    args.update(gamma=f(base.gamma), lo=f(base.lower), hi=f(base.upper), delta=f(base.delta))
    if isinstance(c, AdaptiveSMC):
        args.update(ctrl=K.CTRL_ADAPTIVE, thetas=f(c.theta_hat0[None, :]), k_table=f(c.k[None, :]),
                    phi_table=f(c.phi[None, :]))
        return args
    sup, crit = c.supervisor, c.criterion
    args.update(ctrl=K.CTRL_HYBRID, thetas=f(c.thetas), k_table=f(c.k_table), phi_table=f(c.phi_table),
                adapt=bool(c.adapt), sup=1 if isinstance(sup, PreRouted) else 2,
                judge=K.JUDGE_CANDIDATE if sup.judge == "candidate" else K.JUDGE_ESTIMATE,
                dwell_steps=sup.dwell_steps(T), sigma=float(sup.sigma), dead_zone=float(sup.dead_zone))
    if isinstance(sup, PreRouted) and sup.max_passes is not None:
        args["max_resets"] = int(sup.max_passes) * (c.thetas.shape[0] - 1)
    if isinstance(crit, OracleCriterion):
        args.update(crit=K.CRIT_ORACLE, weight=f(crit._w(p)))
    else:
        alpha, g0, g1, beta = crit.coefficients(T)
        # one Omega in the loop: the criterion's equals the controller's (unsupported_reason)
        args.update(crit=K.CRIT_MEASURED, a_f=float(crit.filter_bandwidth), alpha=alpha, g0=g0, g1=g1, beta=beta,
                    mu=float(crit.regularization))
    return args


def simulate_fast(comp, raise_on_divergence: bool = True, reference_samples=None,
                  metrics_only: bool = False) -> Trajectory:
    """Run ``comp`` (an :class:`hsmc.Components`) on the old compiled loop.

    ``metrics_only`` logs only what :func:`hsmc.compute_metrics` reads (t, e, tau,
    theta_hat, candidate, switches); the other signals of the returned trajectory are
    empty (0 rows).
    """
    args = flatten(comp, reference_samples)
    N, n, p = comp.timing.n_samples, comp.robot.n, comp.robot.p
    M = 0 if metrics_only else N
    buf = dict(log_q=np.empty((M, n)), log_dq=np.empty((M, n)), log_e=np.empty((N, n)), log_s=np.empty((M, n)),
               log_tau=np.empty((N, n)), log_th_hat=np.empty((N, p)), log_theta=np.empty((M, p)),
               log_cand=np.zeros(N, np.int64), log_v=np.empty(M))
    args["full_log"] = not metrics_only
    if comp.noise is not None:
        nq, ndq = comp.noise.draw(N, n)
        args.update(noisy=True, noise_q=np.ascontiguousarray(nq), noise_dq=np.ascontiguousarray(ndq))
    else:
        args.update(noisy=False, noise_q=np.zeros((0, n)), noise_dq=np.zeros((0, n)))
    max_sw = N + 1
    sw = dict(sw_k=np.zeros(max_sw, np.int64), sw_from=np.zeros(max_sw, np.int64), sw_to=np.zeros(max_sw, np.int64),
              sw_vdot=np.empty(max_sw), sw_v=np.empty(max_sw), sw_sf=np.empty(max_sw), sw_st=np.empty(max_sw))
    reason = unsupported_reason(comp)
    if reason is not None:
        raise ValueError(f"the fast path cannot run this scenario: {reason}")
    done, diverged, n_sw, q_end, dq_end = K.run_twolink(**args, **buf, **sw)
    T = comp.timing.control_period
    t = np.arange(N) * T
    switches = [SwitchRecord(float(t[sw["sw_k"][i]]), int(sw["sw_from"][i]), int(sw["sw_to"][i]),
                             float(sw["sw_vdot"][i]), float(sw["sw_v"][i]), float(sw["sw_sf"][i]),
                             float(sw["sw_st"][i])) for i in range(n_sw)]
    d = slice(0, done)
    r = slice(0, 0) if metrics_only else d
    traj = Trajectory(t=t[d], q=buf["log_q"][d], dq=buf["log_dq"][d], q_des=args["qd"][r].copy(),
                      dq_des=args["dqd"][r].copy(), ddq_des=args["ddqd"][r].copy(), e=buf["log_e"][d],
                      s=buf["log_s"][d], tau=buf["log_tau"][d], theta_hat=buf["log_th_hat"][d],
                      theta=buf["log_theta"][d], candidate=buf["log_cand"][d], V=buf["log_v"][d], switches=switches,
                      status="diverged" if diverged else "ok", path="fast", period=T)
    if diverged:
        traj.message = divergence_message(t[done - 1] + T, q_end, dq_end, comp.state_bound)
        if raise_on_divergence:
            raise DivergenceError(traj.message, traj)
    return traj
