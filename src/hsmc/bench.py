"""The benchmark suite (``hsmc bench``, ``make bench``): speed as ratios within one run.

Everything is measured in this one process, one after the other, so the ratios compare
like with like on a noisy machine; times are medians of repeated runs after a warm-up
(compilation excluded; the compile cache is on disk).  Results go to
``benchmarks/results.json`` (the folder is created in the working directory) and a table.

Targets (issue #4): Fig. 3 fast run <= 10 ms (4000x real time); >= 100x python-control
and >= 20x solve_ivp on the same adaptive-SMC loop; 1681 candidates <= 3x the cost of 41;
>= 300 runs/s over 1000 runs on all cores; ``hsmc run configs/fig3.toml`` < 3 s as a
whole process with a warm cache.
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

__all__ = ["run_suite", "main"]


def _median_time(fn, repeat):
    fn()  # warm-up (compilation, caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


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
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "platform": platform.platform(), "date": time.strftime("%Y-%m-%d %H:%M")}


def _row(name, value, unit, target=None, relation=None, note=""):
    meets = None
    if target is not None:
        meets = bool(value <= target) if relation == "<=" else bool(value >= target)
    return {"name": name, "value": float(value), "unit": unit, "target": target, "relation": relation,
            "meets": meets, "note": note}


def run_suite(quick: bool = False, log=print) -> dict:
    """Run every benchmark; returns {"machine": ..., "quick": ..., "results": [rows]}."""
    from .paper import peers
    from .study.batch import run_batch
    from .paper.experiments import config_path, paper_scenario

    rep = 3 if quick else 15
    rows = []
    fig3 = paper_scenario("fig3", "alg2")
    log("fig3 (Algorithm 2, measured, 41 candidates): fast vs general path ...")
    t_fast = _median_time(lambda: fig3.run(path="fast"), rep)
    t_gen = _median_time(lambda: fig3.run(path="general"), 1 if quick else 3)
    rows.append(_row("fig3_alg2 fast path, one 40 s run", t_fast * 1e3, "ms", 10.0, "<=",
                     f"{40.0 / t_fast:,.0f}x real time"))
    rows.append(_row("fig3_alg2 general path, one 40 s run", t_gen * 1e3, "ms"))
    rows.append(_row("fast vs general path", t_gen / t_fast, "x"))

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

    log("cost vs candidate count ...")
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

    n_batch = 200 if quick else 1000
    log(f"batch: {n_batch} runs of fig3 with random theta in [0.5, 10]^2 on {os.cpu_count()} cores ...")
    rng = np.random.default_rng(2024)
    scs = [fig3.with_overrides({"plant.theta": rng.uniform(0.5, 10.0, 2).tolist()}) for _ in range(n_batch)]
    results = []
    t_batch = _median_time(lambda: results.append(run_batch(scs)), 1 if quick else 3)
    res = results[-1]
    rows.append(_row(f"batch throughput ({n_batch} runs, {os.cpu_count()} threads)", n_batch / t_batch, "runs/s",
                     300.0, ">=", f"median of {len(results) - 1}; {sum(m['diverged'] for m in res.metrics)} diverged"))
    t0 = time.perf_counter()
    run_batch(scs[:100], workers=1)
    rows.append(_row("batch throughput, 1 thread (100 runs)", 100 / (time.perf_counter() - t0), "runs/s"))

    log("hsmc run configs/fig3.toml as a whole process ...")
    cfg = str(config_path("fig3", "alg2"))

    def process():
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run([sys.executable, "-m", "hsmc.cli", "run", cfg, "--out", tmp], check=True,
                           stdout=subprocess.DEVNULL)
    t_proc = _median_time(process, 1 if quick else 3)
    rows.append(_row("`hsmc run configs/fig3.toml` process, warm cache", t_proc, "s", 3.0, "<="))
    return {"machine": _machine(), "quick": quick, "results": rows}


def _table(report):
    from rich.table import Table
    t = Table(title=f"hsmc benchmarks on {report['machine']['cpu']} ({report['machine']['cores']} cores)")
    for col in ("benchmark", "value", "target", "meets", "note"):
        t.add_column(col)
    for r in report["results"]:
        target = "" if r["target"] is None else f"{r['relation']} {r['target']:g} {r['unit']}"
        meets = "" if r["meets"] is None else ("yes" if r["meets"] else "NO")
        t.add_row(r["name"], f"{r['value']:,.4g} {r['unit']}", target, meets, r["note"])
    return t


def main(json_out: bool = False, quick: bool = False) -> dict:
    """``hsmc bench``: run the suite, write benchmarks/results.json, print a table (or JSON)."""
    from rich.console import Console
    stream = sys.stderr if json_out else sys.stdout
    console = Console(stderr=json_out, width=None if stream.isatty() else 120)
    report = run_suite(quick=quick, log=lambda msg: console.print(msg, markup=False))
    out = Path("benchmarks")
    out.mkdir(exist_ok=True)
    (out / "results.json").write_text(json.dumps(report, indent=2))
    if json_out:
        print(json.dumps(report, indent=2))
    else:
        console.print(_table(report))
        console.print(f"written: {out / 'results.json'}")
    return report
