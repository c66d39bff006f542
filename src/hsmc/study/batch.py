"""Batches: many scenarios that differ in values, in parallel over the machine's cores.

``run_batch(scenarios)`` runs each scenario (fast path where it applies) on a pool of
threads, one per core by default: the compiled loop releases the GIL (``nogil``), so the
threads really run in parallel, with no process start-up and no pickling.  The
reference is sampled once per distinct (reference, timing) pair and shared.

Results come back in input order, metrics for every run and trajectories on request;
a run that diverges is reported (``status`` "diverged") rather than raised, and so is a
run that fails (``status`` "error", with the message), so one bad point of a sweep does
not lose the others.  Runs are handed to the pool a few at a time, so a ``stop`` event
(or Ctrl-C) ends the batch within about one run's time.  While the pool runs, Ctrl-C does
not raise KeyboardInterrupt wherever the main thread happens to be: it sets the stop, the
runs under way end, and KeyboardInterrupt is raised after the pool has closed
(:func:`_ctrl_c_stops`).

A checkpoint file (JSON lines, one strict-JSON record per run, each appended with one
``write``) makes a batch resumable: a torn, undecodable or incomplete line (a crash
while writing) is reported, dropped and its run recomputed.  A Dask client spreads the
runs over a cluster.

Each run has a stable id, :func:`run_id`: a hash of its resolved config (and of the bytes
of a sampled reference file).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import itertools
import json
import math
import os
import signal
import threading
import warnings
from dataclasses import dataclass, field
from collections.abc import Iterator
from contextlib import contextmanager
from types import MappingProxyType

from ..sim import compiled as fastpath
from ..sim.simulator import simulate

__all__ = ["run_batch", "BatchResult", "scenario_key", "run_id", "strict_json", "read_checkpoint", "checkpoint_records",
           "write_checkpoint_parquet"]

STATUSES = ("ok", "diverged", "error")
_TEXT_COLUMNS = ("run_id", "status", "error")


def strict_json(x):
    """``x`` with NaN and infinities as None and numpy values as Python ones (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): strict_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [strict_json(v) for v in x]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if hasattr(x, "item") and hasattr(x, "dtype"):  # numpy scalar / 0-d array
        return strict_json(x.tolist())
    return x


def _error_metrics(message: str) -> dict:
    return {"status": "error", "diverged": False, "error": message}


#: what ``run_batch(hold=False)`` keeps of a run that ended without an error: one shared,
#: read-only entry per outcome, so a long sweep's memory does not grow with its runs
_SLIM = {(status, diverged): MappingProxyType({"status": status, "diverged": diverged})
         for status in ("ok", "diverged") for diverged in (False, True)}


_NO_VALUES = MappingProxyType({})  # the drawn values that hold=False does not keep


def _slim(m: dict):
    """The outcome of a run's metrics: status, diverged and error (the rest is in the checkpoint)."""
    status, diverged, error = m.get("status", "ok"), bool(m.get("diverged")), m.get("error")
    if error is None and (status, diverged) in _SLIM:
        return _SLIM[status, diverged]
    return {"status": status, "diverged": diverged, "error": error}


@dataclass
class BatchResult:
    """``metrics[i]`` is the metrics dict of ``scenarios[i]``; ``trajectories[i]`` too when kept.

    ``ids[i]`` is the run's :func:`run_id`, ``drawn[i]`` the values its sweep drew (a
    flat ``{"plant.theta.0": ...}`` dict, empty for a plain batch), ``statuses[i]`` "ok",
    "diverged" or "error" (``errors[i]`` the message of an error), or None for a run not
    done because the batch was stopped (``interrupted``)."""

    metrics: list
    trajectories: list | None = None
    paths: list = field(default_factory=list)
    resumed: int = 0  # runs taken from the checkpoint instead of simulated
    ids: list = field(default_factory=list)
    drawn: list = field(default_factory=list)
    interrupted: bool = False

    def __len__(self) -> int:
        return len(self.metrics)

    @property
    def statuses(self) -> list:
        return [None if m is None else m.get("status", "ok") for m in self.metrics]

    @property
    def errors(self) -> list:
        return [None if m is None else m.get("error") for m in self.metrics]

    @property
    def done(self) -> int:
        return sum(m is not None for m in self.metrics)

    def column(self, key: str) -> list:
        """One metric across the batch, e.g. ``result.column("rms_error")`` (None where absent)."""
        return [None if m is None else m.get(key) for m in self.metrics]

    def table(self) -> dict:
        """The results table as ``{column: list}``, one row per finished run, in run order:
        ``run_id``, ``status``, ``error``, ``x.<key>`` per drawn value, ``m.<name>`` per
        scalar metric and ``m.windows.<window>.<metric>`` per window metric."""
        rows = [i for i, m in enumerate(self.metrics) if m is not None]
        rows = [(self.ids[i] if i < len(self.ids) else None, self.metrics[i],
                 self.drawn[i] if i < len(self.drawn) else {}) for i in rows]
        return _table_columns(rows)

    def to_dataframe(self):
        """The results :meth:`table` as a pandas DataFrame (needs pandas)."""
        import pandas as pd
        cols = self.table()
        return pd.DataFrame({k: pd.Series(v, dtype=object if k in _TEXT_COLUMNS else _pandas_dtype(v))
                             for k, v in cols.items()}, columns=list(cols))

    def to_arrow(self):
        """The results :meth:`table` as a pyarrow Table with explicit column types (str for
        run_id, status, error and text values, int64, float64 or bool otherwise)."""
        import pyarrow as pa
        cols = self.table()
        return pa.table({k: pa.array(v, type=pa.string() if k in _TEXT_COLUMNS else _arrow_type(pa, v))
                         for k, v in cols.items()})

    def to_parquet(self, path) -> None:
        """Write the results table as Parquet, atomically (needs pyarrow: ``hsmc[dataframe]``)."""
        import pyarrow.parquet as pq
        from .._io import atomic_open
        table = self.to_arrow()
        with atomic_open(path, "wb") as fh:
            pq.write_table(table, fh)


def _table_columns(rows, keys=None) -> dict:
    """``{column: list}`` of ``rows`` (run id, metrics, drawn values); ``keys``: the drawn
    and metric keys, in order (default: those of ``rows``, in first-seen order)."""
    flat = [_flat_metrics(m) for _, m, _ in rows]
    drawn = [d for _, _, d in rows]
    xs, ms = keys if keys is not None else (_ordered_keys(drawn), _ordered_keys(flat))
    cols = {"run_id": [r for r, _, _ in rows], "status": [m.get("status", "ok") for _, m, _ in rows],
            "error": [m.get("error") for _, m, _ in rows]}
    for k in xs:
        cols[f"x.{k}"] = [strict_json(d.get(k)) for d in drawn]
    for k in ms:
        cols[f"m.{k}"] = [f.get(k) for f in flat]
    return cols


def select_records(path, ids=None, tag=None) -> "Iterator[dict]":
    """The records of one batch in a checkpoint, in run order, as every reader takes them
    (the sweep's tables, ``hsmc plot``, ``hsmc report``, a resumed :func:`run_batch`):

    * a line that is not a valid record (:func:`_valid_record`) is skipped;
    * a record of another sweep is foreign and skipped: with ``tag`` (the sweep's identity
      hash), one whose ``"sweep"`` field is a different tag (records without the field,
      from before it existed, are kept);
    * the record of run i is the first one with index i and id ``ids[i]``; without
      ``ids``, the id of the *last* record with index i (the run's latest computation,
      e.g. after the URDF it reads was edited) stands for ``ids[i]``.

    Two passes over the file, holding one line at a time and the offsets of the lines
    kept: the memory does not grow with the records' size."""
    first, last = {}, {}
    with open(path, "rb") as fh:
        pos = 0
        for line in fh:
            rec = _record_of(line)
            if rec is not None and (tag is None or rec.get("sweep", tag) == tag):
                i = rec["index"]
                if ids is None or (i < len(ids) and rec["id"] == ids[i]):
                    first.setdefault((i, rec["id"]), pos)
                    last[i] = rec["id"]
            pos += len(line)
        for i in sorted(last):
            fh.seek(first[(i, last[i] if ids is None else ids[i])])
            yield _record_of(fh.readline())


def checkpoint_records(path, ids, tag=None) -> "Iterator[dict]":
    """The records of a checkpoint that belong to this batch, in run order: for run i the
    first valid record with index i and id ``ids[i]`` (:func:`select_records`)."""
    return select_records(path, ids, tag)


def _record_of(line: bytes):
    try:
        rec = json.loads(line.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError):
        return None
    return rec if _valid_record(rec) else None


def write_checkpoint_parquet(checkpoint, path, ids, rows_per_group: int = 4096) -> int:
    """Write the results table of the batch recorded in ``checkpoint`` (``ids``: its run
    ids, :attr:`BatchResult.ids`) to ``path`` as Parquet, atomically, streaming: the same
    table as :meth:`BatchResult.to_parquet` of the batch run with every metric held, with
    the memory of ``rows_per_group`` rows.  Returns the number of rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from .._io import atomic_open

    # pass 1: the columns (in first-seen order, as BatchResult.table) and their types
    xs, ms, kinds = {}, {}, {}
    for rec in checkpoint_records(checkpoint, ids):
        for name, value in [(f"x.{k}", strict_json(v)) for k, v in rec.get("x", {}).items()] + \
                [(f"m.{k}", v) for k, v in _flat_metrics(rec["metrics"]).items()]:
            (xs if name[0] == "x" else ms).setdefault(name[2:], None)
            kinds[name] = _merge_kind(kinds.get(name), value)
    cols = ["run_id", "status", "error"] + [f"x.{k}" for k in xs] + [f"m.{k}" for k in ms]
    types = {c: pa.string() if c in _TEXT_COLUMNS else _KIND_TYPES[_final_kind(kinds.get(c))](pa) for c in cols}
    schema = pa.schema([(c, types[c]) for c in cols])
    n = 0
    with atomic_open(path, "wb") as fh:
        writer = pq.ParquetWriter(fh, schema)
        try:
            group = []
            for rec in itertools.chain(checkpoint_records(checkpoint, ids), [None]):
                if rec is not None:
                    group.append((rec["id"], rec["metrics"], rec.get("x", {})))
                if group and (rec is None or len(group) == rows_per_group):
                    table = _table_columns(group, (list(xs), list(ms)))
                    arrays = []
                    for c in cols:
                        values = table[c]
                        if types[c] == pa.string() and c not in _TEXT_COLUMNS:
                            values = [v if v is None or isinstance(v, str) else json.dumps(v) for v in values]
                        arrays.append(pa.array(values, type=types[c]))
                    writer.write_table(pa.Table.from_arrays(arrays, schema=schema))
                    n += len(group)
                    group = []
            if n == 0:
                writer.write_table(schema.empty_table())
        finally:
            writer.close()
    return n


def _merge_kind(kind, value):
    """:func:`_kind` of a column, one value at a time (None: no value yet)."""
    if value is None:
        return kind
    if isinstance(value, bool):
        new = "bool"
    elif isinstance(value, int):
        new = "int"
    elif isinstance(value, float):
        new = "float"
    else:
        new = "str"
    if kind is None or kind == new:
        return new
    if {kind, new} <= {"int", "float"} or (kind == "float" and new == "int"):
        return "float"
    return "str"


def _final_kind(kind):
    return "float" if kind is None else kind


_KIND_TYPES = {"bool": lambda pa: pa.bool_(), "int": lambda pa: pa.int64(), "float": lambda pa: pa.float64(),
               "str": lambda pa: pa.string()}


def _flat_metrics(m: dict) -> dict:
    """Scalar metrics of one run, flat: {"rms_error": .., "windows.first_8s.iae": ..}."""
    out = {}
    for k, v in m.items():
        if k in ("status", "error", "windows"):
            continue
        if _scalar(v):
            out[k] = strict_json(v)
    for w, wm in (m.get("windows") or {}).items():
        for k, v in wm.items():
            if _scalar(v):
                out[f"windows.{w}.{k}"] = strict_json(v)
    return out


def _scalar(v) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _ordered_keys(dicts) -> list:
    seen = {}
    for d in dicts:
        for k in d:
            seen.setdefault(k, None)
    return list(seen)


def _kind(values) -> str:
    vals = [v for v in values if v is not None]
    if not vals:
        return "float"
    if all(isinstance(v, bool) for v in vals):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return "float"
    return "str"


def _arrow_type(pa, values):
    kind = _kind(values)
    if kind == "str":
        for i, v in enumerate(values):
            if v is not None and not isinstance(v, str):
                values[i] = json.dumps(v)
        return pa.string()
    return {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64()}[kind]


def _pandas_dtype(values):
    kind = _kind(values)
    if kind == "str":
        return object
    if kind == "int":
        return "Int64" if None in values else "int64"
    if kind == "bool":
        return "boolean" if None in values else "bool"
    return "float64"


class _ReferenceCache:
    """Samples each distinct (reference, timing) once; thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self._data = {}

    def get(self, reference, timing):
        try:
            key = (reference, timing)
            hash(key)
        except TypeError:  # unhashable user reference: no sharing
            return reference.sample(timing.grid())
        with self._lock:
            if key not in self._data:
                self._data[key] = reference.sample(timing.grid())
            return self._data[key]


def _run_one(scenario, cache, keep):
    comp = scenario.components()
    if fastpath.unsupported_reason(comp) is None and scenario.config.simulation.path != "general":
        traj = fastpath.simulate_fast(comp, raise_on_divergence=False, metrics_only=not keep,
                                      reference_samples=cache.get(comp.reference, comp.timing))
    else:
        traj = simulate(comp.robot, comp.theta, comp.q0, comp.dq0, comp.reference, comp.controller, comp.timing,
                        comp.events, comp.state_bound, raise_on_divergence=False, noise=comp.noise,
                        nonideal=comp.nonideal)
    if keep:
        scenario.describe(traj, comp)
    return scenario.metrics(traj), (traj if keep else None), traj.path


def _run_safe(scenario, cache, keep):
    """:func:`_run_one`, with a failure (any exception) as the run's "error" status."""
    try:
        return _run_one(scenario, cache, keep)
    except Exception as exc:  # noqa: BLE001 - one failing run must not lose the batch
        text = str(exc).strip().splitlines()
        return _error_metrics(f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")), None, None


def _run_remote(scenario, keep):
    """What a Dask worker runs: one scenario with its own reference cache."""
    return _run_safe(scenario, _ReferenceCache(), keep)


def run_id(scenario) -> str:
    """A stable id of a run: a hash of its resolved config (defaults filled in) and of the
    content of every file the config names (the URDF, a sampled reference:
    ``study.provenance.content_digest``), so an edited file gives new ids; 16 hex digits."""
    from .provenance import content_digest
    h = hashlib.sha256(json.dumps(strict_json(scenario.to_dict()), sort_keys=True, allow_nan=False).encode())
    h.update(content_digest(scenario))
    return h.hexdigest()[:16]


scenario_key = run_id  # the former name


def _valid_record(rec) -> bool:
    if not isinstance(rec, dict):
        return False
    if not isinstance(rec.get("index"), int) or isinstance(rec["index"], bool) or rec["index"] < 0:
        return False
    if not isinstance(rec.get("id"), str) or rec.get("status") not in STATUSES:
        return False
    if not isinstance(rec.get("metrics"), dict) or not isinstance(rec.get("x", {}), dict):
        return False
    return "path" in rec and (rec.get("error") is None or isinstance(rec["error"], str))


def _reject_constant(name):
    raise ValueError(f"{name} is not strict JSON")


def read_checkpoint(path, repair: bool = True, warn=None, tag=None) -> dict:
    """``{index: {id: record}}`` of the valid records of a JSON-lines checkpoint (with
    ``tag``, the records of another sweep are left out: :func:`select_records`).

    A line that is not UTF-8, not strict JSON, misses a field, or is the last one and has
    no newline (a write cut short) is dropped and reported in one line through ``warn``
    (default: :func:`warnings.warn`); with ``repair`` the file is rewritten atomically
    without it, so that later appends start on a fresh line."""
    done = {}
    if path is None or not os.path.exists(path):
        return done
    with open(path, "rb") as fh:
        raw = fh.read()
    lines = raw.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    kept, bad, foreign = [], [], 0
    for number, line in enumerate(lines, 1):
        try:
            rec = json.loads(line.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError):
            rec = None
        if not _valid_record(rec):
            bad.append(number)
            continue
        kept.append(line)
        if tag is not None and rec.get("sweep", tag) != tag:
            foreign += 1
            continue
        done.setdefault(rec["index"], {}).setdefault(rec["id"], rec)
    problems = []
    if tail:
        problems.append(f"a torn last line (line {len(lines) + 1}, {len(tail)} bytes without a newline)")
    if bad:
        shown = ", ".join(map(str, bad[:5])) + (", ..." if len(bad) > 5 else "")
        problems.append(f"{len(bad)} unreadable or incomplete record(s) (line {shown})")
    if foreign:
        (warn or (lambda text: warnings.warn(text, RuntimeWarning, stacklevel=3)))(
            f"{path}: {foreign} record(s) of another sweep ignored")
    if problems:
        message = f"{path}: dropped {' and '.join(problems)}; those runs will be recomputed"
        (warn or (lambda text: warnings.warn(text, RuntimeWarning, stacklevel=3)))(message)
        if repair:
            from .._io import atomic_open
            with atomic_open(path, "wb") as fh:
                fh.write(b"".join(line + b"\n" for line in kept))
    return done


class _Appender:
    """Appends one record per ``write`` call (O_APPEND): a crash leaves at most a torn tail."""

    def __init__(self, path):
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def write(self, record: dict):
        data = (json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n").encode("utf-8")
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]

    def close(self):
        if self.fd is not None:
            try:
                os.fsync(self.fd)
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None


class _Local:
    def __init__(self, workers):
        self.pool = cf.ThreadPoolExecutor(max_workers=workers)
        self.cache = _ReferenceCache()
        self.window = max(4 * workers, 8)

    def submit(self, sc, keep):
        return self.pool.submit(_run_safe, sc, self.cache, keep)

    def wait(self, futs, timeout):
        return cf.wait(futs, timeout=timeout, return_when=cf.FIRST_COMPLETED)[0]

    def cancel(self, futs):
        """Cancel what has not started; return the futures still to wait for."""
        return {f for f in futs if not f.cancel()}

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _Dask:
    def __init__(self, client):
        self.client = client
        try:
            threads = sum(client.nthreads().values())
        except Exception:  # noqa: BLE001
            threads = 0
        self.window = max(4 * threads, 8)

    def submit(self, sc, keep):
        return self.client.submit(_run_remote, sc, keep, pure=False)

    def wait(self, futs, timeout):
        from distributed import wait
        try:
            wait(list(futs), timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            pass
        return {f for f in futs if f.done()}

    def cancel(self, futs):
        self.client.cancel(list(futs))
        return set()

    def close(self):
        pass


def run_batch(scenarios, *, workers: int | None = None, keep_trajectories: bool = False,
              progress=None, checkpoint=None, client=None, drawn=None, stop=None, total: int | None = None,
              keep=None, on_trajectory=None, warn=None, hold: bool = True, tag: str | None = None) -> BatchResult:
    """Run ``scenarios`` (an iterable of :class:`hsmc.Scenario`) and return their metrics.

    * ``workers`` threads on this machine (default: all cores), or ``client``: a
      ``dask.distributed.Client``, to spread the runs over a cluster instead;
    * ``checkpoint``: a JSON-lines file that receives each run's record (index, id,
      status, error, path, drawn values ``x``, metrics) as soon as it ends; a later call
      with the same file skips the runs already recorded there (an entry counts only if
      its run id is unchanged), so a long sweep that is interrupted loses nothing it
      finished.  With a checkpoint, metrics are given as recorded: strict JSON (NaN ->
      None).  Trajectories are not checkpointed;
    * ``progress(done, total)`` is called after each run;
    * ``stop``: a :class:`threading.Event`; once set, no new run starts, the runs under
      way finish and are recorded, and the result has ``interrupted`` set (Ctrl-C does the
      same, then raises KeyboardInterrupt, when Python's own SIGINT handler is installed:
      :func:`_ctrl_c_stops`);
    * ``scenarios`` may be a lazy iterable (give ``total`` for progress); an item may be
      an exception instead of a scenario (a draw the config rejected): that run's error;
    * ``drawn``: per run, the values a sweep drew (recorded as ``x``); ``keep``: run
      indices whose trajectories are kept even with a checkpoint, handed to
      ``on_trajectory(index, trajectory)`` before the run is recorded; a dict it returns
      (scalar metrics computed from the trajectory) is merged into the run's metrics, so
      the record holds them;
    * ``hold=False`` (with a checkpoint): the result keeps of each run only its outcome
      (status, diverged, error) and its id, not its metrics or drawn values, so the
      memory of a long sweep does not grow with its runs; the table and the summary are
      then read back from the checkpoint (:func:`write_checkpoint_parquet`,
      :func:`checkpoint_records`), as ``hsmc sweep`` does;
    * ``tag`` (with a checkpoint): the sweep's identity hash, written into each record
      (``"sweep"``); records of the checkpoint with another tag are ignored
      (:func:`select_records`).
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ValueError(f"workers must be a positive integer or None (got {workers!r})")
    if checkpoint is not None and keep_trajectories:
        raise ValueError("keep_trajectories cannot be combined with checkpoint (trajectories are not checkpointed)")
    if not hold and checkpoint is None:
        raise ValueError("hold=False needs a checkpoint (the metrics are read back from it)")
    if total is None:
        try:
            total = len(scenarios)
        except TypeError:
            scenarios = list(scenarios)
            total = len(scenarios)
    records = read_checkpoint(checkpoint, warn=warn, tag=tag) if checkpoint is not None else {}
    if not hold:  # the outcome of each recorded run, not its metrics
        records = {i: {rid: {"metrics": _slim(rec["metrics"]), "path": rec["path"]} for rid, rec in by_id.items()}
                   for i, by_id in records.items()}
    executor = _Dask(client) if client is not None else _Local(workers or os.cpu_count() or 1)
    batch = _Batch(executor, records, total, keep_trajectories, frozenset(keep or ()), hold, progress, on_trajectory,
                   _Appender(checkpoint) if checkpoint is not None else None, tag)
    stop = stop or threading.Event()
    with _ctrl_c_stops() as ctrl_c:
        result = batch.run(scenarios, iter(drawn) if drawn is not None else None, _Either(stop, ctrl_c))
    if ctrl_c.is_set():
        raise KeyboardInterrupt
    return result


class _Either:
    """Set when either event is: the caller's stop or Ctrl-C."""

    def __init__(self, a, b):
        self.a, self.b = a, b

    def is_set(self) -> bool:
        return self.a.is_set() or self.b.is_set()


@contextmanager
def _ctrl_c_stops():
    """While the pool runs, SIGINT sets an event (yielded) instead of raising
    KeyboardInterrupt in the main thread at whatever line it is on.  An exception raised
    there asynchronously can leave a lock held: a Python ``__enter__`` whose C ``acquire``
    has returned when the signal's handler runs (numba's compiler lock is one, which the
    workers take to load a compiled loop), and a worker waiting for it then hangs the
    batch for ever (seen once: a quick ``hsmc compare`` under load did not end in the 120 s
    after Ctrl-C).  Only in the main thread with Python's own handler installed; a caller
    that set its own (the CLI's stop on signals) keeps it; the CLI's ``_on_sigint`` is Python's,
    recording the Ctrl-C too (``raises_keyboard_interrupt``)."""
    event = threading.Event()
    old = None
    handler = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is threading.main_thread() and (
            handler is signal.default_int_handler or getattr(handler, "raises_keyboard_interrupt", False)):
        old = signal.signal(signal.SIGINT, lambda signum, frame: event.set())
    try:
        yield event
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


class _Batch:
    """The bookkeeping of one :func:`run_batch` call: per run its metrics, trajectory, path,
    id and drawn values, filled from the checkpoint (resumed) or by the executor."""

    def __init__(self, executor, records, total, keep_trajectories, keep, hold, progress, on_trajectory, appender,
                 tag):
        self.executor, self.records, self.total = executor, records, total
        self.keep_trajectories, self.keep, self.hold = keep_trajectories, keep, hold
        self.progress, self.on_trajectory, self.appender, self.tag = progress, on_trajectory, appender, tag
        self.metrics, self.trajs, self.paths, self.ids, self.xs = [], [], [], [], []
        self.resumed = self.done = 0
        self.inflight = {}

    def _tick(self):
        if self.progress is not None:
            self.progress(self.done, self.total)

    def finish(self, i, result):
        """Run i ended: record it (checkpoint), keep what the caller asked for."""
        m, traj, path = result
        extra = self.on_trajectory(i, traj) if traj is not None and self.on_trajectory is not None else None
        if extra:  # metrics computed from the trajectory by the caller: recorded with the run's
            m = {**m, **extra}
        if self.appender is not None:
            m = strict_json(m)
            rec = {"index": i, "id": self.ids[i], "status": m.get("status", "ok"), "error": m.get("error"),
                   "path": path, "x": strict_json(self.xs[i]), "metrics": m}
            self.appender.write(rec if self.tag is None else {"sweep": self.tag, **rec})
            if not self.hold:
                m, self.xs[i] = _slim(m), _NO_VALUES
        self.metrics[i], self.paths[i] = m, path
        self.trajs[i] = traj if self.keep_trajectories else None
        self.done += 1
        self._tick()

    def _resume(self, i) -> bool:
        """Run i from the checkpoint, if a record of it (same id) is there."""
        rec = self.records.get(i, {}).get(self.ids[i])
        if rec is None:
            return False
        self.metrics[i], self.paths[i] = rec["metrics"], rec["path"]
        if not self.xs[i] and rec.get("x"):
            self.xs[i] = rec["x"]
        if not self.hold:
            self.xs[i] = _NO_VALUES
        self.resumed += 1
        self.done += 1
        self._tick()
        return True

    def take(self, i, sc, x):
        """Run i: resumed, recorded as an error (a draw the config rejected) or submitted."""
        self.metrics.append(None), self.trajs.append(None), self.paths.append(None), self.xs.append(dict(x))
        if isinstance(sc, BaseException):
            self.ids.append(getattr(sc, "run_id", None)
                            or hashlib.sha256(f"{type(sc).__name__}: {sc}".encode()).hexdigest()[:16])
            if not self._resume(i):
                self.finish(i, (_error_metrics(f"{type(sc).__name__}: {sc}"), None, None))
            return
        if self.appender is not None and sc.replaced_components:
            raise ValueError("checkpoint needs scenarios described by their config alone: "
                             "components replaced with with_components() cannot be fingerprinted")
        self.ids.append(run_id(sc))
        if not self._resume(i):
            self.inflight[self.executor.submit(sc, self.keep_trajectories or i in self.keep)] = i

    def drain(self, timeout):
        for fut in self.executor.wait(self.inflight, timeout):
            i = self.inflight.pop(fut)
            self.finish(i, fut.result())

    def cancel_pending(self):
        """Cancel the runs not started; the ones under way stay in flight."""
        for fut in list(self.inflight):
            if fut not in self.executor.cancel({fut}):
                self.inflight.pop(fut)

    def loop(self, items, drawn_it, stop) -> int:
        """Feed the executor a window of runs at a time until the scenarios end or ``stop``;
        returns the number of runs taken."""
        index = 0
        while True:
            while len(self.inflight) < self.executor.window and not stop.is_set():
                try:
                    sc = next(items)
                except StopIteration:
                    break
                x = next(drawn_it, {}) if drawn_it is not None else {}
                if isinstance(sc, tuple):  # (scenario, drawn) pairs from Sweep.points()
                    sc, x = sc
                self.take(index, sc, x)
                index += 1
            if not self.inflight:
                return index
            if stop.is_set():
                self.cancel_pending()
            if self.inflight:
                self.drain(0.25)

    def run(self, scenarios, drawn_it, stop) -> "BatchResult":
        interrupted = interrupt = None
        try:
            self.loop(iter(scenarios), drawn_it, stop)
            interrupted = stop.is_set() and self.done < self.total
        except KeyboardInterrupt as exc:  # Python API without a signal handler: finish what runs, then raise
            interrupt = exc
            self.cancel_pending()
            try:
                while self.inflight:
                    self.drain(0.25)
            except KeyboardInterrupt:
                pass
        finally:
            self.executor.close()
            if self.appender is not None:
                self.appender.close()
        if interrupt is not None:
            raise interrupt
        n = len(self.metrics)
        n = max(n, self.total) if interrupted else n
        pad = n - len(self.metrics)
        self.metrics += [None] * pad
        self.trajs += [None] * pad
        self.paths += [None] * pad
        self.ids += [None] * pad
        self.xs += [{}] * pad
        return BatchResult(self.metrics, self.trajs if self.keep_trajectories else None, self.paths, self.resumed,
                           self.ids, self.xs, bool(interrupted))
