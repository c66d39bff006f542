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

__all__ = ["FIGURES", "paper_scenario", "reproduce", "check_claims", "Claim", "write_json"]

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


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims as a number compared with a threshold."""

    figure: str
    text: str
    value: float
    threshold: float
    relation: str  # "<", "<=", ">=", "=="

    @property
    def holds(self) -> bool:
        v, t = self.value, self.threshold
        return {"<": v < t, "<=": v <= t, ">=": v >= t, "==": v == t}[self.relation]

    def as_dict(self) -> dict:
        return {"figure": self.figure, "claim": self.text, "value": self.value, "relation": self.relation,
                "threshold": self.threshold, "holds": self.holds}


def check_claims(figure: str, runs: dict) -> list[Claim]:
    """The claims of the paper on one figure's trajectories (docs/reproduction.md)."""
    c = []
    if figure == "fig1":
        a1, a2 = runs["alg1"], runs["alg2"]
        c.append(Claim(figure, "IAE over [0, 8) s: Algorithm 2 / Algorithm 1", iae(a2, 0, 8) / iae(a1, 0, 8), 1.0, "<"))
        c.append(Claim(figure, "Algorithm 1 final candidate (i* = 37)", float(a1.candidate[-1]), 37.0, "=="))
        c.append(Claim(figure, "Algorithm 2 final candidate (i* = 37)", float(a2.candidate[-1]), 37.0, "=="))
        c.append(Claim(figure, "Algorithm 1 switches (at most i* + 5 = 42)", float(len(a1.switches)), 42.0, "<="))
    elif figure == "fig2":
        r = {k: rms(v, 10, 40) for k, v in runs.items()}
        c.append(Claim(figure, "RMS error [10, 40) s: SMC (theta_hat = 0) / Algorithm 2", r["smc"] / r["alg2"], 100.0, ">="))
        c.append(Claim(figure, "RMS error [10, 40) s: adaptive SMC (Gamma 10) / Algorithm 2", r["asmc"] / r["alg2"], 3.0, ">="))
        c.append(Claim(figure, "RMS error [10, 40) s: Algorithm 2 / adaptive SMC (Gamma 100)",
                       r["alg2"] / r["asmc_gamma100"], 2.0, "<="))
    elif figure == "fig3":
        a, h = runs["asmc"], runs["alg2"]
        c.append(Claim(figure, "RMS error [16, 30) s: adaptive SMC / Algorithm 2", rms(a, 16, 30) / rms(h, 16, 30), 10.0, ">="))
        c.append(Claim(figure, "RMS error [34, 40) s: adaptive SMC / Algorithm 2", rms(a, 34, 40) / rms(h, 34, 40), 10.0, ">="))
        c.append(Claim(figure, "Algorithm 2 final candidate (theta = (2, 2) is 25)", float(h.candidate[-1]), 25.0, "=="))
    return c


def reproduce(figures, out_dir, progress=None) -> dict:
    """Run the figures' scenarios and write every output; returns
    {"metrics": {figure: {run: metrics}}, "claims": [claim dicts], "trajectories": {...}}."""
    from ..study.plots import plot_paper_figure, plot_tracking, save_figure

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
        claims += [cl.as_dict() for cl in check_claims(figure, runs)]
        write_json(out / "claims.json", claims)
        trajectories[figure] = runs
    return {"metrics": metrics, "claims": claims, "trajectories": trajectories}
