"""The benchmark suite (``hsmc bench``, ``make bench``): speed as ratios within one run.

Everything is measured in this one process, one after the other, so the ratios compare
like with like on a noisy machine; times are medians of repeated runs after a warm-up
(compilation excluded; the compile cache is on disk).  The two sides of a ratio are
timed interleaved (A, B, A, B, ...), so a change of the machine's speed during the
measurement hits both.  Results go to ``benchmarks/results.json`` (the folder is created
in the working directory) and a table.  docs/performance.md explains every row.

Targets:

* Fig. 3 (Algorithm 2): one 40 s run <= 10 ms; the compiled loop no slower than the
  previous two-link-only loop (``benchmarks/legacy``: new / old <= 1.1, same trajectory);
  ``Scenario.run()`` <= 1.3x the bare compiled loop;
* >= 100x python-control and >= 20x solve_ivp on the same adaptive-SMC loop; 1681
  candidates <= 3x the cost of 41; >= 300 Fig. 3 runs/s over 1000 runs on all cores;
  a 10,000-run sweep of Fig. 3 (theta and every event's theta in [0.5, 10]^2, as ``hsmc
  sweep`` runs it: records, table) < 60 s on all cores, its memory flat (resident memory
  after 1,000 and after 10,000 runs; :func:`sweep_bench`, 1,000 runs with ``--quick``);
  ``hsmc run configs/fig3_alg2.toml`` < 3 s as a whole process with a warm cache;
  ``hsmc --help`` <= 0.5 s and ``hsmc validate`` <= 1 s of process time (CPU) each;
* UR5 with a payload (Algorithm 2, measured criterion, 21 candidates, 20 s at 1 kHz RK4):
  <= 200 ms per run (>= 100x real time); >= 10x a lean Python loop calling Pinocchio's
  C++ at every step (``benchmarks/peer_pinocchio.py``), whose tracking error must agree
  within 20 %; 1000 runs on 2 cores < 120 s;
* Panda (7 joints), the same controller structure: >= 60x real time;
* a 960-run UR5 comparison (8 controllers x 6 conditions x 20 seeds, 20 s each: the shipped
  ``configs/compare/ur5.toml`` without its two references, classical SMC and computed torque
  with the true model) as ``hsmc compare`` runs it, a whole process, < 3 minutes on 2 cores
  (2 seeds, 96 runs, with ``--quick``, against the target scaled by the runs);
* hsmc.deploy: the guarded real-time step of the UR5 (21 candidates, measured criterion)
  paced at 1 kHz for 60 s: p99 <= 20 us, max <= 100 us (with ordinary scheduling, and
  under SCHED_FIFO); the rehearsal of the UR5 at 500 Hz and the Panda at 1 kHz for 20 s:
  <= 0.1 % deadline misses, tracking RMS within 1.5x of the offline run.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["run_suite", "main", "ur5_components", "panda_components", "robot_scenario"]

#: the payload scenario of the serial-chain rows: payload 0 -> 3 kg at 5 s -> 1 kg at 12 s
PAYLOAD_EVENTS = ((5.0, 3.0), (12.0, 1.0))


def _median_time(fn, repeat):
    fn()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _interleaved(fns, repeat, warm=True):
    """Median time of each of ``fns``, timed in turns (A, B, ..., A, B, ...) after one
    warm-up call of each, so a change of machine speed during the measurement hits all."""
    if warm:
        for fn in fns:
            fn()
    times = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def _machine() -> dict:
    import numba
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "platform": platform.platform(), "date": time.strftime("%Y-%m-%d %H:%M")}
    try:
        import pinocchio
        info["pinocchio"] = pinocchio.__version__
    except ImportError:
        pass
    return info


def _row(name, value, unit, target=None, relation=None, note=""):
    meets = None
    if target is not None:
        meets = {"<=": value <= target, "<": value < target, ">=": value >= target}[relation]
        meets = bool(meets)
    return {"name": name, "value": float(value), "unit": unit, "target": target, "relation": relation,
            "meets": meets, "note": note}


# ---- the serial-chain scenarios ------------------------------------------------------------

def _hybrid(robot, kd, k, phi, lam=5.0, gamma=5.0):
    """Adaptive SMC base + Algorithm 2 with the measured criterion over 21 payload candidates
    0, 0.25, ..., 5 kg (Omega = [0, 5] kg)."""
    import hsmc
    base = hsmc.AdaptiveSMC(robot, lam=lam, kd=kd, k=k, phi=phi, gamma=gamma, theta_hat0=0.0, lower=0.0, upper=5.0,
                            delta=0.25)
    fam = hsmc.CandidateFamily.from_list(np.linspace(0.0, 5.0, 21)[:, None], robot.n, k=k, phi=phi)
    return hsmc.HybridSMC(base, fam, hsmc.Instantaneous(dwell=0.03, dead_zone=0.0),
                          hsmc.MeasuredCriterion((0.0,), (5.0,)))


def _serial_components(robot, controller, reference, q0, duration, theta0, events):
    import hsmc
    from .study.scenario import Components
    dq0 = reference.sample(np.zeros(1))[1][0]
    evs = tuple(hsmc.ParameterJump(t, (m,)) for t, m in events)
    return Components(robot=robot, theta=np.array([float(theta0)]), q0=np.asarray(q0, float), dq0=dq0,
                      reference=reference, controller=controller, timing=hsmc.Timing(float(duration), 1e-3, 1e-3),
                      events=evs, state_bound=1e3, noise=None)


_ROBOTS: dict = {}


def _robot(name):
    """The bundled arm (parsed once per process: parsing calls Pinocchio)."""
    from .models.serial_chain import SerialChain
    if name not in _ROBOTS:
        _ROBOTS[name] = SerialChain.example(name)
    return _ROBOTS[name]


def ur5_components(duration: float = 20.0, theta0: float = 0.0, events=PAYLOAD_EVENTS, gamma: float = 5.0):
    """UR5, theta = (payload mass on the last joint, kg): Kd = (40, 40, 20, 5, 5, 2),
    K = 0.2 Kd, phi = 0.05, lambda = 5, Gamma = 5; a sinusoid of 0.5 rad on every joint
    around (0, -1, 1, 0, 0, 0); payload ``theta0`` then the (time, mass) ``events``."""
    import hsmc
    robot = _robot("ur5")
    kd = np.array([40.0, 40.0, 20.0, 5.0, 5.0, 2.0])
    offset = (0.0, -1.0, 1.0, 0.0, 0.0, 0.0)
    ref = hsmc.Sinusoid((0.5,) * 6, (1.0, 0.8, 1.2, 1.5, 1.1, 0.9), (0.0,) * 6, offset)
    return _serial_components(robot, _hybrid(robot, kd, 0.2 * kd, 0.05, gamma=gamma), ref, offset, duration, theta0,
                              events)


#: Panda gains, sized to the arm: T lambda_max(M^-1 (Kd + K/phi)) ~ 0.8 along the reference,
#: as for the UR5 with its gains.  Kd = (40, 40, 30, 30, 10, 10, 4) with phi = 0.05 gives
#: ~3.6 and joints 1 and 3 chatter at the sampling rate: their axes are parallel at q2 = 0,
#: so the pair's relative inertia is small (the reference keeps q2 around -0.8, and their
#: gains are below joint 2's)
PANDA_KD = (20.0, 40.0, 10.0, 20.0, 4.0, 4.0, 1.0)
PANDA_OFFSET = (0.0, -0.8, 0.0, -2.2, 0.0, 1.6, 0.8)


def panda_components(duration: float = 20.0, theta0: float = 0.0, events=PAYLOAD_EVENTS):
    """Panda (7 arm joints, fingers locked), theta = (payload mass on joint 7, kg):
    Kd = PANDA_KD, K = 0.2 Kd, phi = 0.1, lambda = 5, Gamma = 5; 0.4 rad sinusoids around
    PANDA_OFFSET; the UR5's payload events."""
    import hsmc
    robot = _robot("panda")
    kd = np.array(PANDA_KD)
    ref = hsmc.Sinusoid((0.4,) * 7, (1.0, 0.8, 1.2, 1.5, 1.1, 0.9, 1.3), (0.0,) * 7, PANDA_OFFSET)
    return _serial_components(robot, _hybrid(robot, kd, 0.2 * kd, 0.1), ref, PANDA_OFFSET, duration, theta0, events)


def robot_scenario(comp):
    """An :class:`hsmc.Scenario` carrying serial-chain components (``with_components``),
    with the components' duration, so ``run_batch`` can run it."""
    from .study.scenario import Scenario
    sc = Scenario.from_dict({"controller": {"kind": "hybrid"},
                             "simulation": {"duration": comp.timing.duration, "dt": comp.timing.dt,
                                            "control_period": comp.timing.control_period}})
    return sc.with_components(robot=comp.robot, theta=comp.theta, q0=comp.q0, dq0=comp.dq0,
                              reference=comp.reference, controller=comp.controller, events=comp.events)


def _rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


# ---- benchmarks/ (the peer and the legacy loop live in the repository, not the package) ----

def _benchmarks_dir() -> Path | None:
    for root in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if (root / "benchmarks" / "peer_pinocchio.py").is_file():
            return root / "benchmarks"
    return None


def _load(name: str):
    """Import a module of benchmarks/ by its own name (``peer_pinocchio``,
    ``legacy.fastpath``), with benchmarks/ on sys.path; None outside the repository.

    Always the same module name: numba's on-disk cache of ``legacy._kernels`` records the
    module it was compiled in, and a cache written under one name does not load under
    another."""
    import importlib
    bdir = _benchmarks_dir()
    if bdir is None:
        return None
    if str(bdir) not in sys.path:
        sys.path.insert(0, str(bdir))
    return importlib.import_module(name)


def _legacy_fastpath():
    return _load("legacy.fastpath")


# ---- the suite ---------------------------------------------------------------------------------

def _fig3_speed(rows, log, quick, rep):
    from .paper.experiments import paper_scenario
    fig3 = paper_scenario("fig3", "alg2")
    log("fig3 (Algorithm 2, measured, 41 candidates): fast vs general path ...")
    t_fast = _median_time(lambda: fig3.run(path="fast"), rep)
    t_gen = _median_time(lambda: fig3.run(path="general"), 1 if quick else 3)
    rows.append(_row("fig3_alg2 fast path, one 40 s run", t_fast * 1e3, "ms", 10.0, "<=",
                     f"{40.0 / t_fast:,.0f}x real time"))
    rows.append(_row("fig3_alg2 general path, one 40 s run", t_gen * 1e3, "ms"))
    rows.append(_row("fast vs general path", t_gen / t_fast, "x"))


def _fig3_overhead(rows, log, quick, rep):
    from .paper.experiments import paper_scenario
    from .sim import compiled as fastpath
    fig3 = paper_scenario("fig3", "alg2")
    comp = fig3.components()
    ref = comp.reference.sample(comp.timing.grid())
    log("fig3: Scenario.run() vs the bare compiled loop ...")
    Scenario = type(fig3)
    # a fresh Scenario from the parsed config (no file, no validation): its first run builds
    # the components and samples the reference; later runs of one Scenario reuse both
    t_first, t_again, t_bare = _interleaved(
        [lambda: Scenario(fig3.config, fig3.base_dir).run(), lambda: fig3.run(),
         lambda: fastpath.simulate_fast(comp, reference_samples=ref)], rep)
    rows.append(_row("fig3_alg2 bare compiled loop (simulate_fast, reference pre-sampled)", t_bare * 1e3, "ms"))
    rows.append(_row("Scenario.run() vs bare compiled loop (fig3_alg2, first run of a Scenario)", t_first / t_bare,
                     "x", 1.3, "<=", f"Scenario.run() {t_first * 1e3:.2f} ms"))
    rows.append(_row("Scenario.run() vs bare compiled loop (fig3_alg2, a Scenario run again)", t_again / t_bare,
                     "x", note=f"Scenario.run() {t_again * 1e3:.2f} ms (components and reference reused)"))


def _fig3_legacy(rows, log, quick, rep):
    from .paper.experiments import paper_scenario
    from .sim import compiled as fastpath
    legacy = _legacy_fastpath()
    if legacy is None:
        rows.append(_row("fig3_alg2 new vs legacy loop", float("nan"), "x", note="benchmarks/legacy not found"))
        return
    log("fig3: today's compiled loop vs the legacy two-link loop (45cae70) ...")
    comp = paper_scenario("fig3", "alg2").components()
    ref = comp.reference.sample(comp.timing.grid())
    old = legacy.simulate_fast(comp, reference_samples=ref)
    new = fastpath.simulate_fast(comp, reference_samples=ref)
    dq = float(np.max(np.abs(old.q - new.q)))
    same = (dq == 0.0 and np.array_equal(old.theta_hat, new.theta_hat)
            and [tuple(s[:3]) for s in old.switches] == [tuple(s[:3]) for s in new.switches])
    t_new, t_old = _interleaved([lambda: fastpath.simulate_fast(comp, reference_samples=ref),
                                 lambda: legacy.simulate_fast(comp, reference_samples=ref)], rep)
    rows.append(_row("fig3_alg2 legacy loop (benchmarks/legacy, 45cae70)", t_old * 1e3, "ms"))
    rows.append(_row("fig3_alg2 today's loop vs legacy loop (new / old)", t_new / t_old, "x", 1.1, "<=",
                     f"new {t_new * 1e3:.2f} ms in the same turns"))
    rows.append(_row("fig3_alg2 legacy vs today: max |q_old - q_new|", dq, "rad", 0.0, "<=",
                     f"resets: {len(new.switches)}; theta_hat and resets "
                     + ("identical" if same else "DIFFER")))


def _asmc_peers(rows, log, quick, rep):
    from .paper import peers
    from .paper.experiments import paper_scenario
    log("adaptive SMC loop: ours vs solve_ivp vs python-control ...")
    asmc = paper_scenario("fig3", "asmc")
    t_ours = _median_time(lambda: asmc.run(path="fast"), rep)
    t_ivp = _median_time(lambda: peers.solve_ivp_asmc(asmc), 1)
    rows.append(_row("fig3_asmc fast path", t_ours * 1e3, "ms"))
    rows.append(_row("solve_ivp (RK45, rtol 1e-6) same loop", t_ivp * 1e3, "ms"))
    rows.append(_row("ours vs solve_ivp", t_ivp / t_ours, "x", 20.0, ">="))
    try:
        t_pc = _median_time(lambda: peers.python_control_asmc(asmc), 1)
        rows.append(_row("python-control nlsys + input_output_response", t_pc * 1e3, "ms"))
        rows.append(_row("ours vs python-control", t_pc / t_ours, "x", 100.0, ">="))
    except ImportError:
        rows.append(_row("ours vs python-control", float("nan"), "x", note="python-control not installed"))


def _candidates(rows, log, quick, rep):
    from .paper.experiments import paper_scenario
    log("cost vs candidate count ...")
    fig3 = paper_scenario("fig3", "alg2")
    fams = {41: {"kind": "diagonal"},
            441: {"kind": "grid", "lower": [-10, -10], "upper": [10, 10], "step": [1.0, 1.0]},
            1681: {"kind": "grid", "lower": [-10, -10], "upper": [10, 10], "step": [0.5, 0.5]},
            6561: {"kind": "grid", "lower": [-10, -10], "upper": [10, 10], "step": [0.25, 0.25]}}
    cost = {}
    for count, fam in fams.items():
        sc = fig3.with_overrides({"controller.candidates": {**fam, "k": 125.0, "phi": 0.7}})
        assert len(sc.components().controller.candidates) == count
        cost[count] = _median_time(lambda sc=sc: sc.run(path="fast"), rep)
        rows.append(_row(f"fig3_alg2 with {count} candidates", cost[count] * 1e3, "ms"))
    rows.append(_row("cost ratio 1681 / 41 candidates", cost[1681] / cost[41], "x", 3.0, "<="))
    rows.append(_row("cost ratio 6561 / 41 candidates", cost[6561] / cost[41], "x"))


def _fig3_batch(rows, log, quick, rep):
    from .paper.experiments import paper_scenario
    from .study.batch import run_batch
    fig3 = paper_scenario("fig3", "alg2")
    n_batch = 200 if quick else 1000
    log(f"batch: {n_batch} runs of fig3 with random theta in [0.5, 10]^2 on {os.cpu_count()} cores ...")
    rng = np.random.default_rng(2024)
    scs = [fig3.with_overrides({"plant.theta": rng.uniform(0.5, 10.0, 2).tolist()}) for _ in range(n_batch)]
    results = []
    t_batch = _median_time(lambda: results.append(run_batch(scs)), 1 if quick else 3)
    res = results[-1]
    rows.append(_row(f"batch throughput ({n_batch} fig3 runs, {os.cpu_count()} threads)", n_batch / t_batch,
                     "runs/s", 300.0, ">=",
                     f"median of {len(results) - 1}; {sum(m['diverged'] for m in res.metrics)} diverged"))
    t0 = time.perf_counter()
    run_batch(scs[:100], workers=1)
    rows.append(_row("batch throughput, 1 thread (100 fig3 runs)", 100 / (time.perf_counter() - t0), "runs/s"))


def _ur5(rows, log, quick, rep):
    from .sim import compiled as fastpath
    log("UR5 payload (Algorithm 2, measured criterion, 21 candidates), 20 s at 1 kHz RK4 ...")
    ur5 = ur5_components(20.0)
    t_ur5 = _median_time(lambda: fastpath.simulate_fast(ur5), rep)
    traj = fastpath.simulate_fast(ur5)
    rows.append(_row("UR5 payload, Alg. 2 + measured, 21 candidates: one 20 s run", t_ur5 * 1e3, "ms", 200.0, "<=",
                     f"resets: {len(traj.switches)}; RMS error {_rms(traj.e):.3g} rad"))
    rows.append(_row("UR5 payload run: real-time factor", 20.0 / t_ur5, "x", 100.0, ">="))


#: one non-ideality each (sim.nonideal), at the levels of docs/nonidealities.md, for their cost
def _nonideal_levels():
    from .sim.nonideal import Actuator, CommandTiming, Friction, NonIdealities, Sensors
    return {"friction (ur_residual)": NonIdealities(friction=Friction.preset("ur_residual", 6)),
            "actuator (limit, 1000 N m/s, 2 ms lag)": NonIdealities(actuator=Actuator(
                torque_limit=(150.0, 150.0, 150.0, 28.0, 28.0, 28.0), rate_limit=1000.0, lag=0.002)),
            "timing (1 period delay, 1 % drops)": NonIdealities(timing=CommandTiming(1, 0.01)),
            "sensors (2^18 counts, 50 Hz difference)": NonIdealities(sensors=Sensors(2 ** 18, "difference", 50.0)),
            "all four": NonIdealities(Friction.preset("ur_residual", 6), Actuator(rate_limit=1000.0, lag=0.002),
                                      CommandTiming(1, 0.01), Sensors(2 ** 18, "difference", 50.0))}


def _nonideal_cost(rows, log, quick, rep):
    """Each non-ideality's cost on the UR5 run (issue 16: at most 20 %), timed in turns with the ideal run."""
    import dataclasses
    from .sim import compiled as fastpath
    log("UR5 payload run with each non-ideality against the ideal run ...")
    ur5 = ur5_components(20.0)
    for name, ni in _nonideal_levels().items():
        comp = dataclasses.replace(ur5, nonideal=ni)
        t0, t1 = _interleaved([lambda: fastpath.simulate_fast(ur5), lambda: fastpath.simulate_fast(comp)], rep)
        rows.append(_row(f"UR5 run with {name} / ideal", t1 / t0, "x", 1.2, "<=",
                         f"{t1 * 1e3:.1f} ms against {t0 * 1e3:.1f} ms"))


def _instruments_cost(rows, log, quick, rep):
    """The measured criterion with instruments (a second pass of the regressors at the reference
    and a p x p factorisation per sample) against least squares, on the UR5 payload run."""
    import dataclasses
    import hsmc
    from .sim import compiled as fastpath
    log("UR5 payload run, the criterion with instruments against least squares ...")
    ur5 = ur5_components(20.0)
    c = ur5.controller
    iv = dataclasses.replace(ur5, controller=hsmc.HybridSMC(c.base, c.candidates, c.supervisor, dataclasses.replace(
        c.criterion, instruments="reference"), adapt=c.adapt))
    t0, t1 = _interleaved([lambda: fastpath.simulate_fast(ur5), lambda: fastpath.simulate_fast(iv)], rep)
    rows.append(_row("UR5 run, criterion with instruments / least squares", t1 / t0, "x",
                     note=f"{t1 * 1e3:.1f} ms against {t0 * 1e3:.1f} ms (no target)"))


def _ur5_peer(rows, log, quick, rep):
    from .sim import compiled as fastpath
    peer = _load("peer_pinocchio")
    if peer is None:
        rows.append(_row("UR5: ours vs lean Pinocchio loop", float("nan"), "x", note="benchmarks/ not found"))
        return
    log("UR5: the same loop in Python + Pinocchio (benchmarks/peer_pinocchio.py) ...")
    ur5, short = ur5_components(20.0), ur5_components(2.0)
    t_ours, t_peer2 = _interleaved([lambda: fastpath.simulate_fast(ur5), lambda: peer.simulate(short)],
                                   3 if quick else 5)
    t_peer = t_peer2 * 10.0
    rows.append(_row("lean Python + Pinocchio loop, 20 s (timed on 2 s, x 10)", t_peer * 1e3, "ms",
                     note=f"{t_peer2 * 1e3:.0f} ms per 2 s run"))
    rows.append(_row("UR5: ours vs lean Pinocchio loop", t_peer / t_ours, "x", 10.0, ">=",
                     f"ours {t_ours * 1e3:.0f} ms per 20 s run, in the same turns"))
    # validation on the full 20 s scenario (both jumps)
    traj = fastpath.simulate_fast(ur5)
    t0 = time.perf_counter()
    out = peer.simulate(ur5)
    t_full = time.perf_counter() - t0
    r_ours, r_peer = _rms(traj.e), _rms(out["e"])
    rows.append(_row("peer validation: RMS error, peer / ours (20 s UR5 run)", r_peer / r_ours, "x", 1.2, "<=",
                     f"ours {r_ours:.5g} rad, peer {r_peer:.5g} rad; max|dq| {np.abs(out['q'] - traj.q).max():.2g}; "
                     f"resets {len(traj.switches)} / {len(out['switches'])}; one full 20 s peer run {t_full:.2f} s"))
    # the same with slow adaptation (Gamma = 0.5): the resets of Algorithm 2 do happen
    slow = ur5_components(20.0, gamma=0.5)
    tr_s, out_s = fastpath.simulate_fast(slow), peer.simulate(slow)
    sw_ours = [(round(s.t, 6), s.source, s.target) for s in tr_s.switches]
    sw_peer = [(round(t, 6), a, b) for t, a, b in out_s["switches"]]
    rows.append(_row("peer validation with resets (Gamma 0.5): RMS error, peer / ours",
                     _rms(out_s["e"]) / _rms(tr_s.e), "x", 1.2, "<=",
                     f"ours {_rms(tr_s.e):.5g} rad, peer {_rms(out_s['e']):.5g} rad; resets ours {len(sw_ours)}, "
                     f"peer {len(sw_peer)}, {'identical' if sw_ours == sw_peer else 'DIFFERENT'}; "
                     f"max|dq| {np.abs(out_s['q'] - tr_s.q).max():.2g}"))


def _panda(rows, log, quick, rep):
    from .sim import compiled as fastpath
    log("Panda (7 joints), the same controller structure ...")
    panda = panda_components(20.0)
    t_panda = _median_time(lambda: fastpath.simulate_fast(panda), rep)
    tp = fastpath.simulate_fast(panda)
    rows.append(_row("Panda payload, same controller: one 20 s run", t_panda * 1e3, "ms",
                     note=f"resets: {len(tp.switches)}; RMS error {_rms(tp.e):.3g} rad"))
    rows.append(_row("Panda payload run: real-time factor", 20.0 / t_panda, "x", 60.0, ">="))


def _ur5_batch(rows, log, quick, rep):
    from .study.batch import run_batch
    n_full, workers = 1000, 2
    n_batch = 100 if quick else n_full
    log(f"batch: {n_batch} UR5 runs (random payloads and jumps) on {workers} threads ...")
    rng = np.random.default_rng(2024)
    scs = []
    for _ in range(n_batch):
        m0, m1, m2 = rng.uniform(0.0, 5.0, 3)
        scs.append(robot_scenario(ur5_components(20.0, m0, ((5.0, m1), (12.0, m2)))))
    run_batch(scs[:workers], workers=workers)  # warm-up
    t0 = time.perf_counter()
    res = run_batch(scs, workers=workers)
    t_batch = time.perf_counter() - t0
    scale = n_full / n_batch
    note = (f"{n_batch / t_batch:.1f} runs/s; {sum(m['diverged'] for m in res.metrics)} diverged; "
            f"paths {sorted(set(res.paths))}")
    if scale != 1:
        note += f"; measured on {n_batch} runs ({t_batch:.1f} s), x {scale:g} (--quick)"
    rows.append(_row(f"batch: {n_full} UR5 runs (20 s each) on {workers} threads, run_batch", t_batch * scale, "s",
                     120.0, "<", note))


# ---- the 10,000-run sweep -------------------------------------------------------------------

#: the sweep of the issue's scale target: Fig. 3 (Algorithm 2) over theta in [0.5, 10]^2, every theta
#: of the event schedule (at 0, 12 and 30 s) drawn independently
SWEEP_RUNS = 10_000
SWEEP_AXES = ({"key": "plant.theta", "dist": "uniform", "low": 0.5, "high": 10.0},
              {"key": "events.*.theta", "dist": "uniform", "low": 0.5, "high": 10.0})


def _rss_mb() -> float | None:
    """This process's resident memory now (VmRSS), MB; None off Linux."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def _peak_rss_mb() -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def sweep_bench(runs: int = SWEEP_RUNS, workers: int | None = None, out=None, seed: int = 0,
                marks=(1_000,)) -> dict:
    """The 10,000-run sweep as ``hsmc sweep`` runs it: :class:`hsmc.study.sweep.Sweep` over
    ``configs/fig3_alg2.toml`` with :data:`SWEEP_AXES`, in a :class:`SweepFolder` (identity,
    lock), every record appended to sweep.jsonl, then results.parquet.

    Returns the run count, statuses, the wall time (drawing and validating the scenarios,
    simulating, recording, the table) and this process's resident memory after ``marks``
    runs and at the end (MB), with its peak."""
    from .paper.experiments import config_path
    from .study.batch import checkpoint_records, run_batch, write_checkpoint_parquet
    from .study.scenario import Scenario
    from .study.sweep import Axis, Sweep, SweepFolder, summarize

    base = Scenario.from_toml(config_path("fig3", "alg2"))
    rss = {}
    marks = sorted(m for m in marks if m < runs)

    def progress(done, total):
        if marks and done >= marks[0]:
            rss[marks.pop(0)] = _rss_mb()

    with tempfile.TemporaryDirectory() as tmp:
        folder_path = Path(out) if out is not None else Path(tmp) / "sweep"
        t0, cpu0 = time.perf_counter(), time.process_time()
        sw = Sweep(base, [Axis.from_dict(dict(a)) for a in SWEEP_AXES], runs, seed)
        with SweepFolder(folder_path, sw.identity()) as folder:
            res = run_batch(sw.points(), total=sw.total, workers=workers, checkpoint=folder.records,
                            progress=progress, hold=False)
        rss[runs] = _rss_mb()
        summary = summarize(rec["metrics"] for rec in checkpoint_records(folder.records, res.ids))
        try:
            import pyarrow.parquet as pq
            write_checkpoint_parquet(folder.records, folder_path / "results.parquet", res.ids)
            table = "results.parquet"
            names = pq.read_schema(folder_path / "results.parquet").names
            columns = pq.read_table(folder_path / "results.parquet", columns=[c for c in names if c[:2] == "x."])
            drawn = {c: columns.column(c).to_pylist() for c in columns.column_names}
        except ImportError:
            table, drawn = None, {}
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        rss["tables"] = _rss_mb()
        records = sum(1 for _ in open(folder_path / "sweep.jsonl", "rb"))
    statuses = res.statuses
    return {"runs": len(res), "done": res.done, "records": records, "ok": statuses.count("ok"),
            "diverged": statuses.count("diverged"), "errors": statuses.count("error"), "wall_s": wall,
            "cpu_s": cpu, "runs_per_s": len(res) / wall, "workers": workers or os.cpu_count(), "rss_mb": rss,
            "peak_rss_mb": _peak_rss_mb(), "table": table, "drawn_keys": list(drawn),
            "theta_range": [min(map(min, drawn.values())), max(map(max, drawn.values()))] if drawn else None,
            "median_rms_error": summary["metrics"].get("rms_error", {}).get("median")}


#: the sweep's size with --quick
QUICK_SWEEP_RUNS = 1_000


def _sweep_in_process(runs: int, marks) -> dict:
    """:func:`sweep_bench` in a fresh Python process (its memory is the sweep's alone)."""
    code = ("import json; from hsmc.bench import sweep_bench; "
            f"print(json.dumps(sweep_bench({int(runs)}, marks={tuple(int(m) for m in marks)!r})))")
    proc = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fig3_sweep(rows, log, quick, rep):
    """The 10,000-run sweep in a fresh process; 1,000 runs with --quick."""
    runs = QUICK_SWEEP_RUNS if quick else SWEEP_RUNS
    log(f"sweep: {runs:,} fig3_alg2 runs, theta and every event's theta in [0.5, 10]^2, {os.cpu_count()} cores, "
        "as hsmc sweep runs it ...")
    _sweep_in_process(min(runs, 100), ())  # warm-up: the compile cache, the page cache
    first = max(runs // 10, 1)
    r = _sweep_in_process(runs, (first,))
    rss = {int(k): v for k, v in r["rss_mb"].items() if k.isdigit()}
    note = (f"{r['runs_per_s']:.0f} runs/s; CPU time {r['cpu_s']:.1f} s (all threads); {r['ok']} ok, "
            f"{r['diverged']} diverged, {r['errors']} errors; {r['records']} records")
    target = 60.0 * runs / SWEEP_RUNS
    rows.append(_row(f"sweep: {runs:,} fig3_alg2 runs (theta, every event's theta in [0.5, 10]^2), "
                     f"{r['workers']} threads", r["wall_s"], "s", target, "<", note))
    a, b = min(rss), max(rss)
    rows.append(_row(f"sweep: resident memory growth from {a:,} to {b:,} runs", rss[b] - rss[a], "MB",
                     note=f"RSS {rss[a]:.0f} MB after {a:,} runs, {rss[b]:.0f} MB after {b:,}, "
                          f"{r['rss_mb']['tables']:.0f} MB after the tables; peak {r['peak_rss_mb']:.0f} MB"))


#: the comparison benchmark: configs/compare/ur5.toml without its two reference controllers
COMPARE_DROPPED = ("smc", "computed_torque_true")


def _compare_grid(folder: Path) -> tuple[Path, int, int]:
    """configs/compare/ur5.toml without :data:`COMPARE_DROPPED`, written in ``folder`` (its
    scenario made absolute); (path, controllers, conditions)."""
    from .study.config import read_toml
    src = _benchmarks_config("compare/ur5")
    text = src.read_text()
    blocks = text.split("\n[")
    kept = [b for b in blocks if not any(b.startswith(f"controllers.{name}]") for name in COMPARE_DROPPED)]
    text = "\n[".join(kept).replace('"../ur5_payload.toml"', json.dumps(str(src.parent.parent / "ur5_payload.toml")))
    path = folder / "compare_ur5_bench.toml"
    path.write_text(text)
    data = read_toml(path)
    return path, len(data["controllers"]), len(data["conditions"])


def _compare(rows, log, quick, rep):
    """Issue 16: the 960-run UR5 comparison as ``hsmc compare`` runs it, a fresh process."""
    seeds = 2 if quick else 20
    with tempfile.TemporaryDirectory() as tmp:
        grid, n_ctrl, n_cond = _compare_grid(Path(tmp))
        runs = n_ctrl * n_cond * seeds
        log(f"hsmc compare: {n_ctrl} controllers x {n_cond} conditions x {seeds} seeds = {runs} UR5 runs ...")

        def compare(n, out):
            subprocess.run([sys.executable, "-m", "hsmc.cli", "compare", str(grid), "--out", str(Path(tmp) / out),
                            "--seeds", str(n)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        compare(1, "warm")  # the compile cache, the page cache
        t0 = time.perf_counter()
        compare(seeds, "timed")
        wall = time.perf_counter() - t0
    rows.append(_row(f"hsmc compare: {runs} UR5 runs of 20 s ({n_ctrl} controllers x {n_cond} conditions x {seeds} "
                     f"seeds), whole process, {os.cpu_count()} cores", wall, "s", 180.0 * runs / 960, "<",
                     f"{runs / wall:.1f} runs/s; the shipped ur5 grid without {', '.join(COMPARE_DROPPED)}"))


def _process(rows, log, quick, rep):
    from .paper.experiments import config_path
    log("hsmc run configs/fig3_alg2.toml as a whole process ...")
    cfg = str(config_path("fig3", "alg2"))

    def process():
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "hsmc.cli", "run", cfg, "--out", tmp], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t_proc = _median_time(process, 1 if quick else 3)
    rows.append(_row("`hsmc run configs/fig3_alg2.toml` process, warm cache", t_proc, "s", 3.0, "<="))


def _process_cpu(args) -> float:
    """CPU seconds (user + system) of one process running ``args``."""
    import resource
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _startup(rows, log, quick, rep):
    """The CLI's start-up as process time (CPU, so a busy machine weighs less): ``hsmc --help``
    <= 0.5 s, ``hsmc validate`` <= 1 s (the paper's arm and the UR5), with a warm cache."""
    from .paper.experiments import config_path
    log("hsmc --help and hsmc validate as whole processes (CPU time) ...")
    ur5 = str(Path(config_path("fig3", "alg2")).parent / "ur5_payload.toml")
    cases = [("`hsmc --help`", [sys.executable, "-m", "hsmc.cli", "--help"], 0.5),
             ("`hsmc validate configs/fig3_alg2.toml`",
              [sys.executable, "-m", "hsmc.cli", "validate", str(config_path("fig3", "alg2"))], 1.0),
             ("`hsmc validate configs/ur5_payload.toml`", [sys.executable, "-m", "hsmc.cli", "validate", ur5], 1.0)]
    for name, args, target in cases:
        _process_cpu(args)  # warm-up: the compile and page caches
        cpu = statistics.median(_process_cpu(args) for _ in range(2 if quick else 5))
        rows.append(_row(f"{name} process time, warm cache", cpu, "s", target, "<="))


def _deploy_step(rows, log, quick, rep):
    """hsmc.deploy: the ways of calling the control sample, and the guarded step paced at 1 kHz."""
    from .deploy import timing
    from .study.scenario import Scenario
    log("deploy: the real-time step (UR5, 21 candidates, measured criterion) ...")
    sc = Scenario.from_toml(_benchmarks_config("ur5_payload"))
    for name, us in timing.dispatch_costs(sc, 2000 if quick else 20000).items():
        rows.append(_row(f"deploy step cost: {name}", us, "us", note="median, unpaced"))
    dur = 2.0 if quick else 60.0
    for prio in (0, 40):
        r = timing.paced_latency(sc, 1000.0, dur, rt_priority=prio)
        how = "ordinary scheduling" if prio == 0 else f"SCHED_FIFO {prio}, core 0"
        note = (f"{r['samples']:,} steps paced at 1 kHz ({dur:g} s), {how}; pacing late {r['pacing_late']:,} times; "
                f"load {r['load_average']:.2f}" + (f"; {r['refused']}" if r["refused"] else ""))
        rows.append(_row(f"deploy step p50 ({how})", r["p50"], "us", note=note))
        rows.append(_row(f"deploy step p99 ({how})", r["p99"], "us", 20.0, "<="))
        rows.append(_row(f"deploy step p99.9 ({how})", r["p99.9"], "us"))
        rows.append(_row(f"deploy step max ({how})", r["max"], "us", 100.0, "<="))


def _rehearsal(rows, log, quick, rep):
    """hsmc rehearse: UR5 at 500 Hz and the Panda at 1 kHz, 20 s each (2 s with --quick)."""
    from .deploy import rehearsal as R
    dur = 2.0 if quick else 20.0
    for config, robot in (("ur5_payload", "ur"), ("panda_payload", "franka")):
        log(f"deploy: rehearsal of {config} ({robot}), {dur:g} s in wall-clock time ...")
        reh = R.prepare(_benchmarks_config(config), robot=robot, duration=dur)
        rep_ = R.rehearse(reh, rt_priority=40)
        share = 100.0 * (rep_["deadline_miss_share"] or 0.0)
        lat = rep_["latency"]["percentiles_us"]
        ratio = rep_["tracking"]["ratio"]["rms_error"]
        note = (f"{reh.rate:g} Hz, SCHED_FIFO 40; {rep_['deadline_misses']} of {rep_['plant_cycles']} cycles; "
                f"state-to-command latency p50 {lat.get('p50', float('nan')):.0f} us, p99 "
                f"{lat.get('p99', float('nan')):.0f} us; ended {rep_['ended']}; load "
                f"{rep_['load_average']['before']:.2f}" + (f"; {rep_['error']}" if rep_["error"] else ""))
        rows.append(_row(f"rehearsal {config} at {reh.rate:g} Hz: deadline misses", share, "%", 0.1, "<=", note))
        rows.append(_row(f"rehearsal {config}: tracking RMS, rehearsal / offline", ratio if ratio else float("nan"),
                         "x", 1.5, "<=", f"rehearsal {rep_['tracking']['rehearsal']['rms_error']:.4g} rad, offline "
                                         f"{rep_['tracking']['offline']['rms_error']:.4g} rad"))


def _benchmarks_config(name: str):
    from importlib import resources
    return Path(str(resources.files("hsmc") / "configs" / f"{name}.toml"))


def _needs_pinocchio(section):
    def run(rows, log, quick, rep):
        try:
            import pinocchio  # noqa: F401
        except ImportError:
            rows.append(_row(section.__name__.strip("_"), float("nan"), "",
                             note="pinocchio not installed (hsmc[robotics])"))
            return
        section(rows, log, quick, rep)
    run.__name__ = section.__name__
    return run


#: the suite, in order; each section appends its rows
SECTIONS = (_fig3_speed, _fig3_overhead, _fig3_legacy, _asmc_peers, _candidates, _fig3_batch, _fig3_sweep,
            _needs_pinocchio(_ur5), _needs_pinocchio(_nonideal_cost), _needs_pinocchio(_instruments_cost),
            _needs_pinocchio(_ur5_peer), _needs_pinocchio(_panda),
            _needs_pinocchio(_ur5_batch), _needs_pinocchio(_compare), _process, _startup, _needs_pinocchio(_deploy_step),
            _needs_pinocchio(_rehearsal))


def run_suite(quick: bool = False, log=print) -> dict:
    """Run every benchmark; returns {"machine": ..., "quick": ..., "results": [rows]}.

    A section that raises is reported as one row (value NaN, the error in its note) and
    the suite goes on."""
    rep = 3 if quick else 15
    rows = []
    load_before = _loadavg()
    for section in SECTIONS:
        try:
            section(rows, log, quick, rep if section.__name__ not in ("_ur5", "_panda", "_nonideal_cost",
                                                                            "_instruments_cost")
                    else (3 if quick else 9))
        except Exception as exc:  # noqa: BLE001 - reported, not hidden
            detail = exc.stderr.decode(errors="replace").strip().splitlines()[-1:] if getattr(exc, "stderr", None) \
                else []
            msg = f"{type(exc).__name__}: {exc}" + (f" ({detail[0]})" if detail else "")
            log(f"  section {section.__name__} FAILED: {msg}")
            rows.append(_row(f"section {section.__name__.strip('_')}", float("nan"), "", note=f"FAILED: {msg}"))
    machine = _machine()
    # other work on the machine slows every absolute number (less so the ratios): the
    # 1-minute load average when the suite started (0 on an idle machine)
    machine["load_average_at_start"] = load_before
    return {"machine": machine, "quick": quick, "results": rows}


def _loadavg():
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:  # pragma: no cover - not on every platform
        return None


def _table(report):
    from rich.table import Table
    m = report["machine"]
    t = Table(title=f"hsmc benchmarks on {m['cpu']} ({m['cores']} cores; load average at start "
                    f"{m.get('load_average_at_start')})")
    for col in ("benchmark", "value", "target", "meets", "note"):
        t.add_column(col)
    for r in report["results"]:
        target = "" if r["target"] is None else f"{r['relation']} {r['target']:g} {r['unit']}"
        meets = "" if r["meets"] is None else ("yes" if r["meets"] else "NO")
        t.add_row(r["name"], f"{r['value']:,.4g} {r['unit']}", target, meets, r["note"])
    return t


def _strict(x):
    """NaN is not JSON: null."""
    if isinstance(x, dict):
        return {k: _strict(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_strict(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def main(json_out: bool = False, quick: bool = False) -> dict:
    """``hsmc bench``: run the suite, write benchmarks/results.json, print a table (or JSON)."""
    from rich.console import Console
    stream = sys.stderr if json_out else sys.stdout
    console = Console(stderr=json_out, width=None if stream.isatty() else 160)
    report = run_suite(quick=quick, log=lambda msg: console.print(msg, markup=False))
    out = Path("benchmarks")
    out.mkdir(exist_ok=True)
    text = json.dumps(_strict(report), indent=2)
    (out / "results.json").write_text(text)
    if json_out:
        print(text)
    else:
        console.print(_table(report))
        console.print(f"written: {out / 'results.json'}")
    return report
