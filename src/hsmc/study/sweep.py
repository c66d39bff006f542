"""Monte Carlo sweeps: seeded random variations of one scenario, run as a batch.

A variation is a dotted config key and a distribution, ``"plant.theta=uniform:0.5:10"``
or ``"plant.q0=normal:2:0.1"``; a vector key gets one independent draw per element.
``monte_carlo(base, variations, runs, seed)`` returns the scenarios (validated, in order,
the same for the same seed, so a checkpointed sweep resumes exactly) and
``summarize(metrics)`` the statistics of the headline metrics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ConfigError

__all__ = ["Variation", "parse_variation", "monte_carlo", "summarize", "SUMMARY_METRICS"]

SUMMARY_METRICS = ("rms_error", "peak_error", "iae", "control_effort", "chattering", "peak_torque", "switches")


@dataclass(frozen=True)
class Variation:
    """``key`` drawn from ``dist`` ("uniform": a, b = low, high; "normal": a, b = mean, std)."""

    key: str
    dist: str
    a: float
    b: float

    def draw(self, rng, like):
        shape = np.shape(like)
        if self.dist == "uniform":
            x = rng.uniform(self.a, self.b, size=shape)
        else:
            x = rng.normal(self.a, self.b, size=shape)
        return x.tolist() if shape else float(x)


def parse_variation(text: str) -> Variation:
    """``KEY=uniform:LOW:HIGH`` or ``KEY=normal:MEAN:STD`` (ConfigError naming the problem)."""
    if "=" not in text:
        raise ConfigError("--vary", f"expected KEY=DIST:A:B, got {text!r}")
    key, spec = text.split("=", 1)
    parts = spec.split(":")
    if len(parts) != 3 or parts[0] not in ("uniform", "normal"):
        raise ConfigError("--vary", f"expected uniform:LOW:HIGH or normal:MEAN:STD for {key}, got {spec!r}")
    try:
        a, b = float(parts[1]), float(parts[2])
    except ValueError:
        raise ConfigError("--vary", f"{key}: the distribution's parameters must be numbers (got {spec!r})") from None
    if not (np.isfinite(a) and np.isfinite(b)) or (parts[0] == "uniform" and not a < b) or (
            parts[0] == "normal" and not b >= 0):
        raise ConfigError("--vary", f"{key}: needs LOW < HIGH (uniform) or STD >= 0 (normal), got {spec!r}")
    return Variation(key.strip(), parts[0], a, b)


def _get(data, key):
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(key, "no such key to vary")
        node = node[part]
    return node


def monte_carlo(base, variations, runs: int, seed: int = 0) -> list:
    """``runs`` scenarios: ``base`` with every variation drawn anew per run, from
    ``numpy.random.default_rng(seed)`` (draws in run order, variation order)."""
    if runs < 1:
        raise ConfigError("--runs", f"must be >= 1 (got {runs})")
    data = base.to_dict()
    current = {v.key: _get(data, v.key) for v in variations}
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        overrides = {v.key: v.draw(rng, current[v.key]) for v in variations}
        out.append(base.with_overrides(overrides))
    return out


def summarize(metrics: list) -> dict:
    """Count, diverged runs, and mean / std / 5-50-95 % quantiles of the headline metrics
    over the runs that did not diverge."""
    ok = [m for m in metrics if not m["diverged"]]
    summary = {"runs": len(metrics), "diverged": len(metrics) - len(ok), "metrics": {}}
    for key in SUMMARY_METRICS:
        vals = np.array([m[key] for m in ok if m.get(key) is not None], dtype=float)
        vals = vals[np.isfinite(vals)]
        if vals.size:
            q5, q50, q95 = np.quantile(vals, [0.05, 0.5, 0.95])
            summary["metrics"][key] = {"mean": float(vals.mean()), "std": float(vals.std()), "q05": float(q5),
                                       "median": float(q50), "q95": float(q95)}
    return summary
