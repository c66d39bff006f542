"""Fig. 3 (Algorithm 2, measured criterion, 40 s at 1 kHz): today's compiled loop against
the frozen legacy loop, timed closely.  ``python benchmarks/fig3_loop_ratio.py [N]``.

``hsmc bench`` times the two drivers (``simulate_fast`` of each), median of 15 in turns.
This script separates what they spend:

* ``bare ...``: the compiled loop alone, called on buffers allocated once (no Python,
  no allocation, no page faults): today's loop in its two specialisations (``run(...)``,
  sizes read from the arrays at run time; ``run(..., True)``, the two-link arm with n = p = 2
  as compile-time constants, which ``simulate_fast`` uses for the paper's arm,
  ``sim/_loop.py`` contract 2) and the legacy ``run_twolink``;
* ``driver ...``: ``simulate_fast`` of each, as ``hsmc bench`` calls them (reference
  pre-sampled; fresh log buffers, the trajectory assembled).

Every function is called a few times first (compilation, caches), then all of them in
turns, N rounds, the order reversed every other round, so a change of machine speed hits
all of them.  Reported: min and median per call and per control sample, and the ratios to
the legacy loop as the median of the per-round ratios with their 10th and 90th
percentiles.  It first checks that all of them give the legacy loop's trajectory to the bit.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from legacy import _kernels as K  # noqa: E402  (benchmarks/ on sys.path, the module name the cache knows)
from legacy import fastpath as legacy  # noqa: E402

from hsmc.control import _step  # noqa: E402
from hsmc.paper.experiments import paper_scenario  # noqa: E402
from hsmc.sim import _loop  # noqa: E402
from hsmc.sim import compiled as fastpath  # noqa: E402
from hsmc.sim.simulator import event_schedule  # noqa: E402
from hsmc.sim.nonideal import NonIdealities  # noqa: E402


def bare_calls(comp, ref):
    """Zero-argument calls of each compiled loop on buffers allocated once, and their logs."""
    timing = comp.timing
    N, n, p = timing.n_samples, comp.robot.n, comp.robot.p
    f = lambda x: np.ascontiguousarray(x, dtype=np.float64)  # noqa: E731
    qd, dqd, ddqd = (f(x) for x in ref)
    ev_steps, ev_thetas = event_schedule(comp.theta, comp.events, timing)
    params = comp.controller.params(timing.control_period)
    form = comp.robot.compiled()
    plant = _loop.Plant(f(comp.theta), f(comp.q0), f(comp.dq0), np.ascontiguousarray(ev_steps, np.int64),
                        f(ev_thetas).reshape(len(comp.events), p))
    run = _loop.Run(float(timing.dt), int(timing.substeps), float(comp.state_bound), True, False)
    log = _loop.Log(*(np.empty((N, n)) for _ in range(5)), np.empty((N, p)), np.empty((N, p)),
                    np.zeros(N, np.int64), np.empty(N), np.empty(n), np.empty(n))
    sw = _loop.Switches(*(np.zeros(N + 1, np.int64) for _ in range(3)), *(np.empty(N + 1) for _ in range(4)))
    sig = _loop.Signals(qd, dqd, ddqd, np.zeros((0, n)), np.zeros((0, n)))
    X, W, B = _step.new_state(n, p), _step.new_work(n, p), _loop.new_buffers(n, p)
    ni = NonIdealities()  # none: the loop's stages are off (sim._loop contract 4)
    stage = (ni.bundle(n, timing.control_period, timing.dt), ni.new_carry(n), next(ni.feed_segments(N, n, N))[1])
    args = (form.record, form.workspace(), params, X, W, B, plant, run, sig, log, sw, *stage)

    old = legacy.flatten(comp, ref)
    old_log = dict(log_q=np.empty((N, n)), log_dq=np.empty((N, n)), log_e=np.empty((N, n)),
                   log_s=np.empty((N, n)), log_tau=np.empty((N, n)), log_th_hat=np.empty((N, p)),
                   log_theta=np.empty((N, p)), log_cand=np.zeros(N, np.int64), log_v=np.empty(N))
    old.update(full_log=True, noisy=False, noise_q=np.zeros((0, n)), noise_dq=np.zeros((0, n)), **old_log,
               sw_k=np.zeros(N + 1, np.int64), sw_from=np.zeros(N + 1, np.int64), sw_to=np.zeros(N + 1, np.int64),
               sw_vdot=np.empty(N + 1), sw_v=np.empty(N + 1), sw_sf=np.empty(N + 1), sw_st=np.empty(N + 1))
    code = K.run_twolink.py_func.__code__
    old_args = [old[name] for name in code.co_varnames[:code.co_argcount]]
    calls = {"bare, generic (sizes at run time)": lambda: _loop.run(*args),
             "bare, two-link (n = p = 2 compiled in)": lambda: _loop.run(*args, True),
             "bare, legacy run_twolink": lambda: K.run_twolink(*old_args)}
    logs = {"new": log, "legacy": old_log}
    try:
        _loop.run(*args, True)
    except TypeError:  # a version of the loop without the two-link specialisation
        del calls["bare, two-link (n = p = 2 compiled in)"]
    return calls, logs


def check_identical(calls, logs, comp, ref):
    """Every loop gives the legacy loop's q, tau, theta_hat and candidates, bit for bit."""
    names = [name for name in calls if name.startswith("bare")]
    calls[names[-1]]()
    want = {k: logs["legacy"][k].copy() for k in ("log_q", "log_tau", "log_th_hat", "log_cand")}
    for name in names[:-1]:
        calls[name]()
        log = logs["new"]
        got = {"log_q": log.q, "log_tau": log.tau, "log_th_hat": log.theta_hat, "log_cand": log.candidate}
        if not all(np.array_equal(want[k], got[k]) for k in want):
            raise RuntimeError(f"{name}: the trajectory differs from the legacy loop's")
    a, b = fastpath.simulate_fast(comp, reference_samples=ref), legacy.simulate_fast(comp, reference_samples=ref)
    if not (np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau) and np.array_equal(a.theta_hat, b.theta_hat)):
        raise RuntimeError("simulate_fast: the trajectory differs from the legacy loop's")


def main(rounds: int = 41) -> None:
    comp = paper_scenario("fig3", "alg2").components()
    ref = comp.reference.sample(comp.timing.grid())
    N = comp.timing.n_samples
    calls, logs = bare_calls(comp, ref)
    calls["driver, today (simulate_fast)"] = lambda: fastpath.simulate_fast(comp, reference_samples=ref)
    calls["driver, legacy (simulate_fast)"] = lambda: legacy.simulate_fast(comp, reference_samples=ref)
    t0 = time.perf_counter()
    check_identical(calls, logs, comp, ref)
    print(f"all identical to the legacy loop (q, tau, theta_hat, candidates); ready in {time.perf_counter() - t0:.1f} s")
    for fn in calls.values():
        for _ in range(3):
            fn()
    times = {name: [] for name in calls}
    for r in range(rounds):
        for name in (list(calls) if r % 2 == 0 else list(calls)[::-1]):
            t0 = time.perf_counter()
            calls[name]()
            times[name].append(time.perf_counter() - t0)
    t = {name: np.array(v) for name, v in times.items()}
    print(f"{rounds} rounds; per call: min, median (ms); per control sample: min, median (ns)")
    for name, v in t.items():
        print(f"  {name:42s} {v.min() * 1e3:7.3f} {np.median(v) * 1e3:7.3f}   {v.min() / N * 1e9:6.1f} "
              f"{np.median(v) / N * 1e9:6.1f}")
    print("ratios (per-round median [p10, p90]):")
    for num, den in (("bare, generic (sizes at run time)", "bare, legacy run_twolink"),
                     ("bare, two-link (n = p = 2 compiled in)", "bare, legacy run_twolink"),
                     ("driver, today (simulate_fast)", "driver, legacy (simulate_fast)")):
        if num not in t:
            continue
        r = t[num] / t[den]
        print(f"  {num} / {den.split(', ')[1]}: {np.median(r):.3f} [{np.percentile(r, 10):.3f}, "
              f"{np.percentile(r, 90):.3f}]")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 41)
