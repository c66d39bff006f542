"""How far the Fig. 2 and Fig. 3 claims of the measured criterion hold: over the settings
the paper leaves open, and under sensor noise (docs/reproduction.md).

Contract:

1. :func:`sensitivity` runs a configuration of Fig. 3 (default ``fig3_alg2_reeval``) over
   the full grid :data:`GRID_AXES` (every combination; the RK4 step follows the control
   period) through the batch path, beside adaptive SMC with the same gains at each control
   period, and checks the Fig. 3 claims at every point: RMS error of adaptive SMC over
   that of Algorithm 2 >= 10 on [16, 30) and on [34, 40) s, final candidate 25.  Margins
   are ratio / 10 (> 1: holds) and, for the final candidate, minus its distance in
   candidates from 25 (0: holds).
2. :func:`noise_study` runs Algorithm 2 with the measured criterion (the configs of
   :data:`NOISE_RUNS`) and adaptive SMC with the same gains, both seeing the same seeded
   sensor noise, over ``seeds`` seeds at each level of :data:`NOISE_LEVELS`, in Figs. 2 and
   3, and checks: the RMS ratio adaptive SMC / Algorithm 2 >= 1 over each claim window,
   for the mean over seeds and for the worst seed; chattering (total variation of the
   torque per second) at most 1.05x adaptive SMC's for the worst seed; at most 10 resets
   per 40 s run (every reset counts, re-resets to the candidate in the loop included).
3. Both return plain dicts (JSON-ready: ``rows``, ``claims``, ``summary``) with every
   number; :func:`write_sensitivity` and :func:`write_noise` write them (JSON, CSV, PNG)
   atomically.  Plots take the results and return a Figure.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from importlib import resources
from pathlib import Path

import numpy as np

from .._io import atomic_open
from ..study.batch import run_batch
from ..study.scenario import Scenario

__all__ = ["GRID_AXES", "GRID_CONFIGS", "NOISE_LEVELS", "NOISE_RUNS", "sensitivity", "noise_study",
           "plot_margins", "plot_noise", "write_sensitivity", "write_noise"]

#: the settings the paper leaves open, and the values of the grid
GRID_AXES = {
    "controller.criterion.forgetting": (0.2, 0.5, 1.0, 2.0, 5.0),
    "controller.criterion.filter_bandwidth": (5.0, 10.0, 20.0, 50.0),
    "controller.criterion.regularization": (1e-4, 1e-2, 1.0),
    "controller.supervisor.dwell": (0.01, 0.03, 0.1),
    "simulation.control_period": (0.0005, 0.001, 0.002),
}
#: the configurations the grid is run on: tuned without noise, and for sensor noise
GRID_CONFIGS = ("fig3_alg2_reeval", "fig3_alg2_robust")
#: (sigma_q rad, sigma_dq rad/s)
NOISE_LEVELS = ((1e-3, 1e-2), (3e-3, 5e-2))
#: figure -> (Algorithm 2 config, adaptive SMC config, claim windows)
NOISE_RUNS = {
    "fig2": ("fig2_alg2_robust", "fig2_asmc", ("after_10s",)),
    "fig3": ("fig3_alg2_robust", "fig3_asmc", ("between_jumps", "after_second_jump")),
}
GRID_WINDOWS = ("between_jumps", "after_second_jump")
FINAL_CANDIDATE = 25
RATIO = 10.0
CHATTER_TOLERANCE = 1.05
MAX_RESETS = 10


def _scenario(name: str) -> Scenario:
    return Scenario.from_toml(Path(str(resources.files("hsmc") / "configs" / f"{name}.toml")))


def _short(key: str) -> str:
    return key.rsplit(".", 1)[-1]


def _timing(period: float) -> dict:
    return {"simulation.control_period": float(period), "simulation.dt": float(period)}


def _check(res, what: str) -> None:
    bad = [(i, e) for i, (s, e) in enumerate(zip(res.statuses, res.errors)) if s != "ok"]
    if bad:
        i, e = bad[0]
        raise RuntimeError(f"{what}: {len(bad)} run(s) did not finish (first: run {i}: {e or 'diverged'})")


def sensitivity(config: str = "fig3_alg2_reeval", axes: dict | None = None, workers: int | None = None,
                progress=None) -> dict:
    """The Fig. 3 claims at every point of the grid ``axes`` (default :data:`GRID_AXES`)."""
    axes = dict(GRID_AXES if axes is None else axes)
    keys = list(axes)
    points = [dict(zip(keys, vals)) for vals in itertools.product(*(axes[k] for k in keys))]
    base, asmc = _scenario(config), _scenario("fig3_asmc")
    nominal = float(base.config.simulation.control_period)

    def over(pt):
        o = {k: v for k, v in pt.items() if k != "simulation.control_period"}
        return {**o, **_timing(pt.get("simulation.control_period", nominal))}

    periods = sorted({over(pt)["simulation.control_period"] for pt in points})
    scenarios = [base.with_overrides(over(pt)) for pt in points] + [asmc.with_overrides(_timing(p)) for p in periods]
    res = run_batch(scenarios, workers=workers, progress=progress)
    _check(res, f"sensitivity grid of {config}")
    ref = {p: res.metrics[len(points) + i] for i, p in enumerate(periods)}
    rows = []
    for pt, m in zip(points, res.metrics):
        a = ref[over(pt)["simulation.control_period"]]
        row = {_short(k): v for k, v in pt.items()}
        for w in GRID_WINDOWS:
            row[f"ratio_{w}"] = a["windows"][w]["rms_error"] / m["windows"][w]["rms_error"]
        row["final_candidate"] = m["final_candidate"]
        row["resets"] = m["resets"]
        for w in GRID_WINDOWS:
            row[f"margin_{w}"] = row[f"ratio_{w}"] / RATIO
        row["margin_final"] = -abs(row["final_candidate"] - FINAL_CANDIDATE)
        row["holds"] = bool(all(row[f"margin_{w}"] >= 1.0 for w in GRID_WINDOWS) and row["margin_final"] == 0)
        rows.append(row)
    claims = [{"claim": f"RMS error {w}: adaptive SMC / Algorithm 2 >= {RATIO:g}", "margin": f"margin_{w}",
               "threshold": 1.0} for w in GRID_WINDOWS]
    claims.append({"claim": f"final candidate == {FINAL_CANDIDATE}", "margin": "margin_final", "threshold": 0.0})
    summary = {"points": len(rows), "hold": sum(r["holds"] for r in rows)}
    for c in claims:
        vals = [r[c["margin"]] for r in rows]
        worst = int(np.argmin(vals))
        c["hold"] = sum(v >= c["threshold"] for v in vals)
        c["worst_margin"] = float(vals[worst])
        c["worst_at"] = {_short(k): rows[worst][_short(k)] for k in keys}
    summary["failing"] = [{_short(k): r[_short(k)] for k in keys} for r in rows if not r["holds"]]
    return {"config": config, "axes": {_short(k): list(v) for k, v in axes.items()}, "keys": keys,
            "claims": claims, "rows": rows, "summary": summary, "holds": summary["hold"] == summary["points"]}


def noise_study(seeds: int = 20, levels=NOISE_LEVELS, figures=("fig2", "fig3"), workers: int | None = None,
                progress=None) -> dict:
    """Algorithm 2 with the measured criterion against adaptive SMC under sensor noise."""
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer (got {seeds!r})")
    cases, scenarios = [], []
    for fig in figures:
        h_name, a_name, _ = NOISE_RUNS[fig]
        h, a = _scenario(h_name), _scenario(a_name)
        for sq, sdq in levels:
            for seed in range(seeds):
                ov = {"simulation.noise.q": float(sq), "simulation.noise.dq": float(sdq), "simulation.noise.seed": seed}
                cases.append((fig, float(sq), float(sdq), seed))
                scenarios += [h.with_overrides(ov), a.with_overrides(ov)]
    res = run_batch(scenarios, workers=workers, progress=progress)
    _check(res, "noise study")
    rows = []
    for i, (fig, sq, sdq, seed) in enumerate(cases):
        mh, ma = res.metrics[2 * i], res.metrics[2 * i + 1]
        row = {"figure": fig, "sigma_q": sq, "sigma_dq": sdq, "seed": seed}
        for w in NOISE_RUNS[fig][2]:
            row[f"rms_{w}"] = mh["windows"][w]["rms_error"]
            row[f"rms_{w}_asmc"] = ma["windows"][w]["rms_error"]
            row[f"ratio_{w}"] = ma["windows"][w]["rms_error"] / mh["windows"][w]["rms_error"]
        row["chattering_ratio"] = mh["chattering"] / ma["chattering"]
        row["resets"] = mh["resets"]
        row["candidate_changes"] = mh["switches"]
        row["final_candidate"] = mh["final_candidate"]
        rows.append(row)
    claims = []
    for fig in figures:
        for sq, sdq in levels:
            sel = [r for r in rows if r["figure"] == fig and r["sigma_q"] == sq and r["sigma_dq"] == sdq]
            lv = {"figure": fig, "sigma_q": float(sq), "sigma_dq": float(sdq), "seeds": len(sel)}
            for w in NOISE_RUNS[fig][2]:
                r = np.array([x[f"ratio_{w}"] for x in sel])
                claims.append({**lv, "claim": f"RMS error {w}: adaptive SMC / Algorithm 2 >= 1, mean over seeds",
                               "value": float(r.mean()), "threshold": 1.0, "holds": bool(r.mean() >= 1.0)})
                claims.append({**lv, "claim": f"RMS error {w}: adaptive SMC / Algorithm 2 >= 1, worst seed",
                               "value": float(r.min()), "threshold": 1.0, "holds": bool(r.min() >= 1.0)})
            ch = max(x["chattering_ratio"] for x in sel)
            claims.append({**lv, "claim": f"chattering: Algorithm 2 / adaptive SMC <= {CHATTER_TOLERANCE:g}, worst seed",
                           "value": float(ch), "threshold": CHATTER_TOLERANCE, "holds": bool(ch <= CHATTER_TOLERANCE)})
            rs = max(x["resets"] for x in sel)
            claims.append({**lv, "claim": f"resets per run <= {MAX_RESETS}, worst seed", "value": float(rs),
                           "threshold": float(MAX_RESETS), "holds": bool(rs <= MAX_RESETS)})
    return {"configs": {f: NOISE_RUNS[f][:2] for f in figures}, "levels": [list(x) for x in levels],
            "seeds": seeds, "rows": rows, "claims": claims, "holds": all(c["holds"] for c in claims)}


# ---- pictures ----


def plot_margins(grid: dict, claim: int = 0):
    """Corner plot of one claim's margin over each pair of axes (the worst point over the
    other axes in each cell): ``grid`` from :func:`sensitivity`.  Returns a Figure."""
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.figure import Figure

    c = grid["claims"][claim]
    names = list(grid["axes"])
    k = len(names)
    ratio = c["threshold"] > 0
    vals = np.array([r[c["margin"]] for r in grid["rows"]], float)
    shown = np.log10(np.maximum(vals, 1e-12)) if ratio else vals
    lo, hi = float(np.min(shown)), float(np.max(shown))
    centre = 0.0
    norm = TwoSlopeNorm(vcenter=centre, vmin=min(lo, centre - 1e-9), vmax=max(hi, centre + 1e-9))
    fig = Figure(figsize=(2.6 * (k - 1) + 1.5, 2.4 * (k - 1)), layout="constrained")
    axs = fig.subplots(k - 1, k - 1, squeeze=False)
    im = None
    for i in range(1, k):
        for j in range(k - 1):
            ax = axs[i - 1, j]
            if j >= i:
                ax.set_axis_off()
                continue
            xi, yi = grid["axes"][names[j]], grid["axes"][names[i]]
            cell = np.full((len(yi), len(xi)), np.inf)
            for r, v in zip(grid["rows"], shown):
                a, b = yi.index(r[names[i]]), xi.index(r[names[j]])
                cell[a, b] = min(cell[a, b], v)
            im = ax.imshow(cell, origin="lower", cmap="RdBu", norm=norm, aspect="auto")
            for a in range(len(yi)):
                for b in range(len(xi)):
                    txt = f"{10 ** cell[a, b]:.2g}" if ratio else f"{cell[a, b]:g}"
                    ax.text(b, a, txt, ha="center", va="center", fontsize=6)
            ax.set_xticks(range(len(xi)), [f"{x:g}" for x in xi], fontsize=6)
            ax.set_yticks(range(len(yi)), [f"{y:g}" for y in yi], fontsize=6)
            if i == k - 1:
                ax.set_xlabel(names[j], fontsize=7)
            if j == 0:
                ax.set_ylabel(names[i], fontsize=7)
    if im is not None:
        cb = fig.colorbar(im, ax=axs, shrink=0.6)
        cb.set_label("log10 margin (> 0 holds)" if ratio else "candidates from 25 (0 holds)")
    fig.suptitle(f"{grid['config']}: {c['claim']} (worst over the other settings), "
                 f"holds at {c['hold']} of {grid['summary']['points']}", fontsize=9)
    return fig


def plot_noise(study: dict):
    """RMS ratio adaptive SMC / Algorithm 2 per seed, per figure, window and noise level
    (``study`` from :func:`noise_study`).  Returns a Figure."""
    from matplotlib.figure import Figure

    figs = list(study["configs"])
    fig = Figure(figsize=(4.0 * len(figs), 3.2), layout="constrained")
    axs = fig.subplots(1, len(figs), squeeze=False)[0]
    for ax, f in zip(axs, figs):
        for w in NOISE_RUNS[f][2]:
            for sq, sdq in study["levels"]:
                sel = [r for r in study["rows"] if r["figure"] == f and r["sigma_q"] == sq and r["sigma_dq"] == sdq]
                ax.plot([r["seed"] for r in sel], [r[f"ratio_{w}"] for r in sel], "o-", ms=3,
                        label=f"{w}, sigma = ({sq:g}, {sdq:g})")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel("noise seed")
        ax.set_ylabel("RMS error: adaptive SMC / Algorithm 2")
        ax.set_title(f"{f}: {study['configs'][f][0]}", fontsize=9)
        ax.legend(fontsize=6)
    return fig


# ---- files ----


def _csv_text(rows: list) -> str:
    buf = io.StringIO()
    if rows:
        names = list(dict.fromkeys(k for r in rows for k in r))  # every column, first-seen order
        w = csv.DictWriter(buf, fieldnames=names, restval="", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})
    return buf.getvalue()


def write_sensitivity(grid: dict, out_dir) -> list:
    """``sensitivity_<config>.json``, ``.csv`` and one ``sensitivity_<config>_<n>.png`` per claim."""
    from ..sim.plots import save_figure
    from .experiments import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = out / f"sensitivity_{grid['config']}"
    write_json(stem.with_suffix(".json"), grid)
    with atomic_open(stem.with_suffix(".csv"), "w") as fh:
        fh.write(_csv_text(grid["rows"]))
    written = [stem.with_suffix(".json"), stem.with_suffix(".csv")]
    for i, c in enumerate(grid["claims"]):
        p = out / f"sensitivity_{grid['config']}_{c['margin'].removeprefix('margin_')}.png"
        save_figure(plot_margins(grid, i), p)
        written.append(p)
    return written


def write_noise(study: dict, out_dir) -> list:
    """``noise.json``, ``noise.csv`` and ``noise.png``."""
    from ..sim.plots import save_figure
    from .experiments import write_json

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "noise.json", study)
    with atomic_open(out / "noise.csv", "w") as fh:
        fh.write(_csv_text(study["rows"]))
    save_figure(plot_noise(study), out / "noise.png")
    return [out / "noise.json", out / "noise.csv", out / "noise.png"]
