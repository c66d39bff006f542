"""Trajectory: every logged signal of one closed-loop run, and its CSV or Parquet form.

One row per control sample t_k: q, q̇ are the plant state at t_k, tau the torque held
from t_k to t_{k+1}, theta the plant's true parameters at t_k, theta_hat the estimate
that produced tau, candidate the index in the loop (1-based; 0 = none), and
V = S^T M(q) S / 2 with the true M (eq. 3).

Files are written in chunks of :data:`CHUNK_ROWS` rows by a :class:`TrajectoryWriter`
(CSV or Parquet, atomic): writing needs one chunk's memory, whatever the run's length,
and a writer can take a run's trajectory piece by piece.  :func:`output_size` estimates
a file's size before the run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .._io import atomic_open
from ..control.controllers import SwitchRecord

__all__ = ["Trajectory", "csv_columns", "TrajectoryWriter", "output_size", "envelope_bucket", "FORMATS",
           "CHUNK_ROWS"]

_SIGNALS = ("q", "dq", "q_des", "dq_des", "ddq_des", "e", "s", "tau")
#: every per-sample array of a Trajectory but t
_SAMPLED = _SIGNALS + ("theta_hat", "theta", "candidate", "V")
#: rows formatted or converted at a time when a trajectory is written
CHUNK_ROWS = 16384
#: the file formats of a trajectory, and their bytes per value for :func:`output_size`: a
#: CSV value is ``%.10g`` and a comma (10-14 bytes measured on the shipped configs); a
#: Parquet value at most its 8 float64 bytes (compression only shrinks it)
FORMATS = {"csv": 14, "parquet": 8}
_CSV_BLOCK = 1024  # rows per formatting operation


def csv_columns(n: int, p: int, param_names=None, extras=()) -> list[str]:
    """t, q{j}, dq{j}, q_des{j}, dq_des{j}, ddq_des{j}, e{j}, s{j}, tau{j},
    theta_hat{k}, theta{k}, candidate, V (j = 1..n, k = 1..p); with ``param_names`` the
    parameter columns are theta_hat_{name}, theta_{name} (e.g. theta_payload_mass); then
    {name}{j} for each of ``extras`` (the non-idealities' signals: tau_applied, tau_friction,
    q_meas, dq_meas; ``sim.nonideal``)."""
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
    cols += ["candidate", "V"]
    for name in extras:
        cols += [f"{name}{j}" for j in range(1, n + 1)]
    return cols


def output_size(n: int, p: int, samples: int, fmt: str = "csv", extras=()) -> int:
    """About how many bytes the trajectory file of a run of ``samples`` control samples
    (n joints, p parameters, the extra signals ``extras``) takes: samples x columns x bytes
    per value (:data:`FORMATS`)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return int(samples) * len(csv_columns(n, p, extras=extras)) * FORMATS[fmt]


def envelope_bucket(rows: int, max_rows: int) -> int:
    """Samples per bucket of :meth:`Trajectory.decimated`'s envelope of ``rows`` samples."""
    return -(-int(rows) // (int(max_rows) // 2))


def sample_range(start: float, stop: float, period: float, rows: int) -> tuple[int, int]:
    """Rows [i0, i1) of the samples t_k = k ``period``, k < ``rows``, with start <= t < stop."""
    n = int(rows)
    i0 = int(np.clip(np.ceil(start / period - 1e-9), 0, n)) if np.isfinite(start) else (0 if start < 0 else n)
    i1 = int(np.clip(np.ceil(stop / period - 1e-9), 0, n)) if np.isfinite(stop) else (n if stop > 0 else 0)
    return i0, max(i0, i1)


class TrajectoryWriter:
    """Writes trajectory rows to ``path`` (CSV or Parquet, by ``fmt``) chunk by chunk::

        with TrajectoryWriter("run.csv", traj.columns()) as w:
            w.write(traj)            # or several trajectories, one after the other (segments)

    The memory it needs is one chunk's (:data:`CHUNK_ROWS` rows), not the file's.  The file
    appears at ``path`` only when the writer closes without an error (a temporary file
    beside it is renamed), so an interrupted write never leaves a half-written file.  The
    CSV is byte for byte the one :meth:`Trajectory.write_csv` always wrote (a header row,
    ``%.10g``, the candidate as an integer); the Parquet file has the same columns (float64,
    the candidate int64), one row group per chunk."""

    def __init__(self, path, columns: list[str], fmt: str = "csv", chunk_rows: int = CHUNK_ROWS):
        if fmt not in FORMATS:
            raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {', '.join(FORMATS)}")
        if int(chunk_rows) < 1:
            raise ValueError(f"chunk_rows must be >= 1 (got {chunk_rows})")
        self.path, self.columns, self.fmt, self.chunk_rows = os.fspath(path), list(columns), fmt, int(chunk_rows)
        self.rows = 0
        self._cand = self.columns.index("candidate")
        self._ctx = self._fh = self._pq = None

    def __enter__(self):
        self._ctx = atomic_open(self.path, "w" if self.fmt == "csv" else "wb")
        self._fh = self._ctx.__enter__()
        if self.fmt == "csv":
            self._fh.write(",".join(self.columns) + "\n")
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq
            self._schema = pa.schema([(c, pa.int64() if i == self._cand else pa.float64())
                                      for i, c in enumerate(self.columns)])
            self._pq = pq.ParquetWriter(self._fh, self._schema)
        return self

    def write(self, traj: "Trajectory") -> None:
        """Append every row of ``traj`` (whose columns must be this writer's), a chunk at a time."""
        if traj.columns() != self.columns:
            raise ValueError("this trajectory's columns differ from the writer's")
        for i in range(0, traj.t.size, self.chunk_rows):
            self.write_rows(traj.table(slice(i, min(i + self.chunk_rows, traj.t.size))))

    def write_rows(self, rows: np.ndarray) -> None:
        """Append rows (a 2-D float array with this writer's columns)."""
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != len(self.columns):
            raise ValueError(f"rows must be k x {len(self.columns)} (got shape {rows.shape})")
        if self.fmt == "csv":
            # numpy.savetxt's text (each row ``fmt % tuple(row)``), formatted _CSV_BLOCK rows per
            # % operation instead of one: the same bytes, without a Python call per row
            fmt = ["%.10g"] * len(self.columns)
            fmt[self._cand] = "%d"
            line = ",".join(fmt) + "\n"
            for i in range(0, rows.shape[0], _CSV_BLOCK):
                block = rows[i:i + _CSV_BLOCK]
                self._fh.write((line * block.shape[0]) % tuple(block.ravel().tolist()))
        else:
            import pyarrow as pa
            arrays = [pa.array(rows[:, i].astype(np.int64) if i == self._cand else rows[:, i])
                      for i in range(rows.shape[1])]
            self._pq.write_table(pa.Table.from_arrays(arrays, schema=self._schema))
        self.rows += rows.shape[0]

    def __exit__(self, *exc):
        try:
            if self._pq is not None:
                self._pq.close()
        finally:
            self._ctx.__exit__(*exc)
        return False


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
    #: per-sample signals of the non-idealities where they act (``sim.nonideal``): name -> N x n
    #: (tau_applied: the actuator's mean output over the period; tau_friction: the plant's
    #: friction torque, mean; q_meas, dq_meas: what the controller measured)
    extras: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def p(self) -> int:
        return self.theta.shape[1]

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    def table(self, rows: slice | None = None) -> np.ndarray:
        """All signals as one float array with the columns of :func:`csv_columns` (only
        ``rows``, a slice of the samples, if given)."""
        r = slice(None) if rows is None else rows
        parts = [self.t[r, None]] + [getattr(self, name)[r] for name in _SIGNALS]
        parts += [self.theta_hat[r], self.theta[r], self.candidate[r, None].astype(float), self.V[r, None]]
        parts += [self.extras[name][r] for name in self.extras]
        return np.hstack(parts)

    def columns(self) -> list[str]:
        """The CSV's column names (parameters by name when ``param_names`` is set)."""
        return csv_columns(self.n, self.p, self.param_names, tuple(self.extras))

    def plot(self, **kw):
        """The run's figure (``hsmc.sim.plots.plot_run``): errors per joint, torques, the
        uncertain parameters' estimate against the truth, the candidate and the resets."""
        from .plots import plot_run  # plots.py does not import this module: no import circle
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

    def write_csv(self, path, chunk_rows: int = CHUNK_ROWS) -> None:
        """Write the CSV (header row, one row per control step) atomically, in chunks
        (:class:`TrajectoryWriter`: the memory of one chunk, not of the whole table)."""
        self.write(path, "csv", chunk_rows)

    def write_parquet(self, path, chunk_rows: int = CHUNK_ROWS) -> None:
        """Write the CSV's columns as Parquet (float64, the candidate int64), atomically, in
        chunks (needs pyarrow: ``hsmc[dataframe]``)."""
        self.write(path, "parquet", chunk_rows)

    def write(self, path, fmt: str = "csv", chunk_rows: int = CHUNK_ROWS) -> None:
        """Write the trajectory as ``fmt`` ("csv" or "parquet"), see :class:`TrajectoryWriter`."""
        with TrajectoryWriter(path, self.columns(), fmt, chunk_rows) as w:
            w.write(self)

    @classmethod
    def concatenate(cls, pieces) -> "Trajectory":
        """One trajectory from consecutive pieces of a run (``simulate_segments``,
        ``simulate_fast_segments``): their rows and switches in order, the last piece's
        status and message, the first's labels."""
        pieces = list(pieces)
        if not pieces:
            raise ValueError("Trajectory.concatenate needs at least one piece")
        first, last = pieces[0], pieces[-1]
        if len(pieces) == 1:
            return first
        d = {name: np.concatenate([getattr(x, name) for x in pieces])
             for name in ("t",) + _SAMPLED}
        extras = {name: np.concatenate([x.extras[name] for x in pieces]) for name in first.extras}
        return cls(**d, switches=[r for x in pieces for r in x.switches], status=last.status, message=last.message,
                   path=first.path, period=first.period, param_names=first.param_names,
                   joint_names=first.joint_names, event_times=list(first.event_times), title=first.title,
                   extras=extras)

    def decimated(self, max_rows: int) -> "Trajectory":
        """A lighter trajectory for plots: at most ``max_rows`` rows, each pair of rows the
        minimum and the maximum of every signal over one bucket of consecutive samples (at
        the bucket's first and middle times), so a dense plot keeps its envelope (chattering
        torques, spikes) where a plain stride would alias it.  The switches, events and
        labels are kept; ``self`` if it is short enough.  Not for metrics."""
        rows = self.t.size
        if max_rows < 2:
            raise ValueError(f"max_rows must be >= 2 (got {max_rows})")
        if rows <= max_rows:
            return self
        return self.envelope(envelope_bucket(rows, max_rows))

    def envelope(self, bucket: int) -> "Trajectory":
        """Two rows (minimum, maximum of every signal) per ``bucket`` consecutive samples, as
        :meth:`decimated`; the envelopes of consecutive pieces whose lengths are multiples
        of ``bucket`` (but the last) are the whole run's envelope, piece by piece."""
        rows, k = self.t.size, int(bucket)
        if k < 1:
            raise ValueError(f"bucket must be >= 1 samples (got {bucket})")
        starts = np.arange(0, rows, k)
        t = np.repeat(self.t[starts], 2)
        t[1::2] = self.t[np.minimum(starts + k // 2, rows - 1)]

        def env(a):
            a = np.asarray(a)
            out = np.empty((2 * starts.size,) + a.shape[1:], dtype=a.dtype)
            if starts.size:
                out[0::2] = np.minimum.reduceat(a, starts, axis=0)
                out[1::2] = np.maximum.reduceat(a, starts, axis=0)
            return out

        d = {name: env(getattr(self, name)) for name in _SAMPLED}
        return Trajectory(t=t, **d, switches=list(self.switches), status=self.status, message=self.message,
                          path=self.path, period=self.period, param_names=self.param_names,
                          joint_names=self.joint_names, event_times=list(self.event_times), title=self.title,
                          extras={name: env(a) for name, a in self.extras.items()})

    def switch_table(self) -> list[dict]:
        """The switch log as a list of dicts (time, from, to and the deciding values)."""
        return [r._asdict() for r in self.switches]

    def window(self, start: float, stop: float) -> np.ndarray:
        """Boolean mask of the samples with start <= t < stop."""
        return (self.t >= start - 1e-12) & (self.t < stop - 1e-12)

    def window_slice(self, start: float, stop: float) -> slice:
        """The samples with start <= t < stop as a slice (t_k = k T is uniform)."""
        return slice(*sample_range(start, stop, self.period, self.t.size))
