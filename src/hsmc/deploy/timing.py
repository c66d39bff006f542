"""What a real-time step costs: the measurements behind the design of ``deploy._rt``'s entry
point and the paced latency of ``hsmc bench`` (docs/deploy.md, "The step's cost").

1. :func:`dispatch_costs` times, unpaced (median of ``calls`` calls after a warm-up), the
   ways Python can call the compiled control sample of one scenario: the control sample's
   own entry (``control._step.control_sample_py``) through numba's dispatcher, with the
   parameter bundles as arguments (numba fingerprints and unboxes every array of every
   bundle: some seventy); the same through the compiled overload's ``entry_point`` (no
   fingerprint, still the unboxing); ``deploy._rt.rt_step`` with its one StructRef box
   through the dispatcher; and through its entry point (``RealtimeController.step``, the
   design chosen), with and without the guard; and the guard's input checks written in
   numpy (what a pure-Python safety layer would add per step).
2. :func:`paced_latency` steps a guarded controller at a paced rate (busy-wait on
   ``time.perf_counter_ns``) through the states of the scenario's own simulation, and
   returns the step times' percentiles (p50, p99, p99.9, max, microseconds) and how often
   the pacing itself was late.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..control import _step as S
from . import _rt
from .realtime import RealtimeController
from .safety import SafetyLayer, SafetyLimits

__all__ = ["dispatch_costs", "paced_latency", "scenario_states"]


def scenario_states(scenario, duration: float | None = None):
    """The scenario (with ``duration``, events after it dropped) and its simulated run."""
    if duration is not None:
        cfg = scenario.config
        scenario = scenario.with_overrides({"simulation.duration": float(duration),
                                            "events": [e.model_dump() for e in cfg.events if e.time <= duration]})
    return scenario, scenario.run()


def _median_ns(fn, calls):
    for _ in range(min(200, calls)):
        fn()
    d = np.empty(calls, np.int64)
    ns = time.perf_counter_ns
    for i in range(calls):
        a = ns()
        fn()
        d[i] = ns() - a
    return float(np.median(d)) / 1e3


def dispatch_costs(scenario, calls: int = 20000) -> dict:
    """Contract 1: microseconds per call, by way of calling."""
    sc, traj = scenario_states(scenario, 1.0)
    q, dq = np.ascontiguousarray(traj.q[100]), np.ascontiguousarray(traj.dq[100])
    rt = RealtimeController(sc)
    c = rt.controller
    n, p = rt.n, rt.p
    P, X, W = rt._P, S.new_state(n, p, rt._P), S.new_work(n, p)
    rec, rws = rt._rec, rt._rws
    S.start_py(rec, rws, P, X, W, q, dq)
    qd, dqd, ddqd = (np.ascontiguousarray(a[100]) for a in rt._ref)
    tau, nan = np.zeros(n), np.full(p, np.nan)
    args = (rec, rws, P, X, W, 100, q, dq, qd, dqd, ddqd, nan, tau)
    S.control_sample_py(*args)
    cs_entry = S.control_sample_py.overloads[S.control_sample_py.signatures[0]].entry_point
    rt.reset(q, dq)
    box, dummy = rt._box, rt._dummy
    k = [100]

    def box_dispatcher():
        k[0] += 1
        _rt.rt_step(box, k[0] * rt.period, q, dq, dummy, False)

    def box_entry():
        k[0] += 1
        rt.step(k[0] * rt.period, q, dq)
    out = {"control_sample_py, dispatcher, bundles as arguments": _median_ns(lambda: S.control_sample_py(*args), calls),
           "control_sample_py, entry point, bundles as arguments": _median_ns(lambda: cs_entry(*args), calls),
           "rt_step, dispatcher, one box": _median_ns(box_dispatcher, calls),
           "RealtimeController.step (rt_step's entry point), no guard": _median_ns(box_entry, calls)}
    g = RealtimeController(sc)
    layer = SafetyLayer(g, SafetyLimits())
    layer.reset(q, dq)
    kg = [0]

    def guarded():
        kg[0] += 1
        layer.step(kg[0] * g.period, q, dq)
    out["SafetyLayer.step (guard compiled in)"] = _median_ns(guarded, calls)
    lim = layer.controller._lim

    def numpy_guard():  # the input checks of deploy._rt contract 3, one numpy call each
        return (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.abs(q) <= lim.range_q)
                and np.all(np.abs(dq) <= lim.range_dq) and np.all(q >= lim.q_lo) and np.all(q <= lim.q_hi)
                and np.all(np.abs(dq) <= lim.dq_max))
    out["the guard's input checks in numpy (a Python safety layer)"] = _median_ns(numpy_guard, calls)
    del c
    return out


def paced_latency(scenario, rate: float = 1000.0, duration: float = 60.0, rt_priority: int = 0) -> dict:
    """Contract 2 over ``duration`` seconds of the scenario's run, stepped at ``rate`` Hz
    (the scenario's own period sets the reference grid; its states are replayed in order);
    ``rt_priority`` > 0: under SCHED_FIFO on core 0 (``rehearsal.realtime_priority``)."""
    from .rehearsal import realtime_priority
    sc, traj = scenario_states(scenario, duration)
    rt = RealtimeController(sc)
    layer = SafetyLayer(rt, SafetyLimits())
    rt.warm()
    q, dq = np.ascontiguousarray(traj.q), np.ascontiguousarray(traj.dq)
    layer.reset(q[0], dq[0])
    N = traj.t.size
    d = np.zeros(N, np.int64)
    late = 0
    ns = time.perf_counter_ns
    period_ns = int(round(1e9 / rate))
    T = rt.period
    import gc
    gc.collect()
    gc.disable()
    policy, affinity = os.sched_getscheduler(0), os.sched_getaffinity(0)
    refused = realtime_priority(rt_priority, cpu=0)
    try:
        nxt = ns()
        for k in range(N):
            nxt += period_ns
            if ns() > nxt:
                late += 1
            while ns() < nxt:
                pass
            a = ns()
            layer.step(k * T, q[k], dq[k])
            d[k] = ns() - a
    finally:
        gc.enable()
        if rt_priority > 0 and refused is None:
            os.sched_setscheduler(0, policy, os.sched_param(0))
            os.sched_setaffinity(0, affinity)
    us = d / 1e3
    return {"samples": int(N), "p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)),
            "p99.9": float(np.percentile(us, 99.9)), "max": float(us.max()), "pacing_late": int(late),
            "tripped": int(rt.tripped), "load_average": os.getloadavg()[0], "rt_priority": rt_priority,
            "refused": refused}
