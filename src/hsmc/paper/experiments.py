"""The paper's Section IV experiments: scenarios, outputs and the claims checked on them.

``reproduce(figures, out_dir)`` runs each figure's scenarios (configs/fig*_*.toml),
writes ``<out>/<figure>/<run>.csv`` as soon as each run ends, ``<out>/metrics.json``
({figure: {run: metrics}}, rewritten after every run so finished work is never lost),
``<out>/<figure>.png`` in the paper's layout (and ``<figure>_zoom.png``, the errors
after the initial transient) and ``<out>/claims.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .._io import atomic_open
from ..study.metrics import iae, rms
from ..study.scenario import Scenario

__all__ = ["FIGURES", "VARIANTS", "paper_scenario", "variant_scenario", "reproduce", "check_claims", "Claim",
           "transient_table", "write_json"]

#: the zoomed figures show errors from this time on (after the initial transient)
ZOOM_AFTER = 2.0

#: figure -> run names, in the paper's column order (left column first)
FIGURES = {
    "fig1": ("alg1", "alg2"),
    "fig2": ("smc", "asmc", "asmc_gamma100", "alg2"),
    "fig3": ("alg2", "asmc", "alg2_oracle"),
}


def config_path(figure: str, run: str) -> Path:
    """The bundled TOML of ``figure/run`` (also at configs/ in the repository)."""
    return Path(str(resources.files("hsmc") / "configs" / f"{figure}_{run}.toml"))


def paper_scenario(figure: str, run: str) -> Scenario:
    """The bundled scenario of one run of the paper, e.g. ``paper_scenario("fig3", "alg2")``."""
    if figure not in FIGURES or run not in FIGURES[figure]:
        raise KeyError(f"no run {figure}/{run}; known: " + ", ".join(f"{f}/{r}" for f in FIGURES for r in FIGURES[f]))
    return Scenario.from_toml(config_path(figure, run))


def _strict_json(x):
    """NaN and inf are not JSON: they become null (e.g. a peak error after a transient
    that a diverged run never reached)."""
    if isinstance(x, dict):
        return {k: _strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_strict_json(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path, data) -> None:
    """Write strict JSON atomically (a temporary file in the same folder, then rename)."""
    with atomic_open(path, "w") as fh:
        json.dump(_strict_json(data), fh, indent=2, allow_nan=False)


#: mechanism-off and baseline variants run beside the paper's columns (not in its figures):
#: (figure, name) -> (base run or config, overrides).  "no_resets": the hybrid controller
#: with its dwell longer than the run, so the supervisor never checks: adaptive SMC from the
#: same initial controller, the hybrid logic removed.
VARIANTS = {
    ("fig1", "asmc"): ("asmc_theta8", {}),
    ("fig1", "alg1_dwell_1ms"): ("fig1_alg1", {"controller.supervisor.dwell": 0.001}),
    ("fig1", "alg1_judge_estimate"): ("fig1_alg1", {"controller.supervisor.judge": "estimate"}),
    ("fig2", "alg2_no_resets"): ("fig2_alg2", {"controller.supervisor.dwell": 1.0e6}),
    ("fig3", "alg2_no_resets"): ("fig3_alg2", {"controller.supervisor.dwell": 1.0e6}),
}


def variant_scenario(figure: str, name: str) -> Scenario:
    """A run of :data:`VARIANTS`, e.g. ``variant_scenario("fig3", "alg2_no_resets")``."""
    base, over = VARIANTS[(figure, name)]
    sc = Scenario.from_toml(Path(str(resources.files("hsmc") / "configs" / f"{base}.toml")))
    return sc.with_overrides(over) if over else sc


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, and the number we test for it.

    ``paper`` is what the paper says, ``paper_holds`` whether our runs bear it out as
    stated (None where the paper's statement is qualitative only and ``tested`` is its
    reading); ``tested`` is the weaker or quantified claim checked against ``threshold``;
    ``credits`` names the mechanism the claim credits (its test removes it:
    tests/test_paper_claims.py)."""

    figure: str
    paper: str
    tested: str
    value: float
    threshold: float
    relation: str  # "<", "<=", ">=", "=="
    paper_holds: bool | None = None
    credits: str = ""

    @property
    def holds(self) -> bool:
        v, t = self.value, self.threshold
        return {"<": v < t, "<=": v <= t, ">=": v >= t, "==": v == t}[self.relation]

    @property
    def margin(self) -> float | None:
        """How far the tested claim clears its threshold, as a factor (> 1: holds); None for ==."""
        v, t = self.value, self.threshold
        if self.relation == "==":
            return None
        if self.relation == ">=":
            return v / t if t else math.inf
        return t / v if v else math.inf

    # the old name of ``tested``
    @property
    def text(self) -> str:
        return self.tested

    def as_dict(self) -> dict:
        return {"figure": self.figure, "paper_claim": self.paper,
                "paper_claim_holds": self.paper_holds if self.paper_holds is not None else self.holds,
                "paper_claim_quantified_by_us": self.paper_holds is None,
                "tested_claim": self.tested, "value": self.value, "relation": self.relation,
                "threshold": self.threshold, "holds": self.holds, "margin": self.margin, "credits": self.credits}


def check_claims(figure: str, runs: dict) -> list[Claim]:
    """The claims of the paper on one figure's trajectories (docs/reproduction.md); the
    variants of :data:`VARIANTS` are used where present in ``runs``."""
    c = []
    if figure == "fig1":
        a1, a2 = runs["alg1"], runs["alg2"]
        c.append(Claim(figure, "Algorithm 2's transient is faster than Algorithm 1's",
                       "IAE over [0, 8) s: Algorithm 2 / Algorithm 1 < 1", iae(a2, 0, 8) / iae(a1, 0, 8), 1.0, "<",
                       credits="Algorithm 1's search through the family, one dwell per candidate"))
        c.append(Claim(figure, "Algorithm 1 ends on i* = 37", "Algorithm 1 final candidate == 37",
                       float(a1.candidate[-1]), 37.0, "==", credits="resets (pre-routed search)"))
        c.append(Claim(figure, "Algorithm 2 ends on i* = 37", "Algorithm 2 final candidate == 37",
                       float(a2.candidate[-1]), 37.0, "==", credits="resets (instantaneous choice)"))
        c.append(Claim(figure, "Algorithm 1 stops switching once it reaches i*",
                       "Algorithm 1 switches <= i* + 5 = 42", float(len(a1.switches)), 42.0, "<=",
                       credits="judging each candidate by its own law (judge = candidate)"))
        if "asmc" in runs:
            c.append(Claim(figure, "the hybrid controller improves the transient over adaptive SMC (the method's aim)",
                           "IAE over [0, 8) s: Algorithm 2 / adaptive SMC (same gains) < 1",
                           iae(a2, 0, 8) / iae(runs["asmc"], 0, 8), 1.0, "<", credits="resets (instantaneous choice)"))
    elif figure == "fig2":
        r = {k: rms(v, 10, 40) for k, v in runs.items()}
        c.append(Claim(figure, "Algorithm 2 tracks better than single-model adaptive SMC",
                       "RMS error [10, 40) s: adaptive SMC (Gamma 10) / Algorithm 2 >= 3", r["asmc"] / r["alg2"], 3.0,
                       ">=", credits="resets"))
        if "alg2_no_resets" in r:
            c.append(Claim(figure, "the resets, not the adaptation, make Algorithm 2 track better",
                           "RMS error [10, 40) s: Algorithm 2 without resets / Algorithm 2 >= 3",
                           r["alg2_no_resets"] / r["alg2"], 3.0, ">=", credits="resets"))
        c.append(Claim(figure, "Algorithm 2 tracks better than adaptive SMC with learning gains ten times larger",
                       "RMS error [10, 40) s: Algorithm 2 / adaptive SMC (Gamma 100) <= 2",
                       r["alg2"] / r["asmc_gamma100"], 2.0, "<=", paper_holds=bool(r["alg2"] < r["asmc_gamma100"]),
                       credits="resets"))
    elif figure == "fig3":
        a, h = runs["asmc"], runs["alg2"]
        c.append(Claim(figure, "after a payload change Algorithm 2 tracks far better than adaptive SMC",
                       "RMS error [16, 30) s: adaptive SMC / Algorithm 2 >= 10", rms(a, 16, 30) / rms(h, 16, 30), 10.0,
                       ">=", credits="resets"))
        c.append(Claim(figure, "after a payload change Algorithm 2 tracks far better than adaptive SMC",
                       "RMS error [34, 40) s: adaptive SMC / Algorithm 2 >= 10", rms(a, 34, 40) / rms(h, 34, 40), 10.0,
                       ">=", credits="resets"))
        c.append(Claim(figure, "Algorithm 2 identifies the final plant theta = (2, 2)",
                       "Algorithm 2 final candidate == 25", float(h.candidate[-1]), 25.0, "==", credits="resets"))
        if "alg2_no_resets" in runs:
            nr = runs["alg2_no_resets"]
            c.append(Claim(figure, "the resets, not the adaptation, make Algorithm 2 track better",
                           "RMS error [16, 30) s: Algorithm 2 without resets / Algorithm 2 >= 10",
                           rms(nr, 16, 30) / rms(h, 16, 30), 10.0, ">=", credits="resets"))
    return c


def transient_table(runs_fig1: dict) -> list[dict]:
    """IAE over [0, 2) and [0, 8) s of adaptive SMC, Algorithm 1 (also with a 1 ms dwell) and
    Algorithm 2 on Fig. 1's plant: where the transients differ, and why."""
    rows = []
    for name, label in (("asmc", "adaptive SMC (Gamma 10)"), ("alg1", "Algorithm 1 (dwell 30 ms)"),
                        ("alg1_dwell_1ms", "Algorithm 1 (dwell 1 ms)"), ("alg2", "Algorithm 2 (dwell 30 ms)")):
        if name in runs_fig1:
            tr = runs_fig1[name]
            rows.append({"run": name, "label": label, "iae_0_2": iae(tr, 0, 2), "iae_0_8": iae(tr, 0, 8),
                         "resets": len(tr.switches), "final_candidate": int(tr.candidate[-1])})
    return rows


def reproduce(figures, out_dir, progress=None) -> dict:
    """Run the figures' scenarios and write every output; returns
    {"metrics": {figure: {run: metrics}}, "claims": [claim dicts], "trajectories": {...}}."""
    from ..sim.plots import plot_paper_figure, plot_tracking, save_figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics_path = out / "metrics.json"
    metrics: dict = {}
    claims: list = []
    trajectories: dict = {}
    for figure in figures:
        (out / figure).mkdir(exist_ok=True)
        runs = {}
        for run in FIGURES[figure]:
            sc = paper_scenario(figure, run)
            traj = sc.run(raise_on_divergence=False)
            traj.write_csv(out / figure / f"{run}.csv")
            m = sc.metrics(traj)
            m["switch_log"] = traj.switch_table()
            metrics.setdefault(figure, {})[run] = m
            write_json(metrics_path, metrics)
            runs[run] = traj
            if progress is not None:
                progress(figure, run, m)
        save_figure(plot_paper_figure(runs, title=f"{figure}: " + ", ".join(runs)), out / f"{figure}.png")
        save_figure(plot_paper_figure(runs, title=f"{figure}: errors after the initial transient",
                                      zoom_after=ZOOM_AFTER), out / f"{figure}_zoom.png")
        if figure == "fig3":  # the paper's Fig. 3 shows desired vs actual positions and torques
            save_figure(plot_tracking(runs, title="fig3: desired (dashed) and actual (solid) positions"),
                        out / "fig3_tracking.png")
        variants = {}
        for (fig, name) in VARIANTS:  # the baselines and mechanism-off runs behind the claims
            if fig != figure:
                continue
            sc = variant_scenario(fig, name)
            traj = sc.run(raise_on_divergence=False)
            traj.write_csv(out / figure / f"{name}.csv")
            m = sc.metrics(traj)
            m["switch_log"] = traj.switch_table()
            metrics.setdefault(f"{figure}_variants", {})[name] = m
            write_json(metrics_path, metrics)
            variants[name] = traj
            if progress is not None:
                progress(figure, name, m)
        claims += [cl.as_dict() for cl in check_claims(figure, {**runs, **variants})]
        write_json(out / "claims.json", claims)
        if figure == "fig1":
            write_json(out / "transient.json", transient_table({**runs, **variants}))
        trajectories[figure] = {**runs, **variants}
    return {"metrics": metrics, "claims": claims, "trajectories": trajectories}
