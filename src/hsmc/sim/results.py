"""Trajectory: every logged signal of one closed-loop run, and its CSV form.

One row per control sample t_k: q, q̇ are the plant state at t_k, tau the torque held
from t_k to t_{k+1}, theta the plant's true parameters at t_k, theta_hat the estimate
that produced tau, candidate the index in the loop (1-based; 0 = none), and
V = S^T M(q) S / 2 with the true M (eq. 3).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .._io import atomic_open
from ..control.controllers import SwitchRecord

__all__ = ["Trajectory", "csv_columns"]

_SIGNALS = ("q", "dq", "q_des", "dq_des", "ddq_des", "e", "s", "tau")


def csv_columns(n: int, p: int, param_names=None) -> list[str]:
    """t, q{j}, dq{j}, q_des{j}, dq_des{j}, ddq_des{j}, e{j}, s{j}, tau{j},
    theta_hat{k}, theta{k}, candidate, V (j = 1..n, k = 1..p); with ``param_names`` the
    parameter columns are theta_hat_{name}, theta_{name} (e.g. theta_payload_mass)."""
    cols = ["t"]
    for name in _SIGNALS:
        cols += [f"{name}{j}" for j in range(1, n + 1)]
    if param_names is not None and len(param_names) != p:
        raise ValueError(f"param_names must have {p} entries (got {len(param_names)})")
    for name in ("theta_hat", "theta"):
        if param_names is None:
            cols += [f"{name}{k}" for k in range(1, p + 1)]
        else:
            cols += [f"{name}_{k}" for k in param_names]
    return cols + ["candidate", "V"]


@dataclass
class Trajectory:
    """Logged signals (row k = control sample k) and the run's outcome.

    ``status`` is "ok" or "diverged" (then ``message`` names the time and the state and
    the arrays hold the samples computed up to then).  ``path`` says which simulation
    path produced it: "fast" (compiled loop) or "general" (Python objects).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_des: np.ndarray
    dq_des: np.ndarray
    ddq_des: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    theta_hat: np.ndarray
    theta: np.ndarray
    candidate: np.ndarray
    V: np.ndarray
    switches: list[SwitchRecord] = field(default_factory=list)
    status: str = "ok"
    message: str = ""
    path: str = "general"
    period: float = 0.001
    #: what each parameter is (e.g. ["payload_mass"]); None: theta1..thetap
    param_names: list[str] | None = None
    #: the joints' names (e.g. the URDF's); None: 1..n
    joint_names: list[str] | None = None
    #: times of the plant's parameter jumps (markers in plots)
    event_times: list[float] = field(default_factory=list)
    #: a one-line description of the run (plot titles)
    title: str = ""

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def p(self) -> int:
        return self.theta.shape[1]

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    def table(self) -> np.ndarray:
        """All signals as one float array with the columns of :func:`csv_columns`."""
        parts = [self.t[:, None]] + [getattr(self, name) for name in _SIGNALS]
        parts += [self.theta_hat, self.theta, self.candidate[:, None].astype(float), self.V[:, None]]
        return np.hstack(parts)

    def columns(self) -> list[str]:
        """The CSV's column names (parameters by name when ``param_names`` is set)."""
        return csv_columns(self.n, self.p, self.param_names)

    def plot(self, **kw):
        """The run's figure (``hsmc.study.plots.plot_run``): errors per joint, torques, the
        uncertain parameters' estimate against the truth, the candidate and the resets."""
        from ..study.plots import plot_run  # plotting is a study concern; results stay free of it
        return plot_run(self, **kw)

    def to_dataframe(self):
        """A pandas DataFrame with the CSV's columns (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - pandas ships with the extras
            raise ImportError("Trajectory.to_dataframe needs pandas: pip install 'hsmc[dataframe]'") from exc
        df = pd.DataFrame(self.table(), columns=self.columns())
        df["candidate"] = self.candidate.astype(np.int64)
        return df

    def write_csv(self, path) -> None:
        """Write the CSV (header row, one row per control step) atomically."""
        path = os.fspath(path)
        cols = self.columns()
        cand = cols.index("candidate")
        fmt = ["%.10g"] * len(cols)
        fmt[cand] = "%d"
        with atomic_open(path, "w") as fh:
            np.savetxt(fh, self.table(), delimiter=",", header=",".join(cols), comments="", fmt=fmt)

    def switch_table(self) -> list[dict]:
        """The switch log as a list of dicts (time, from, to and the deciding values)."""
        return [r._asdict() for r in self.switches]

    def window(self, start: float, stop: float) -> np.ndarray:
        """Boolean mask of the samples with start <= t < stop."""
        return (self.t >= start - 1e-12) & (self.t < stop - 1e-12)

    def window_slice(self, start: float, stop: float) -> slice:
        """The samples with start <= t < stop as a slice (t_k = k T is uniform)."""
        n = self.t.size
        i0 = int(np.clip(np.ceil(start / self.period - 1e-9), 0, n)) if np.isfinite(start) else (0 if start < 0 else n)
        i1 = int(np.clip(np.ceil(stop / self.period - 1e-9), 0, n)) if np.isfinite(stop) else (n if stop > 0 else 0)
        return slice(i0, max(i0, i1))
