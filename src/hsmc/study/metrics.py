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

Windows (``windows``, :func:`rms`, :func:`iae`) cover the samples with start <= t < stop.
A window with no samples (start = stop, or wholly after the end of the run, e.g. of a
diverged or shortened run) has NaN for every metric, ``rms_error``, ``iae`` and
``peak_error`` alike (null in JSON): there is nothing to measure, and 0 would read as a
perfect run.  A reversed window (start > stop) or a NaN bound is a ValueError naming it.
"""

from __future__ import annotations

import numpy as np

from ..sim.results import Trajectory
from . import _metrics as K

__all__ = ["compute_metrics", "rms", "iae"]


def rms(traj: Trajectory, start: float = 0.0, stop: float = np.inf) -> float:
    """RMS tracking error over start <= t < stop, all joints (the ``windows`` metric).

    NaN when the window holds no sample (start = stop, or after the end of the run), as
    :func:`iae`; ValueError when start > stop."""
    return compute_metrics(traj, windows={"w": (start, stop)})["windows"]["w"]["rms_error"]


def iae(traj: Trajectory, start: float = 0.0, stop: float = np.inf) -> float:
    """Integral of |e| over start <= t < stop, summed over joints (the ``windows`` metric).

    NaN when the window holds no sample (start = stop, or after the end of the run), as
    :func:`rms` (not 0: an empty window measured nothing); ValueError when start > stop."""
    return compute_metrics(traj, windows={"w": (start, stop)})["windows"]["w"]["iae"]


def compute_metrics(traj: Trajectory, transient: float = 2.0, windows: dict | None = None) -> dict:
    """All metrics of the module docstring as a JSON-ready dict; ``windows`` maps a name
    to (start, stop) in seconds."""
    T = traj.period
    rows, n = traj.e.shape
    duration = rows * T
    windows = dict(windows or {})
    for name, (a, b) in windows.items():
        if np.isnan(a) or np.isnan(b) or a > b:
            raise ValueError(f"metrics window {name!r}: needs start <= stop (got [{a:g}, {b:g}))")
    slices = [traj.window_slice(a, b) for a, b in windows.values()]
    win = np.array([[sl.start, sl.stop] for sl in slices], dtype=np.int64).reshape(len(slices), 2)
    e2_w, abs_w, peak_w = np.empty((len(slices), n)), np.empty((len(slices), n)), np.empty(len(slices))
    i_after = traj.window_slice(transient, np.inf).start
    e2, ab, peak_after, effort, dtau, peak_tau, switches = K.trajectory_sums(
        np.ascontiguousarray(traj.e), np.ascontiguousarray(traj.tau), np.ascontiguousarray(traj.candidate),
        i_after, win, e2_w, abs_w, peak_w)
    nan = float("nan")
    out = {
        "status": traj.status,
        "diverged": traj.diverged,
        "path": traj.path,
        "duration": float(duration),
        "rms_error": float(np.sqrt(e2.sum() / (rows * n))) if rows else nan,
        "rms_error_per_joint": np.sqrt(e2 / rows).tolist() if rows else [],
        "peak_error": float(peak_after) if i_after < rows else nan,
        "transient": float(transient),
        "iae": float(ab.sum() * T),
        "iae_per_joint": (ab * T).tolist(),
        "control_effort": float(effort / rows) if rows else nan,
        "chattering": float(dtau.sum() / duration),
        "chattering_per_joint": (dtau / duration).tolist(),
        "peak_torque": float(peak_tau.max()),
        "peak_torque_per_joint": peak_tau.tolist(),
        "switches": int(switches),
        "resets": len(traj.switches),
        "final_candidate": int(traj.candidate[-1]) if rows else 0,
        "final_theta_hat": traj.theta_hat[-1].tolist() if rows else [],
        "windows": {},
    }
    for w, (name, (a, b)) in enumerate(windows.items()):
        m = win[w, 1] - win[w, 0]
        out["windows"][name] = {
            "start": float(a), "stop": float(b),
            "rms_error": float(np.sqrt(e2_w[w].sum() / (m * n))) if m else nan,
            "rms_error_per_joint": np.sqrt(e2_w[w] / m).tolist() if m else [],
            "iae": float(abs_w[w].sum() * T) if m else nan,
            "peak_error": float(peak_w[w]) if m else nan,
        }
    if traj.diverged:
        out["message"] = traj.message
    return out
