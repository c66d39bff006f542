"""Performance metrics of a trajectory (pure functions of the logged samples).

Definitions (T the control period, e_kj the error of joint j at sample k):

* ``rms_error`` = sqrt(mean_{k,j} e_kj^2) over the whole run (and per joint, per window);
* ``peak_error`` = max_{k,j} |e_kj| over t >= ``transient`` (after the initial transient);
* ``iae`` = sum_{k,j} |e_kj| T (integral of absolute error, all joints);
* ``control_effort`` = mean_k tau_k^T tau_k;
* ``chattering`` = sum_{k,j} |tau_{k+1,j} - tau_kj| / duration (total variation per second);
* ``peak_torque`` = max_{k,j} |tau_kj|;
* ``switches`` = number of changes of the candidate index, ``resets`` = estimator resets
  (a reset to the candidate already in the loop counts as a reset, not a switch);
* with the robot's joint limits (``limits``: lower, upper, velocity, effort, inf where a
  joint has none; a URDF arm's ``robot.limits``), ``limit_violations``: the samples at
  which some joint is beyond its position limits (q = e + q_d), its velocity limit (when
  q̇ is logged; else null) or its effort limit (the applied torque), each in all and per
  joint.

Windows (``windows``, :func:`rms`, :func:`iae`) cover the samples with start <= t < stop.
Each window has ``rms_error`` (and per joint), ``iae``, ``peak_error`` (max |e|), and the
torque's ``control_effort`` (mean tau^T tau over the window's m samples), ``chattering``
(the total variation of tau between consecutive samples both in the window, per second
of window, m T) and ``peak_torque`` (max |tau|).
A window with no samples (start = stop, or wholly after the end of the run, e.g. of a
diverged or shortened run) has NaN for every metric, ``rms_error``, ``iae`` and
``peak_error`` alike (null in JSON): there is nothing to measure, and 0 would read as a
perfect run.  A reversed window (start > stop) or a NaN bound is a ValueError naming it.
"""

from __future__ import annotations

import numpy as np

from ..sim.results import Trajectory, sample_range
from . import _metrics as K

__all__ = ["compute_metrics", "MetricsAccumulator", "rms", "iae"]

_NO_END = np.iinfo(np.int64).max // 2  # rows: more than any run has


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


def compute_metrics(traj: Trajectory, transient: float = 2.0, windows: dict | None = None, limits=None) -> dict:
    """All metrics of the module docstring as a JSON-ready dict; ``windows`` maps a name
    to (start, stop) in seconds; ``limits`` the robot's joint limits (or None)."""
    acc = MetricsAccumulator(traj.period, traj.e.shape[1], transient, windows, limits)
    acc.add(traj)
    return acc.result()


class MetricsAccumulator:
    """The metrics of a run given piece by piece (a long run streamed to disk, see
    ``Scenario.stream``)::

        acc = MetricsAccumulator(period, n, transient, windows)
        for piece in pieces:          # consecutive rows of one run, in order
            acc.add(piece)
        acc.result()                  # what compute_metrics gives on the whole run

    The sums run over the rows in order whatever the pieces, so the result is
    :func:`compute_metrics` of the joined run to the bit.  It holds n x (5 + 2 windows)
    numbers, whatever the run's length."""

    def __init__(self, period: float, n: int, transient: float = 2.0, windows: dict | None = None, limits=None):
        self.period, self.n, self.transient = float(period), int(n), float(transient)
        self.windows = dict(windows or {})
        for name, (a, b) in self.windows.items():
            if np.isnan(a) or np.isnan(b) or a > b:
                raise ValueError(f"metrics window {name!r}: needs start <= stop (got [{a:g}, {b:g}))")
        self._win = np.array([self._rows(a, b) for a, b in self.windows.values()],
                             dtype=np.int64).reshape(len(self.windows), 2)
        self._i_after = self._rows(transient, np.inf)[0]
        self._joint, self._scalar, self._win_sums = K.new_sums(self.n, len(self.windows))
        self._resets, self._last = 0, None
        # per window: sum tau^T tau, sum_j |tau_k - tau_{k-1}| (both rows in the window), max |tau|
        self._wtau = np.zeros((len(self.windows), 3))
        self._last_tau = None
        self._limits = None
        if limits is not None:
            self._limits = tuple(np.broadcast_to(np.asarray(getattr(limits, f), float), (self.n,))
                                 for f in ("lower", "upper", "velocity", "effort"))
            self._viol = {k: np.zeros(self.n, np.int64) for k in ("position", "velocity", "torque")}
            self._viol_any = {k: 0 for k in self._viol}
            self._dq_seen = True

    def _rows(self, start: float, stop: float) -> tuple[int, int]:
        """Run rows [i0, i1) with start <= t < stop (``Trajectory.window_slice``'s rule, for
        a run whose length is not known yet)."""
        return sample_range(start, stop, self.period, _NO_END)

    def add(self, piece: Trajectory) -> None:
        """Add the next rows of the run (a piece starting where the last one ended)."""
        if piece.e.shape[1:] != (self.n,):
            raise ValueError(f"the piece has {piece.e.shape[1:]} error columns, the accumulator n = {self.n}")
        self._add_window_torques(np.asarray(piece.tau, dtype=np.float64), int(self._scalar[K.ROWS]))
        K.trajectory_sums(np.ascontiguousarray(piece.e), np.ascontiguousarray(piece.tau),
                          np.ascontiguousarray(piece.candidate), int(self._scalar[K.ROWS]), self._i_after,
                          self._win, self._joint, self._scalar, self._win_sums)
        self._resets += len(piece.switches)
        if self._limits is not None:
            self._add_violations(piece)
        if piece.t.size or self._last is None:
            self._last = piece

    def _add_window_torques(self, tau, k0: int) -> None:
        """The windows' torque sums over run rows k0 .. k0 + len(tau) - 1, each added row by
        row in order (element-wise operations and a sequential cumsum), so that any split of
        the run into pieces gives the same bits."""
        rows = tau.shape[0]
        if not rows or not len(self.windows):
            self._last_tau = tau[-1].copy() if rows else self._last_tau
            return
        spans = [(max(int(a), k0) - k0, min(int(b), k0 + rows) - k0) for a, b in self._win]
        live = [(i0, i1) for i0, i1 in spans if i1 > i0]
        if not live:
            self._last_tau = tau[-1].copy()
            return
        # the rows some window covers, with the row before them (the first step's previous row)
        lo, hi = min(i0 for i0, _ in live), max(i1 for _, i1 in live)
        t = tau[lo:hi]
        before = tau[lo - 1:lo] if lo > 0 else (tau[:1] if self._last_tau is None else self._last_tau[None, :])
        prev = np.vstack([before, t[:-1]])
        sq, step, peak = t[:, 0] * t[:, 0], np.zeros(hi - lo), np.abs(t[:, 0])
        step += np.abs(t[:, 0] - prev[:, 0])
        for j in range(1, tau.shape[1]):
            sq += t[:, j] * t[:, j]
            step += np.abs(t[:, j] - prev[:, j])
            peak = np.maximum(peak, np.abs(t[:, j]))
        for w, (a, b) in enumerate(self._win):
            i0, i1 = spans[w]
            if i1 <= i0:
                continue
            acc = self._wtau[w]
            acc[0] = np.cumsum(np.concatenate(([acc[0]], sq[i0 - lo:i1 - lo])))[-1]
            j0 = max(i0, int(a) - k0 + 1)  # a step counts when its previous row is in the window too
            if i1 > j0:
                acc[1] = np.cumsum(np.concatenate(([acc[1]], step[j0 - lo:i1 - lo])))[-1]
            acc[2] = max(acc[2], float(peak[i0 - lo:i1 - lo].max()))
        self._last_tau = tau[-1].copy()

    def _add_violations(self, piece: Trajectory) -> None:
        lo, hi, vmax, effort = self._limits
        rows = piece.e.shape[0]
        q = piece.q if piece.q.shape[0] == rows else (piece.e + piece.q_des if piece.q_des.shape[0] == rows else None)
        checks = {"torque": np.abs(piece.tau) > effort}
        if q is not None:
            checks["position"] = (q < lo) | (q > hi)
        if piece.dq.shape[0] == rows:
            checks["velocity"] = np.abs(piece.dq) > vmax
        elif rows:
            self._dq_seen = False
        for k, bad in checks.items():
            self._viol[k] += bad.sum(axis=0)
            self._viol_any[k] += int(bad.any(axis=1).sum())

    def result(self) -> dict:
        """The metrics (:func:`compute_metrics`'s dict) of the rows added so far."""
        if self._last is None:
            raise ValueError("MetricsAccumulator.result: no piece was added")
        last, T, n = self._last, self.period, self.n
        rows = int(self._scalar[K.ROWS])
        duration = rows * T
        e2, ab, dtau, peak_tau = (self._joint[i] for i in (K.E2, K.AB, K.DTAU, K.PEAK_TAU))
        nan = float("nan")
        out = {
            "status": last.status,
            "diverged": last.diverged,
            "path": last.path,
            "duration": float(duration),
            "rms_error": float(np.sqrt(e2.sum() / (rows * n))) if rows else nan,
            "rms_error_per_joint": np.sqrt(e2 / rows).tolist() if rows else [],
            "peak_error": float(self._scalar[K.PEAK_AFTER]) if self._i_after < rows else nan,
            "transient": self.transient,
            "iae": float(ab.sum() * T),
            "iae_per_joint": (ab * T).tolist(),
            "control_effort": float(self._scalar[K.EFFORT] / rows) if rows else nan,
            "chattering": float(dtau.sum() / duration),
            "chattering_per_joint": (dtau / duration).tolist(),
            "peak_torque": float(peak_tau.max()),
            "peak_torque_per_joint": peak_tau.tolist(),
            "switches": int(self._scalar[K.CHANGES]),
            "resets": self._resets,
            "final_candidate": int(last.candidate[-1]) if rows else 0,
            "final_theta_hat": last.theta_hat[-1].tolist() if rows else [],
            "windows": {},
        }
        for w, (name, (a, b)) in enumerate(self.windows.items()):
            m = min(self._win[w, 1], rows) - min(self._win[w, 0], rows)
            ws = self._win_sums[w]
            out["windows"][name] = {
                "start": float(a), "stop": float(b),
                "rms_error": float(np.sqrt(ws[:n].sum() / (m * n))) if m else nan,
                "rms_error_per_joint": np.sqrt(ws[:n] / m).tolist() if m else [],
                "iae": float(ws[n:2 * n].sum() * T) if m else nan,
                "peak_error": float(ws[2 * n]) if m else nan,
                "control_effort": float(self._wtau[w, 0] / m) if m else nan,
                "chattering": float(self._wtau[w, 1] / (m * T)) if m else nan,
                "peak_torque": float(self._wtau[w, 2]) if m else nan,
            }
        if self._limits is not None:
            out["limit_violations"] = {
                k: (None if k == "velocity" and not self._dq_seen else
                    {"samples": self._viol_any[k], "per_joint": self._viol[k].tolist()})
                for k in self._viol}
        if last.diverged:
            out["message"] = last.message
        return out
