"""Performance metrics of a trajectory (pure functions of the logged samples).

Definitions (T the control period, e_kj the error of joint j at sample k):

* ``rms_error`` = sqrt(mean_{k,j} e_kj^2) over the whole run (and per joint, per window);
* ``peak_error`` = max_{k,j} |e_kj| over t >= ``transient`` (after the initial transient);
* ``iae`` = sum_{k,j} |e_kj| T (integral of absolute error, all joints);
* ``control_effort`` = mean_k tau_k^T tau_k;
* ``chattering`` = sum_{k,j} |tau_{k+1,j} - tau_kj| / duration (total variation per second);
* ``peak_torque`` = max_{k,j} |tau_kj|;
* ``switches`` = number of changes of the candidate index, ``resets`` = estimator resets
  (a reset to the candidate already in the loop counts as a reset, not a switch).
"""

from __future__ import annotations

import numpy as np

from .results import Trajectory

__all__ = ["compute_metrics", "rms", "iae"]


def rms(traj: Trajectory, start: float = 0.0, stop: float = np.inf) -> float:
    """RMS tracking error over start <= t < stop, all joints."""
    m = traj.window(start, stop)
    return float(np.sqrt(np.mean(traj.e[m] ** 2))) if m.any() else float("nan")


def iae(traj: Trajectory, start: float = 0.0, stop: float = np.inf) -> float:
    """Integral of |e| over start <= t < stop, summed over joints."""
    m = traj.window(start, stop)
    return float(np.sum(np.abs(traj.e[m])) * traj.period)


def _window(traj, start, stop):
    m = traj.window(start, stop)
    e = traj.e[m]
    return {
        "start": float(start), "stop": float(stop),
        "rms_error": rms(traj, start, stop),
        "rms_error_per_joint": (np.sqrt(np.mean(e ** 2, axis=0)).tolist() if m.any() else []),
        "iae": iae(traj, start, stop),
        "peak_error": float(np.max(np.abs(e))) if m.any() else float("nan"),
    }


def compute_metrics(traj: Trajectory, transient: float = 2.0, windows: dict | None = None) -> dict:
    """All metrics of the module docstring as a JSON-ready dict; ``windows`` maps a name
    to (start, stop) in seconds."""
    T = traj.period
    duration = traj.t.size * T
    e, tau = traj.e, traj.tau
    after = traj.t >= transient - 1e-12
    cand = traj.candidate
    out = {
        "status": traj.status,
        "diverged": traj.diverged,
        "path": traj.path,
        "duration": float(duration),
        "rms_error": rms(traj),
        "rms_error_per_joint": np.sqrt(np.mean(e ** 2, axis=0)).tolist(),
        "peak_error": float(np.max(np.abs(e[after]))) if after.any() else float("nan"),
        "transient": float(transient),
        "iae": iae(traj),
        "iae_per_joint": (np.sum(np.abs(e), axis=0) * T).tolist(),
        "control_effort": float(np.mean(np.sum(tau ** 2, axis=1))),
        "chattering": float(np.sum(np.abs(np.diff(tau, axis=0))) / duration),
        "chattering_per_joint": (np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / duration).tolist(),
        "peak_torque": float(np.max(np.abs(tau))),
        "peak_torque_per_joint": np.max(np.abs(tau), axis=0).tolist(),
        "switches": int(np.count_nonzero(np.diff(cand))),
        "resets": len(traj.switches),
        "final_candidate": int(cand[-1]) if cand.size else 0,
        "final_theta_hat": traj.theta_hat[-1].tolist() if cand.size else [],
        "windows": {name: _window(traj, a, b) for name, (a, b) in (windows or {}).items()},
    }
    if traj.diverged:
        out["message"] = traj.message
    return out
