"""Sweeps: grids and seeded random draws over a scenario's config, run as a batch.

A sweep is a base scenario and a list of **axes**, each over one dotted config key:

* a grid, ``Axis.grid("plant.theta", [[2, 2], [5, 5]])`` (TOML ``{key = "plant.theta",
  grid = [[2, 2], [5, 5]]}``); several grids form their Cartesian product;
* a seeded draw, ``{key = "plant.theta", dist = "uniform", low = 0.5, high = 10}`` (also
  ``dist = "normal"`` with ``mean``/``std``, ``dist = "integers"`` with ``low``/``high``
  (inclusive), ``dist = "choice"`` with ``values``); a vector key gets one independent
  draw per element (``size`` sets the length explicitly).

``runs`` is the number of draws per grid point, so a sweep has ``grid points x runs``
runs, numbered in order (grid points outer, repetitions inner).  The draws come from
``numpy.random.default_rng(seed)``, run by run, axis by axis, restarted at each grid
point, so every grid point (e.g. each controller) meets the same drawn plants; the same
definition gives the same runs.  A key may hold ``*`` for every entry of a list (``events.*.theta``: each
event's θ, drawn independently); an axis over ``plant.theta`` may carry
``events = "scale"`` (every θ of the event schedule is multiplied, element by element, by
drawn / base θ, so the schedule keeps its shape) or ``events = "same"`` (every event's θ
becomes the drawn value).

A sweep definition file (``SWEEP.toml``)::

    base = "fig3_alg2.toml"               # the scenario, relative to this file
    runs = 100
    seed = 0
    keep = [0, 1]                       # run indices whose trajectories are written (or "all")
    axes = [
      {key = "plant.theta", dist = "uniform", low = 0.5, high = 10.0, events = "scale"},
      {key = "controller.kind", grid = ["hybrid", "adaptive_smc"]},
    ]

The command-line flags ``--vary KEY=uniform:LOW:HIGH`` are a shortcut for draw axes.
:class:`SweepFolder` gives an output folder an identity (``sweep.json``) and a lock.
"""

from __future__ import annotations

import copy
import errno
import hashlib
import itertools
import json
import math
import os
import shutil
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError

__all__ = ["Variation", "parse_variation", "monte_carlo", "summarize", "SUMMARY_METRICS", "WINDOW_METRICS", "Axis",
           "Sweep", "load_sweep", "is_sweep_file", "flatten", "SweepFolder", "SweepFolderError", "MAX_RUNS"]

SUMMARY_METRICS = ("rms_error", "peak_error", "iae", "control_effort", "chattering", "peak_torque", "resets", "switches")
WINDOW_METRICS = ("rms_error", "iae", "peak_error")
#: the most runs one sweep may have (``hsmc sweep`` holds a run's id and outcome, ~0.1 kB, and
#: streams its metrics from sweep.jsonl into the tables)
MAX_RUNS = 1_000_000
_DISTS = ("uniform", "normal", "integers", "choice")
_EVENT_MODES = ("keep", "scale", "same")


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
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise ConfigError(key, "no such key to vary")
    return node


def _set(data, key, value):
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def _expand(data, key) -> list:
    """The concrete keys a key with ``*`` stands for (``events.*.theta`` -> ``events.0.theta``, ...)."""
    if "*" not in key.split("."):
        _get(data, key)
        return [key]
    parts = key.split(".")
    i = parts.index("*")
    head = ".".join(parts[:i])
    node = _get(data, head) if head else data
    if not isinstance(node, list):
        raise ConfigError(key, f"'*' needs a list at {head or 'the top level'}")
    if not node:
        raise ConfigError(key, f"{head} is empty: nothing to vary")
    out = []
    for j in range(len(node)):
        out += _expand(data, ".".join(parts[:i] + [str(j)] + parts[i + 1:]))
    return out


def _prune_for_kind(data, key, kind):
    """After ``controller.kind`` (any ``SECTION.kind`` of a tagged union) is changed, drop
    the fields the new kind does not have (the hybrid controller's candidates, ...), so a
    grid over controller choice gives valid scenarios."""
    import typing

    from .config import ScenarioConfig

    parts = key.split(".")
    if len(parts) != 2:
        return
    fld = ScenarioConfig.model_fields.get(parts[0])
    if fld is None:
        return
    for model in typing.get_args(fld.annotation):
        kind_field = getattr(model, "model_fields", {}).get("kind")
        if kind_field is None:
            continue
        if kind in typing.get_args(kind_field.annotation) or kind_field.default == kind:
            section = data.get(parts[0])
            if isinstance(section, dict):
                for name in [k for k in section if k not in model.model_fields]:
                    del section[name]
            return


def _copy(x):
    """A deep copy of config data (dicts, lists and immutable scalars), several times faster
    than copy.deepcopy, which a sweep calls once per run."""
    if isinstance(x, dict):
        return {k: _copy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy(v) for v in x]
    return x


def _plain(x):
    """JSON-ready Python values (numpy scalars and arrays, tuples -> float/int/list)."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def flatten(key: str, value, out: dict | None = None) -> dict:
    """``{"plant.theta.0": 2.0, "plant.theta.1": 3.0}`` for ``("plant.theta", [2, 3])``."""
    out = {} if out is None else out
    if isinstance(value, (list, tuple)):
        for j, v in enumerate(value):
            flatten(f"{key}.{j}", v, out)
    else:
        out[key] = value
    return out


def _number(spec, name, key, integer=False):
    v = spec.get(name)
    ok = isinstance(v, int) if integer else isinstance(v, (int, float))
    if isinstance(v, bool) or not ok or not math.isfinite(v):
        raise ConfigError(f"axes.{key}.{name}", f"needs a finite {'integer' if integer else 'number'} (got {v!r})")
    return v


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep: ``grid`` values, or a draw from ``dist`` with ``params``."""

    key: str
    grid: tuple | None = None
    dist: str | None = None
    params: tuple = ()
    size: int | None = None
    events: str = "keep"

    @classmethod
    def from_variation(cls, v: Variation) -> "Axis":
        return cls(v.key, dist=v.dist, params=(v.a, v.b))

    @classmethod
    def from_dict(cls, spec: dict) -> "Axis":
        """An axis from its TOML table (ConfigError naming the field)."""
        if not isinstance(spec, dict) or not isinstance(spec.get("key"), str) or not spec["key"]:
            raise ConfigError("axes", f"each axis needs a key (got {spec!r})")
        key = spec["key"]
        known = {"key", "grid", "dist", "low", "high", "mean", "std", "values", "size", "events"}
        extra = sorted(set(spec) - known)
        if extra:
            raise ConfigError(f"axes.{key}", f"unknown field(s) {', '.join(extra)}; known: {', '.join(sorted(known))}")
        events = spec.get("events", "keep")
        if events not in _EVENT_MODES:
            raise ConfigError(f"axes.{key}.events", f"must be one of {', '.join(_EVENT_MODES)} (got {events!r})")
        if events != "keep" and key != "plant.theta":
            raise ConfigError(f"axes.{key}.events", "only an axis over plant.theta can carry events")
        size = spec.get("size")
        if size is not None and (isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= 10_000):
            raise ConfigError(f"axes.{key}.size", f"must be an integer in [1, 10000] (got {size!r})")
        if ("grid" in spec) == ("dist" in spec):
            raise ConfigError(f"axes.{key}", "give either grid = [...] or dist = ... (not both, not neither)")
        if "grid" in spec:
            grid = spec["grid"]
            if not isinstance(grid, list) or not grid:
                raise ConfigError(f"axes.{key}.grid", "must be a non-empty list of values")
            return cls(key, grid=tuple(_plain(g) for g in grid), events=events)
        dist = spec["dist"]
        if dist not in _DISTS:
            raise ConfigError(f"axes.{key}.dist", f"must be one of {', '.join(_DISTS)} (got {dist!r})")
        if dist == "uniform":
            lo, hi = _number(spec, "low", key), _number(spec, "high", key)
            if not lo < hi:
                raise ConfigError(f"axes.{key}", f"needs low < high (got {lo}, {hi})")
            params = (float(lo), float(hi))
        elif dist == "normal":
            mean, std = _number(spec, "mean", key), _number(spec, "std", key)
            if std < 0:
                raise ConfigError(f"axes.{key}.std", f"must be >= 0 (got {std})")
            params = (float(mean), float(std))
        elif dist == "integers":
            lo, hi = _number(spec, "low", key, True), _number(spec, "high", key, True)
            if not lo <= hi or abs(lo) > 2 ** 62 or abs(hi) > 2 ** 62:
                raise ConfigError(f"axes.{key}", f"needs low <= high, within +-2**62 (got {lo}, {hi})")
            params = (lo, hi)
        else:
            values = spec.get("values")
            if not isinstance(values, list) or not values:
                raise ConfigError(f"axes.{key}.values", "must be a non-empty list")
            params = tuple(_plain(v) for v in values)
        return cls(key, dist=dist, params=params, size=size, events=events)

    def to_dict(self) -> dict:
        d = {"key": self.key}
        if self.grid is not None:
            d["grid"] = list(self.grid)
        else:
            d["dist"] = self.dist
            names = {"uniform": ("low", "high"), "normal": ("mean", "std"), "integers": ("low", "high")}.get(self.dist)
            if names:
                d.update(zip(names, self.params))
            else:
                d["values"] = list(self.params)
            if self.size is not None:
                d["size"] = self.size
        if self.events != "keep":
            d["events"] = self.events
        return d

    def draw(self, rng, like):
        shape = (self.size,) if self.size is not None else np.shape(like)
        if self.dist == "uniform":
            x = rng.uniform(*self.params, size=shape)
        elif self.dist == "normal":
            x = rng.normal(*self.params, size=shape)
        elif self.dist == "integers":
            x = rng.integers(self.params[0], self.params[1], size=shape, endpoint=True)
        else:
            pick = rng.integers(0, len(self.params), size=shape)
            return [self.params[j] for j in np.ravel(pick)] if shape else self.params[int(pick)]
        return x.tolist() if shape else x.item()


@dataclass
class Sweep:
    """A base scenario, axes, ``runs`` draws per grid point, a ``seed`` and the runs whose
    trajectories are kept (``keep``: a set of run indices)."""

    base: object
    axes: list
    runs: int = 1
    seed: int = 0
    keep: frozenset = field(default_factory=frozenset)
    source: str | None = None

    def __post_init__(self):
        for name, value in (("runs", self.runs), ("seed", self.seed)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ConfigError(f"--{name}", f"must be an integer (got {value!r})")
        if self.seed < 0 or self.seed >= 2 ** 63:
            raise ConfigError("--seed", f"must be in [0, 2**63) (got {self.seed})")
        if self.runs < 1:
            raise ConfigError("--runs", f"must be >= 1 (got {self.runs})")
        self.runs, self.seed = int(self.runs), int(self.seed)
        if self.total > MAX_RUNS:
            raise ConfigError("--runs", f"{self.total} runs is more than the {MAX_RUNS} one sweep may have")
        self._data = self.base.to_dict(complete=True)  # every key an axis may vary
        self._keys = []  # concrete keys of each axis
        for ax in self.axes:
            keys = _expand(self._data, ax.key)
            if ax.events != "keep" and not self._data.get("events"):
                raise ConfigError(f"axes.{ax.key}.events", "the base scenario has no events")
            if ax.events == "scale":
                base_theta = np.asarray(self._data["plant"]["theta"], float)
                if np.any(base_theta == 0):
                    raise ConfigError(f"axes.{ax.key}.events", "scale needs a base plant.theta without zeros")
            self._keys.append(keys)
        bad = [k for k in self.keep if not 0 <= k < self.total]
        if bad:
            raise ConfigError("keep", f"run indices must be in [0, {self.total}) (got {sorted(bad)[:3]})")
        self.first_scenario()  # the first run validates: keys, value types and shapes (ConfigError)

    @property
    def grid_points(self) -> int:
        return math.prod(len(ax.grid) for ax in self.axes if ax.grid is not None)

    @property
    def total(self) -> int:
        return self.grid_points * self.runs

    def identity(self) -> dict:
        """What makes two sweeps the same (the base config, the axes, runs and seed)."""
        return {"format": "hsmc-sweep/1", "base": self.base.to_dict(), "axes": [ax.to_dict() for ax in self.axes],
                "runs": self.runs, "seed": self.seed}

    def identity_hash(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, allow_nan=False, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def _points(self):
        """(drawn values, full config data) per run, in run order."""
        grids = [(i, ax) for i, ax in enumerate(self.axes) if ax.grid is not None]
        for combo in itertools.product(*(ax.grid for _, ax in grids)):
            rng = np.random.default_rng(self.seed)  # the same draws at every grid point
            chosen = {i: v for (i, _), v in zip(grids, combo)}
            for _ in range(self.runs):
                data = _copy(self._data)
                drawn = {}
                for i, ax in enumerate(self.axes):
                    for key in self._keys[i]:
                        value = chosen[i] if i in chosen else ax.draw(rng, _get(self._data, key))
                        _set(data, key, value)
                        if key.endswith(".kind"):
                            _prune_for_kind(data, key, value)
                        flatten(key, value, drawn)
                        if ax.events != "keep":
                            self._apply_events(ax.events, data, value, key)
                yield drawn, data

    def _apply_events(self, mode, data, value, key):
        base_theta = np.asarray(self._data["plant"]["theta"], float)
        for ev, ev0 in zip(data["events"], self._data["events"]):
            if mode == "same":
                ev["theta"] = copy.deepcopy(value)
            else:
                try:
                    ratio = np.asarray(value, float) / base_theta
                    ev["theta"] = (np.asarray(ev0["theta"], float) * ratio).tolist()
                except (TypeError, ValueError):
                    raise ConfigError(key, f"events = 'scale' needs numeric theta values (got {value!r})") from None

    def first_scenario(self):
        from .scenario import Scenario
        from .config import parse_config
        drawn, data = next(self._points())
        return Scenario(parse_config(data, self.source, self.base.base_dir), self.base.base_dir)

    def points(self):
        """``(scenario or ConfigError, drawn values)`` per run, lazily, in run order (a
        draw that the config rejects, e.g. a negative mass, is that run's error)."""
        from .scenario import Scenario
        from .config import parse_config
        for drawn, data in self._points():
            try:
                yield Scenario(parse_config(data, None, self.base.base_dir), self.base.base_dir), drawn
            except ConfigError as exc:
                text = json.dumps(data, sort_keys=True, default=str)
                exc.run_id = hashlib.sha256(text.encode()).hexdigest()[:16]
                yield exc, drawn

    def scenarios(self) -> list:
        out = []
        for sc, _ in self.points():
            if isinstance(sc, Exception):
                raise sc
            out.append(sc)
        return out


def is_sweep_file(path) -> bool:
    """True if ``path`` is a sweep definition (a TOML file with a top-level ``base``)."""
    try:
        with open(path, "rb") as fh:
            return "base" in tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False


def load_sweep(path, settings=()) -> Sweep:
    """A :class:`Sweep` from a sweep definition file (ConfigError naming the field); ``settings``
    (``--set KEY=VALUE``) change its base scenario before it is validated."""
    from .scenario import Scenario
    path = Path(path)
    src = str(path)
    try:
        with open(path, "rb") as fh:
            spec = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError("file", f"cannot read {path} ({exc.strerror})", src) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("file", f"not valid TOML ({exc})", src) from None
    known = {"base", "axes", "runs", "seed", "keep"}
    extra = sorted(set(spec) - known)
    if extra:
        raise ConfigError(extra[0], f"unknown field; a sweep file has {', '.join(sorted(known))}", src)
    if not isinstance(spec.get("base"), str):
        raise ConfigError("base", "needs the path of the base scenario TOML file", src)
    base_path = Path(spec["base"])
    base_path = base_path if base_path.is_absolute() else path.parent / base_path
    if not base_path.is_file():
        raise ConfigError("base", f"no such scenario file {base_path}", src)
    base = Scenario.from_toml(base_path, settings)
    axes = spec.get("axes", [])
    if not isinstance(axes, list):
        raise ConfigError("axes", "must be a list of tables", src)
    try:
        axes = [Axis.from_dict(a) for a in axes]
        runs, seed = spec.get("runs", 1), spec.get("seed", 0)
        keep = spec.get("keep", [])
        sw = Sweep(base, axes, runs, seed, source=src)
        if keep == "all":
            keep = range(sw.total)
        if not isinstance(keep, (list, range)) or any(isinstance(k, bool) or not isinstance(k, int) for k in keep):
            raise ConfigError("keep", f"must be a list of run indices or \"all\" (got {keep!r})")
        sw.keep = frozenset(keep)
        bad = [k for k in sw.keep if not 0 <= k < sw.total]
        if bad:
            raise ConfigError("keep", f"run indices must be in [0, {sw.total}) (got {sorted(bad)[:3]})")
    except ConfigError as exc:
        if exc.source is None:
            raise ConfigError(exc.field.lstrip("-"), exc.problem, src) from None
        raise
    return sw


def monte_carlo(base, variations, runs: int, seed: int = 0) -> list:
    """``runs`` scenarios: ``base`` with every variation drawn anew per run, from
    ``numpy.random.default_rng(seed)`` (draws in run order, variation order)."""
    return Sweep(base, [Axis.from_variation(v) for v in variations], runs, seed).scenarios()


def _stats(vals) -> dict | None:
    vals = np.array([v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)], dtype=float)
    vals = vals[np.isfinite(vals)]
    if not vals.size:
        return None
    q5, q50, q95 = np.quantile(vals, [0.05, 0.5, 0.95])
    return {"mean": float(vals.mean()), "std": float(vals.std()), "q05": float(q5), "median": float(q50),
            "q95": float(q95)}


def _number_or_none(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def summarize(metrics) -> dict:
    """Count, diverged and failed runs, and mean / std / 5-50-95 % quantiles of the
    headline metrics and of the window metrics over the runs that ended normally.

    ``metrics``: any iterable of metrics dicts (None entries are skipped), e.g. a batch's
    ``metrics`` or the records of a checkpoint streamed from disk; one pass, holding 8
    bytes per value summarized."""
    from array import array

    runs = diverged = errors = 0
    values = {key: array("d") for key in SUMMARY_METRICS}
    windows: dict = {}  # window -> metric -> values, in first-seen order
    for m in metrics:
        if m is None:
            continue
        runs += 1
        diverged += bool(m.get("diverged"))
        errors += m.get("status") == "error"
        if m.get("diverged") or m.get("status", "ok") != "ok":
            continue
        for key in SUMMARY_METRICS:
            v = _number_or_none(m.get(key))
            if v is not None:
                values[key].append(v)
        for w, wm in (m.get("windows") or {}).items():
            slot = windows.setdefault(w, {key: array("d") for key in WINDOW_METRICS})
            for key in WINDOW_METRICS:
                v = _number_or_none((wm or {}).get(key))
                if v is not None:
                    slot[key].append(v)
    summary = {"runs": runs, "diverged": diverged, "errors": errors, "metrics": {}, "windows": {}}
    for key in SUMMARY_METRICS:
        s = _stats(values[key])
        if s:
            summary["metrics"][key] = s
    for w, slot in windows.items():
        for key in WINDOW_METRICS:
            s = _stats(slot[key])
            if s:
                summary["windows"].setdefault(w, {})[key] = s
    return summary


# ----- the output folder -----------------------------------------------------------------
class SweepFolderError(Exception):
    """A folder that cannot take this sweep (another sweep's, locked, unwritable)."""


_OUTPUTS = ("sweep.jsonl", "summary.json", "results.parquet", "sweep.json")


class SweepFolder:
    """An output folder with an identity (``sweep.json``) and an exclusive lock (``.lock``,
    ``fcntl.flock``) held while the sweep runs: a different sweep is refused (unless
    ``force_new``: its outputs are removed first) and so is a second process.  A subclass
    names its own files (``hsmc compare``'s grid: ``study.compare.GridFolder``)."""

    IDENTITY, RECORDS, OUTPUTS, WHAT = "sweep.json", "sweep.jsonl", _OUTPUTS, "sweep"
    DIFFERENT = "other base, axes, runs or seed"

    def __init__(self, out, identity: dict, force_new: bool = False):
        self.out = Path(out)
        self.identity = identity
        self.force_new = force_new
        self._fd = None

    @property
    def records(self) -> Path:
        return self.out / self.RECORDS

    def __enter__(self):
        import fcntl
        from .._io import atomic_open
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise SweepFolderError(f"--out: cannot write to {self.out} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(self._fd)
            self._fd = None
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise SweepFolderError(f"--out: another hsmc {self.WHAT} is running in {self.out} (it holds {self.out / '.lock'})") from None
            raise SweepFolderError(f"--out: cannot lock {self.out / '.lock'} ({exc.strerror})") from None
        try:
            self._check_identity(atomic_open)
        except BaseException:
            self.close()
            raise
        return self

    def _check_identity(self, atomic_open):
        ident_file = self.out / self.IDENTITY
        mine = json.dumps(self.identity, sort_keys=True)
        if ident_file.exists() and not self.force_new:
            try:
                theirs = json.loads(ident_file.read_text(encoding="utf-8"))
                theirs = json.dumps(theirs.get("identity"), sort_keys=True)
            except (OSError, ValueError, UnicodeDecodeError, AttributeError):
                theirs = None
            if theirs != mine:
                raise SweepFolderError(f"--out: {self.out} holds a different {self.WHAT} ({self.DIFFERENT}); "
                                       "use another folder, or --force-new to discard it and start over")
            return
        if not ident_file.exists() and self.records.exists() and not self.force_new:
            raise SweepFolderError(f"--out: {self.out} has a {self.RECORDS} without {self.IDENTITY} (not made by this "
                                   "version); use another folder, or --force-new to discard it")
        try:
            if self.force_new:
                for name in self.OUTPUTS:
                    (self.out / name).unlink(missing_ok=True)
                shutil.rmtree(self.out / "trajectories", ignore_errors=True)
            with atomic_open(ident_file, "w") as fh:
                json.dump({"identity": self.identity, "hash": self.tag}, fh, indent=1, allow_nan=False)
                fh.write("\n")
        except OSError as exc:
            raise SweepFolderError(f"--out: cannot write to {self.out} ({exc.strerror or exc})") from None

    @property
    def tag(self) -> str:
        """The sweep's identity hash (sweep.json's "hash"): every record of this sweep carries it
        (``run_batch(tag=...)``), so a reader tells the sweep's records from foreign ones."""
        text = json.dumps(self.identity, sort_keys=True, allow_nan=False).encode()
        return hashlib.sha256(text).hexdigest()[:16]

    def close(self):
        if self._fd is not None:
            os.close(self._fd)  # releases the flock
            self._fd = None

    def __exit__(self, *exc):
        self.close()
        return False
