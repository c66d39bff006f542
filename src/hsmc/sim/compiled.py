"""The compiled path's driver: checks the components, hands them to ``sim._loop.run``,
wraps its output in a :class:`Trajectory`.

Contract:

1. :func:`unsupported_reason` says why a set of components cannot run compiled (None:
   it can): the plant and the controller's model must be one robot with a compiled form
   (``Robot.compiled()``), the controller a built-in one (``ComputedTorque``,
   ``AdaptiveSMC`` / ``ClassicalSMC``, ``HybridSMC``) or a baseline with its compiled
   sample (``control._baselines``), of exactly that type.
2. :func:`check_shapes` is the boundary of the compiled code: every array that enters it
   is checked against the robot's n joints and p parameters (theta, events, q0, q̇0, the
   reference and noise samples, every array of the controller's parameter bundle), with
   a ``ValueError`` naming the mismatch.  Nothing reaches compiled code unchecked.
3. :func:`simulate_fast` runs the loop; it gives the same trajectory as
   :func:`hsmc.simulate` on the same components (tests/test_equivalence.py), because
   both call the same compiled control sample (``control._step``).  For the two-link
   arm it runs the loop's specialisation with n = p = 2 compiled in (``sim._loop``,
   contract 2), the same trajectory to the bit, faster.
4. :func:`simulate_fast_segments` runs the same loop in pieces of consecutive samples
   (``sim._loop``, contract 3), one call per piece, with the memory of one piece: the
   pieces are the rows of :func:`simulate_fast`'s trajectory, bit for bit
   (tests/test_streaming.py).  :func:`simulate_fast` is the run in one piece.
"""

from __future__ import annotations

import numpy as np

from ..control.composite_adaptive import CompositeAdaptive
from ..control.concurrent_learning import ConcurrentLearning
from ..control.controllers import AdaptiveSMC, ComputedTorque, HybridSMC, SwitchRecord
from ..control.pd_gravity import PDGravity
from ..control.super_twisting import SuperTwisting
from ..control.switching_tuning import SwitchingTuning
from ..registry import FORM_TWOLINK
from . import _loop
from .nonideal import NonIdealities, extras_of
from .results import Trajectory
from .._errors import whole_count
from .simulator import (DivergenceError, check_initial_state, divergence_message, event_schedule,
                        signal_segments)

__all__ = ["unsupported_reason", "simulate_fast", "simulate_fast_segments", "check_shapes"]

BUILT_IN_CONTROLLERS = (ComputedTorque, AdaptiveSMC, HybridSMC, PDGravity, SuperTwisting, CompositeAdaptive,
                        SwitchingTuning, ConcurrentLearning)  # exact types: a subclass may change the law


def _same_record(a, b) -> bool:
    return a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def unsupported_reason(comp) -> str | None:
    """None when the compiled loop can run these components, else why not (contract 1)."""
    plant_form = comp.robot.compiled() if hasattr(comp.robot, "compiled") else None
    if plant_form is None:
        return f"the plant {type(comp.robot).__name__} has no compiled form"
    c = comp.controller
    if type(c) not in BUILT_IN_CONTROLLERS:
        why = getattr(c, "compiled_reason", None)  # the baselines say why (control._baseline, contract 3)
        return f"controller {type(c).__name__} {why}" if isinstance(why, str) else \
            f"controller {type(c).__name__} is not built in"
    model_form = c.model.compiled()
    if model_form is None:
        return f"the controller's model {type(c.model).__name__} has no compiled form"
    if c.model is not comp.robot and not _same_record(plant_form.record, model_form.record):
        return "the plant and the controller's model are different robots (the compiled loop runs one)"
    if c.model.p != comp.robot.p:
        return f"the plant has {comp.robot.p} parameters, the controller's model {c.model.p}"
    return _plant_friction_reason(comp)


def _plant_friction_reason(comp) -> str | None:
    """A plant with friction in its model (``models.friction_model``) runs compiled only with
    theta's friction entries 0: the compiled plant's friction is ``NonIdealities.friction``."""
    lay = getattr(comp.robot, "friction_layout", None)
    if lay is None:
        return None
    thetas = [np.asarray(comp.theta, float)] + [np.asarray(ev.theta, float) for ev in comp.events]
    if any(th.shape == (comp.robot.p,) and np.any(th[lay[0]:] != 0.0) for th in thetas):
        return ("the plant's theta has friction entries other than 0 (the compiled plant's friction is "
                "NonIdealities.friction; the general path simulates them)")
    return None


def _read_only(view):
    view.flags.writeable = False
    return view


def _shape(name, arr, shape):
    if np.shape(arr) != shape:
        raise ValueError(f"{name} must have shape {shape} for this robot (got {np.shape(arr)})")


def check_shapes(comp, params, qd=None, dqd=None, ddqd=None, noise_q=None, noise_dq=None, ev_thetas=None,
                 rows: int | None = None) -> None:
    """Contract 2: ValueError naming the first array whose shape disagrees with n and p.

    The reference (``qd``, ``dqd``, ``ddqd``) and the noise, when given, must have ``rows``
    rows (default: the run's samples; a segment's rows when the run is cut); the noise may
    also have 0 rows (no noise).  The controller's bundle, theta, q0 and q̇0 are always
    checked, the event thetas when given."""
    robot, ctrl = comp.robot, comp.controller
    n, p = robot.n, robot.p
    if (ctrl.model.n, ctrl.model.p) != (n, p):
        raise ValueError(f"the controller's model has n = {ctrl.model.n} joints and p = {ctrl.model.p} parameters, "
                         f"the plant n = {n} and p = {p}")
    N = comp.timing.n_samples if rows is None else rows
    checks = [("theta", comp.theta, (p,)), ("q0", comp.q0, (n,)), ("dq0", comp.dq0, (n,))]
    checks += [(name, arr, (N, n)) for name, arr in (("reference q_d", qd), ("reference dq_d", dqd),
                                                        ("reference ddq_d", ddqd)) if arr is not None]
    if ev_thetas is not None:
        checks.append(("event thetas", ev_thetas, (len(comp.events), p)))
    for name, arr, shape in checks:
        _shape(name, arr, shape)
    check_initial_state(comp.theta, comp.q0, comp.dq0, n, p)
    for name, arr in (("noise on q", noise_q), ("noise on dq", noise_dq)):
        if arr is not None and np.shape(arr)[0]:
            _shape(name, arr, (N, n))
    law, table, sup, crit = params.law, params.table, params.sup, params.crit
    for name, arr in (("lam", law.lam), ("kd", law.kd), ("tau_max", law.tau_max), ("k1", params.base.k1),
                      ("k2", params.base.k2)):
        _shape(f"controller {name}", arr, (n,))
    for name, arr in (("gamma", law.gamma), ("lower", law.lower), ("upper", law.upper), ("delta", law.delta),
                      ("criterion weight", crit.weight), ("criterion lower", crit.lower),
                      ("criterion upper", crit.upper)):
        _shape(f"controller {name}", arr, (p,))
    trows = table.thetas.shape[0] if table.thetas.ndim == 2 else -1
    _shape("candidate table thetas", table.thetas, (max(trows, 1), p))
    _shape("candidate table k", table.k, (max(trows, 1), n))
    _shape("candidate table phi", table.phi, (max(trows, 1), n))


def simulate_fast(comp, raise_on_divergence: bool = True, reference_samples=None,
                  metrics_only: bool = False) -> Trajectory:
    """Run ``comp`` (see :class:`hsmc.Components`) on the compiled loop.

    ``metrics_only`` logs only what :func:`hsmc.compute_metrics` reads (t, e, tau,
    theta_hat, candidate, switches); the other signals of the returned trajectory are
    empty (0 rows).  Batches use it when no trajectory is asked for.
    """
    N = comp.timing.n_samples
    (traj,) = simulate_fast_segments(comp, N, reference_samples, metrics_only)
    if traj.diverged and raise_on_divergence:
        raise DivergenceError(traj.message, traj)
    return traj


def simulate_fast_segments(comp, segment: int, reference_samples=None, metrics_only: bool = False):
    """The run of :func:`simulate_fast` in pieces of at most ``segment`` control samples:
    a generator of :class:`Trajectory` pieces, rows k0 .. k1 - 1 of the whole run each
    (t, the switches' times and the events on the run's grid), bit for bit the rows of
    the whole run (contract 4; ``Trajectory.concatenate`` joins them).  Each piece is
    computed when it is asked for, so a long run needs the memory of one segment: the
    loop continues from the state the last call left (``sim._loop``, contract 3), the
    reference and the noise are drawn per segment (``Reference.sample_segments``,
    ``MeasurementNoise.draw_segments``).  A piece that diverged is the last, with
    status "diverged" and the message; nothing is raised.  The whole run's arrays that
    enter the loop (the parameters, the events, q0, q̇0) are checked once (contract 2),
    each segment's signals as they come.
    """
    segment = whole_count("segment", segment)
    reason = unsupported_reason(comp)
    if reason is not None:
        raise ValueError(f"the fast path cannot run this scenario: {reason}")
    return _segments(comp, segment, reference_samples, metrics_only)


def _segments(comp, segment, reference_samples, metrics_only):
    timing = comp.timing
    T = timing.control_period
    N, n, p = timing.n_samples, comp.robot.n, comp.robot.p
    f = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    ev_steps, ev_thetas = event_schedule(comp.theta, comp.events, timing)
    params = comp.controller.params(T)
    check_shapes(comp, params, ev_thetas=ev_thetas)
    comp.robot.validate_theta(f(comp.theta))
    if reference_samples is not None:
        check_shapes(comp, params, *reference_samples, rows=N)
    no_noise = np.zeros((0, n))
    form = comp.robot.compiled()
    plant = _loop.Plant(f(comp.theta), f(comp.q0), f(comp.dq0), np.ascontiguousarray(ev_steps, np.int64),
                        f(ev_thetas).reshape(len(comp.events), p))
    from ..control import _step
    X, W, B = _step.new_state(n, p, params), _step.new_work(n, p), _loop.new_buffers(n, p)
    rec, rws = form.record, form.workspace()
    two_link = form.record[0] == FORM_TWOLINK and n == 2 and p == 2  # contract 3: the loop compiled for these sizes
    ni = getattr(comp, "nonideal", None) or NonIdealities()
    ni.check_run(N)
    st, carry = ni.bundle(n, T, timing.dt), ni.new_carry(n)
    feeds = ni.feed_segments(N, n, segment, log=not metrics_only)
    for (k0, ref, (nq, ndq)), (_, feed) in zip(signal_segments(comp.reference, comp.noise, T, N, n, segment,
                                                               reference_samples), feeds):
        qd, dqd, ddqd = (f(x) for x in ref)
        nq, ndq = (no_noise, no_noise) if nq is None else (f(nq), f(ndq))
        rows = qd.shape[0]
        check_shapes(comp, params, qd, dqd, ddqd, nq, ndq, rows=rows)
        run = _loop.Run(float(timing.dt), int(timing.substeps), float(comp.state_bound), not metrics_only,
                        comp.noise is not None, k0)
        M = 0 if metrics_only else rows
        log = _loop.Log(np.empty((M, n)), np.empty((M, n)), np.empty((rows, n)), np.empty((M, n)),
                        np.empty((rows, n)), np.empty((rows, p)), np.empty((M, p)), np.zeros(rows, np.int64),
                        np.empty(M), np.empty(n), np.empty(n))
        max_sw = rows + 1
        sw = _loop.Switches(np.zeros(max_sw, np.int64), np.zeros(max_sw, np.int64), np.zeros(max_sw, np.int64),
                            np.empty(max_sw), np.empty(max_sw), np.empty(max_sw), np.empty(max_sw))
        args = (rec, rws, params, X, W, B, plant, run, _loop.Signals(qd, dqd, ddqd, nq, ndq), log, sw, st, carry, feed)
        done = -1
        if two_link:
            done, diverged, n_sw = _loop.run(*args, True)
        if done < 0:  # any other robot (or, never in practice, a size the specialisation refused)
            done, diverged, n_sw = _loop.run(*args)
        t = np.arange(k0, k0 + rows) * T
        switches = [SwitchRecord(float(sw.k[i] * T), int(sw.source[i]), int(sw.target[i]), float(sw.vdot[i]),
                                 float(sw.v[i]), float(sw.score_from[i]), float(sw.score_to[i]))
                    for i in range(n_sw)]
        d = slice(0, done)
        r = slice(0, 0) if metrics_only else d
        # the reference samples may be shared by a batch's runs: the trajectory holds
        # read-only views of them (no copy, no fresh memory)
        q_des, dq_des, ddq_des = (_read_only(x[r]) for x in (qd, dqd, ddqd))
        traj = Trajectory(t=t[d], q=log.q[d], dq=log.dq[d], q_des=q_des, dq_des=dq_des,
                          ddq_des=ddq_des, e=log.e[d], s=log.s[d], tau=log.tau[d],
                          theta_hat=log.theta_hat[d], theta=log.theta[d], candidate=log.candidate[d], V=log.v[d],
                          switches=switches, status="diverged" if diverged else "ok", path="fast", period=T,
                          extras=extras_of(feed, d))
        if diverged:
            traj.message = divergence_message(t[done - 1] + T, log.q_end, log.dq_end, comp.state_bound)
        yield traj
        if diverged:
            return
