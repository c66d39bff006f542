"""Pictures of a sweep folder: a metric against one drawn value (curve) or two (heat map).

A sweep folder holds one row per run, read by :func:`load_sweep`:

* ``results.parquet`` (preferred): columns ``run_id`` (str), ``status`` (ok | diverged |
  error), ``error``, the drawn values ``x.<dotted key>`` (a vector key one column per
  entry, ``x.plant.theta.0``, ...), the metrics ``m.<name>`` and the window metrics
  ``m.windows.<window>.<metric>``;
* otherwise ``sweep.jsonl`` (the older format: ``{"index", "key", "path", "metrics"}`` per
  line).  Its records do not hold the drawn values; they are recomputed from
  ``summary.json`` (``config``, ``vary``, ``seed``: the draws are seeded, so the same
  numbers come out) when that is possible, and read from an ``x`` / ``values`` field of
  the records when they have one.

:func:`plot_sweep` draws the picture and returns a :class:`matplotlib.figure.Figure`
(never shown, no pyplot state); :func:`cli_plot` is the body of ``hsmc plot``.

Keys may be given with or without their prefix: ``plant.theta.0`` is ``x.plant.theta.0``,
``rms_error`` is ``m.rms_error`` and ``windows.after_10s.rms_error`` is
``m.windows.after_10s.rms_error``.  A missing key is a :class:`ValueError` that names it
and lists the keys there are.
"""

from __future__ import annotations

import json
import math
import sys
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

__all__ = ["SweepData", "load_sweep", "plot_sweep", "default_plot_keys", "cli_plot"]

PARQUET = "results.parquet"
JSONL = "sweep.jsonl"
SUMMARY = "summary.json"
DPI = 120
MAX_GRID_LEVELS = 40   # an axis with at most this many distinct values, each repeated, is a grid
DIVERGED_COLOR = "tab:red"
POINT_COLOR = "tab:blue"


# ----------------------------------------------------------------------------- loading

@dataclass
class SweepData:
    """The runs of a sweep folder as columns (numpy arrays of equal length, one entry per run)."""

    folder: Path
    source: str                      # "results.parquet" or "sweep.jsonl"
    columns: dict                    # name -> np.ndarray (float for numbers, object otherwise)
    summary: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)  # what could not be read, said once

    def __len__(self) -> int:
        return len(self.columns.get("run_id", ()))

    @property
    def name(self) -> str:
        """The sweep's name: its scenario's name if recorded, else the folder's."""
        names = self.columns.get("m.scenario")
        if names is not None and len(names):
            vals = {str(v) for v in names if v is not None}
            if len(vals) == 1:
                return vals.pop()
        return self.folder.name or str(self.folder)

    @property
    def x_keys(self) -> list:
        return [k for k in self.columns if k.startswith("x.")]

    @property
    def metric_keys(self) -> list:
        """The numeric metric columns (``m.*``)."""
        return [k for k in self.columns if k.startswith("m.") and _is_numeric(self.columns[k])]

    @property
    def status(self) -> np.ndarray:
        return self.columns["status"]

    def ok(self) -> np.ndarray:
        return np.array([s == "ok" for s in self.status], dtype=bool)

    def resolve(self, key: str, kind: str, what: str) -> str:
        """The column of ``key`` (``kind``: "x" drawn value, "m" metric); ValueError naming
        ``what`` (the argument) and the available keys when there is none."""
        if not isinstance(key, str) or not key.strip():
            raise ValueError(f"{what}: give a key ({self._available(kind)})")
        key = key.strip()
        prefix = f"{kind}."
        full = key if key.startswith(prefix) else prefix + key
        if full in self.columns and (kind == "x" or full in self.metric_keys):
            return full
        parts = sorted(k for k in self.columns if k.startswith(full + "."))
        if parts:
            shown = ", ".join(_short(k) for k in parts)
            raise ValueError(f"{what}: {key!r} is a vector; choose one entry: {shown}")
        if kind == "m" and full in self.columns:
            raise ValueError(f"{what}: {key!r} is not a number in every run; {self._available(kind)}")
        raise ValueError(f"{what}: no {'drawn value' if kind == 'x' else 'metric'} {key!r} in "
                         f"{self.folder / self.source}; {self._available(kind)}")

    def _available(self, kind: str) -> str:
        if kind == "x":
            keys = self.x_keys
            if not keys:
                note = f" ({self.notes[0]})" if self.notes else ""
                return f"this sweep records no drawn values{note}"
            return "drawn values: " + ", ".join(_short(k) for k in keys)
        keys = self.metric_keys
        return "metrics: " + (", ".join(_short(k) for k in keys) if keys else "none")


def _short(key: str) -> str:
    return key[2:] if key[:2] in ("x.", "m.") else key


def _is_numeric(col: np.ndarray) -> bool:
    return col.dtype.kind in "fiub"


def _column(values: list) -> np.ndarray:
    """A float array if every value is a number or missing (None, NaN), else objects."""
    if all(v is None or (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool))
           for v in values):
        return np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    if all(v is None or isinstance(v, (bool, np.bool_)) for v in values) and any(v is not None for v in values):
        return np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def _flatten(prefix: str, value, into: dict) -> None:
    """Nested dicts become dotted keys, lists their entries ``.0``, ``.1``, ..."""
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}", v, into)
    elif isinstance(value, (list, tuple, np.ndarray)):
        for i, v in enumerate(value):
            _flatten(f"{prefix}.{i}", v, into)
    else:
        into[prefix] = value.item() if isinstance(value, np.generic) else value


def _from_rows(rows: list[dict]) -> dict:
    keys: dict = {}
    for r in rows:
        for k in r:
            keys.setdefault(k, None)
    return {k: _column([r.get(k) for r in rows]) for k in keys}


def load_sweep(folder) -> SweepData:
    """The runs of a sweep folder (see the module docstring); ValueError if it is not one."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such folder" if not folder.exists() else f"{folder}: not a folder")
    summary = _read_json(folder / SUMMARY) if (folder / SUMMARY).is_file() else {}
    if not isinstance(summary, dict):
        summary = {}
    if (folder / PARQUET).is_file():
        data = _load_parquet(folder, summary)
    elif (folder / JSONL).is_file():
        data = _load_jsonl(folder, summary)
    else:
        raise ValueError(f"{folder}: not a sweep folder (no {PARQUET} or {JSONL})")
    if not len(data):
        raise ValueError(f"{folder / data.source}: no runs recorded yet")
    return data


def _read_json(path: Path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read it ({exc.__class__.__name__}: {exc})") from None


def _load_parquet(folder: Path, summary: dict) -> SweepData:
    path = folder / PARQUET
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - pyarrow is installed with the sweep extra
        raise ValueError(f"{path}: reading Parquet needs pyarrow (pip install pyarrow)") from None
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises its own ArrowInvalid / OSError types
        raise ValueError(f"{path}: cannot read it ({exc.__class__.__name__}: {exc})") from None
    raw = table.to_pydict()
    n = table.num_rows
    rows: list[dict] = [{} for _ in range(n)]
    for name, values in raw.items():
        for i, v in enumerate(values):
            if isinstance(v, (dict, list, tuple)):
                _flatten(name, v, rows[i])
            else:
                rows[i][name] = v
    cols = _from_rows(rows)
    for need, default in (("run_id", None), ("status", "ok"), ("error", None)):
        if need not in cols:
            cols[need] = _column([str(i) if need == "run_id" else default for i in range(n)])
    cols["run_id"] = _column([None if v is None else str(v) for v in cols["run_id"]])
    cols["status"] = _column([("ok" if v is None else str(v)) for v in cols["status"]])
    return SweepData(folder, PARQUET, _ordered(cols), summary)


def _sweep_tag(folder: Path):
    """The identity hash of the sweep in ``folder`` (sweep.json), or None."""
    try:
        ident = json.loads((folder / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return ident.get("hash") if isinstance(ident, dict) else None


def _load_jsonl(folder: Path, summary: dict) -> SweepData:
    from .batch import select_records
    path = folder / JSONL
    notes = []
    records: dict = {}
    torn = 0
    try:
        with open(path, "rb") as fh:
            lines = fh.read().split(b"\n")
        # the sweep's records as every reader takes them (foreign and repeated lines ignored)
        records = {rec["index"]: rec for rec in select_records(path, None, _sweep_tag(folder))}
    except OSError as exc:
        raise ValueError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    what = "unreadable"
    if records:
        torn = sum(1 for line in lines if line.strip()) - len(records)
        lines, what = [], "unreadable, foreign or repeated"
    for line in lines:  # an older sweep's records (no id): the last record of a run wins
        if not line.strip():
            continue
        try:
            rec = json.loads(line.decode("utf-8"))
            index = int(rec["index"])
            m = rec["metrics"]
            if not isinstance(m, dict):
                raise TypeError
        except (UnicodeDecodeError, ValueError, KeyError, TypeError):
            torn += 1
            continue
        records[index] = rec  # the last record of a run wins (a resumed sweep may repeat one)
    if torn:
        notes.append(f"{torn} {what} line{'s' if torn > 1 else ''} of {JSONL} skipped")
    order = sorted(records)
    drawn, why = _drawn_values(folder, summary, order, records)
    if why:
        notes.append(why)
    rows = []
    for index in order:
        rec = records[index]
        m = rec["metrics"]
        status = str(m.get("status") or ("diverged" if m.get("diverged") else "ok"))
        row = {"run_id": str(rec.get("key") or index), "status": status, "error": m.get("message") or rec.get("error"),
               "index": float(index)}
        for k, v in (drawn.get(index) or {}).items():
            _flatten(f"x.{k}", v, row)
        for k, v in m.items():
            if k not in ("status", "switch_log"):
                _flatten(f"m.{k}", v, row)
        rows.append(row)
    cols = _from_rows(rows) if rows else {"run_id": _column([]), "status": _column([])}
    return SweepData(folder, JSONL, _ordered(cols), summary, notes)


def _drawn_values(folder: Path, summary: dict, order: list, records: dict) -> tuple[dict, str]:
    """{index: {key: value}} of the runs of an old-format sweep, and a note if not possible."""
    own = {i: records[i].get("x", records[i].get("values")) for i in order}
    if order and all(isinstance(v, dict) for v in own.values()):
        return own, ""
    vary, config, seed = summary.get("vary"), summary.get("config"), summary.get("seed", 0)
    if not vary or not config:
        return {}, f"{SUMMARY} does not say what was varied"
    try:
        from .scenario import Scenario
        from .sweep import _get, parse_variation
        cfg = Path(config)
        candidates = [cfg] if cfg.is_absolute() else [Path.cwd() / cfg, folder / cfg, folder.parent / cfg]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            return {}, f"the drawn values could not be recomputed: {config} not found"
        base = Scenario.from_toml(found)
        variations = [parse_variation(v) for v in vary]
        data = base.to_dict(complete=True)
        like = {v.key: _get(data, v.key) for v in variations}
        runs = max(int(summary.get("runs") or 0), (max(order) + 1) if order else 0)
        rng = np.random.default_rng(int(seed))
        drawn = {}
        for i in range(runs):
            drawn[i] = {v.key: v.draw(rng, like[v.key]) for v in variations}
        return drawn, ""
    except Exception as exc:  # an old folder whose config no longer parses: plot what there is
        return {}, f"the drawn values could not be recomputed ({exc})"


def _ordered(cols: dict) -> dict:
    first = [k for k in ("run_id", "status", "error") if k in cols]
    rest = [k for k in cols if k not in first]
    xs = [k for k in rest if k.startswith("x.")]
    ms = [k for k in rest if k.startswith("m.")]
    other = [k for k in rest if k not in xs and k not in ms]
    return {k: cols[k] for k in first + xs + ms + other}


# ----------------------------------------------------------------------------- the picture

def default_plot_keys(data: SweepData) -> tuple[str | None, str | None]:
    """The (x, y) a report draws: the first two drawn values that vary (y None if only one)."""
    varying = []
    for k in data.x_keys:
        col = data.columns[k]
        vals = {v for v in col.tolist() if v is not None and not (isinstance(v, float) and math.isnan(v))}
        if len(vals) > 1:
            varying.append(k)
    if not varying:
        return None, None
    return varying[0], (varying[1] if len(varying) > 1 else None)


_BASE: dict = {}  # folder -> the base config's [plant] and gains mode (sweep.json), for units


def _base_of(folder) -> tuple:
    key = str(folder)
    if key not in _BASE:
        plant, gains = {}, "given"
        try:
            ident = json.loads((Path(folder) / "sweep.json").read_text(encoding="utf-8"))["identity"]["base"]
            plant, gains = ident.get("plant") or {}, (ident.get("controller") or {}).get("gains", "given")
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
            pass
        _BASE[key] = (plant, gains)
    return _BASE[key]


def _label(key: str, folder=None) -> str:
    """The axis label of a column key: the short key and its unit (``plant.theta.0 [kg·m²]``)."""
    from ..units import config_parameter_units, key_unit, metric_unit, with_unit
    if key.startswith("m."):
        return with_unit(_short(key), metric_unit(key))
    plant, gains = _base_of(folder) if folder is not None else ({}, "given")
    units = config_parameter_units(plant) if plant else []
    return with_unit(_short(key), key_unit(key, units, gains))


def _positions(col: np.ndarray) -> tuple[np.ndarray, list | None]:
    """Numeric positions of an axis' values, and category names for a non-numeric one."""
    if _is_numeric(col):
        return col.astype(float), None
    names = sorted({str(v) for v in col.tolist() if v is not None})
    where = {n: i for i, n in enumerate(names)}
    return np.array([where.get(str(v), np.nan) if v is not None else np.nan for v in col], dtype=float), names


def _levels(x: np.ndarray) -> np.ndarray | None:
    """The distinct values of a grid axis (each used more than once, or few of them), else None."""
    finite = x[np.isfinite(x)]
    if not finite.size:
        return None
    levels = np.unique(finite)
    if len(levels) > MAX_GRID_LEVELS:
        return None
    if len(levels) < finite.size or len(levels) <= 2:  # values repeated: a grid (or seeds per value)
        return levels
    steps = np.diff(levels)  # one run per value: a grid if evenly spaced (random draws are not)
    scale = max(float(np.max(np.abs(levels))), 1e-300)
    if np.all(np.abs(steps - steps.mean()) <= 1e-6 * max(steps.mean(), scale * 1e-9)):
        return levels
    return None


def _edges_from_levels(levels: np.ndarray) -> np.ndarray:
    if len(levels) == 1:
        return np.array([levels[0] - 0.5, levels[0] + 0.5])
    mid = (levels[1:] + levels[:-1]) / 2
    return np.concatenate([[levels[0] - (mid[0] - levels[0])], mid, [levels[-1] + (levels[-1] - mid[-1])]])


def _bin_edges(x: np.ndarray, nbins: int) -> np.ndarray:
    lo, hi = float(np.min(x)), float(np.max(x))
    if lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    return np.linspace(lo, hi, nbins + 1)


def _baseline_values(data: SweepData, metric: str, baseline: SweepData, what: str) -> np.ndarray:
    """The baseline's ``metric`` for each run of ``data``, matched on the shared drawn values."""
    base_metric = baseline.resolve(_short(metric), "m", f"{what} ({baseline.folder})")
    shared = [k for k in data.x_keys if k in baseline.x_keys]
    # an axis whose values the two sweeps never share (e.g. the controller) is not a key
    keys = []
    for k in shared:
        a = {_key(v) for v in data.columns[k].tolist()}
        b = {_key(v) for v in baseline.columns[k].tolist()}
        if a & b:
            keys.append(k)
    if not shared:
        raise ValueError(f"{what}: {baseline.folder} varies none of the keys of {data.folder} "
                         f"({data._available('x')}; baseline: {baseline._available('x')})")
    if not keys:
        raise ValueError(f"{what}: no run of {baseline.folder} has the drawn values of a run of {data.folder} "
                         f"({', '.join(_short(k) for k in shared)} never agree; were both sweeps drawn with the "
                         "same --vary and --seed?)")
    sums: dict = {}
    bok = baseline.ok()
    bvals = baseline.columns[base_metric]
    for i in range(len(baseline)):
        if not bok[i] or not np.isfinite(bvals[i]):
            continue
        k = tuple(_key(baseline.columns[c][i]) for c in keys)
        s = sums.setdefault(k, [0.0, 0])
        s[0] += float(bvals[i])
        s[1] += 1
    out = np.full(len(data), np.nan)
    matched = 0
    for i in range(len(data)):
        k = tuple(_key(data.columns[c][i]) for c in keys)
        if k in sums:
            out[i] = sums[k][0] / sums[k][1]
            matched += 1
    if not matched:
        raise ValueError(f"{what}: no run of {baseline.folder} has the drawn values of a run of {data.folder} "
                         f"(matched on {', '.join(_short(k) for k in keys)}; were both sweeps drawn with the "
                         "same --vary and --seed?)")
    return out


def _key(v):
    if isinstance(v, float):
        return float(f"{v:.12g}") if math.isfinite(v) else None
    return v


def plot_sweep(folder, x: str, y: str | None = None, metric: str = "rms_error", ratio_to: str | None = None,
               title: str | None = None) -> Figure:
    """``metric`` of the sweep in ``folder`` against the drawn value ``x`` (a curve), or
    over ``x`` × ``y`` (a heat map).

    * curve: every run that finished is a point; for a grid (each x value used several
      times) the line is the median per value, for random draws the median per bin
      (about sqrt(runs) bins), with the 25-75 % band.  Runs that diverged or failed are
      red crosses along the top edge.
    * heat map: the median of the metric per cell; a grid's cells are its values,
      random draws are binned (about sqrt(runs / 3) bins per axis).  The runs are drawn
      as dots (red crosses for failed runs); an empty cell is left blank.  A positive
      metric spanning more than two decades gets a log colour scale.
    * ``ratio_to``: another metric column (``metric / ratio_to`` per run) or a baseline
      sweep folder (``metric`` here over the same metric there, runs matched on their
      shared drawn values: e.g. the hybrid controller's RMS error over adaptive SMC's,
      both swept with the same ``--vary`` and ``--seed``).  A ratio is drawn on a log
      scale centred on 1 (blue: below 1, red: above).

    Returns a :class:`matplotlib.figure.Figure`; ``fig.axes[0]`` is the plot (and
    ``fig.axes[1]`` the colour bar of a heat map), ``fig.hsmc_data`` the plotted arrays.
    """
    data = folder if isinstance(folder, SweepData) else load_sweep(folder)
    xk = data.resolve(x, "x", "x")
    yk = data.resolve(y, "x", "y") if y is not None else None
    if yk == xk:
        raise ValueError(f"y: {y!r} is the same key as x")
    mk = data.resolve(metric, "m", "metric")
    values = data.columns[mk].astype(float)
    label = _label(mk, data.folder)
    ratio = False
    if ratio_to is not None:
        rpath = Path(ratio_to)
        if rpath.is_dir():
            baseline = load_sweep(rpath)
            denom = _baseline_values(data, mk, baseline, "ratio_to")
            other = baseline.name if baseline.name != data.name else rpath.name
            label = f"{_short(mk)} ratio to {other}"
        else:
            try:
                rk = data.resolve(ratio_to, "m", "ratio_to")
            except ValueError as exc:
                raise ValueError(f"{exc} (or give a baseline sweep folder; {ratio_to!r} is not one)") from None
            denom = data.columns[rk].astype(float)
            label = f"{_short(mk)} / {_short(rk)}"
        with np.errstate(divide="ignore", invalid="ignore"):
            values = values / denom
        ratio = True

    ok = data.ok() & np.isfinite(values)
    failed = ~data.ok()
    xs, xnames = _positions(data.columns[xk])
    ys, ynames = _positions(data.columns[yk]) if yk else (None, None)
    good = ok & np.isfinite(xs) & (np.isfinite(ys) if yk else True)
    if not good.any():
        raise ValueError(f"metric: no run of {data.folder} has a finite {label} "
                         f"({int(failed.sum())} of {len(data)} runs diverged or failed)")
    heading = title if title is not None else (
        f"{data.name}: {label} over {_label(xk, data.folder)}" + (f" × {_label(yk, data.folder)}" if yk else ""))
    counts = f"{int(good.sum())} runs" + (f", {int(failed.sum())} diverged or failed" if failed.any() else "")
    if yk is None:
        fig = _curve(xs, values, good, failed, xnames, _label(xk, data.folder), label, ratio)
    else:
        fig = _heatmap(xs, ys, values, good, failed, xnames, ynames, _label(xk, data.folder),
                      _label(yk, data.folder), label, ratio)
    fig.suptitle(textwrap.fill(heading, 72) + f"\n({counts})", fontsize=11)
    fig.hsmc_data = {"x": xs[good], "y": None if ys is None else ys[good], "value": values[good],
                     "x_key": xk, "y_key": yk, "metric": mk, "label": label}
    return fig


def _style(ax) -> None:
    ax.grid(True, linewidth=0.4, alpha=0.4)
    ax.tick_params(labelsize=8)


def _categorical(ax, axis: str, names: list | None) -> None:
    if names is None:
        return
    ticks = list(range(len(names)))
    if axis == "x":
        ax.set_xticks(ticks, names, rotation=30 if max(map(len, names), default=0) > 8 else 0)
    else:
        ax.set_yticks(ticks, names)


def _log_ok(v: np.ndarray) -> bool:
    return bool(v.size and np.all(v > 0) and v.max() / v.min() > 100)


def _curve(xs, values, good, failed, xnames, xlabel, label, ratio) -> Figure:
    fig = Figure(figsize=(7.0, 4.4), layout="constrained")
    ax = fig.add_subplot()
    _style(ax)
    x, v = xs[good], values[good]
    ax.plot(x, v, linestyle="none", marker="o", markersize=3.5, alpha=0.55, color=POINT_COLOR, label="run")
    levels = _levels(x) if xnames is None else np.unique(x)
    if levels is not None:
        centers = levels
        groups = [v[x == c] for c in levels]
    else:
        nb = int(np.clip(round(math.sqrt(len(x))), 3, 30))
        edges = _bin_edges(x, nb)
        idx = np.clip(np.digitize(x, edges) - 1, 0, nb - 1)
        centers = (edges[1:] + edges[:-1]) / 2
        groups = [v[idx == b] for b in range(nb)]
    keep = [i for i, g in enumerate(groups) if g.size]
    c = np.asarray(centers, dtype=float)[keep]
    med = np.array([np.median(groups[i]) for i in keep])
    lo = np.array([np.quantile(groups[i], 0.25) for i in keep])
    hi = np.array([np.quantile(groups[i], 0.75) for i in keep])
    if xnames is not None:  # categories: no line between them, a median bar and the quartiles
        ax.errorbar(c, med, yerr=[med - lo, hi - med], fmt="_", color="black", markersize=22,
                    markeredgewidth=2.0, elinewidth=1.2, capsize=5, label="median, 25–75 %")
        ax.set_xlim(-0.5, len(xnames) - 0.5)
    else:
        if len(c) > 1:
            ax.fill_between(c, lo, hi, color="black", alpha=0.12, linewidth=0, label="25–75 %")
        ax.plot(c, med, color="black", linewidth=1.4, marker="." if len(c) < 30 else None,
                label="median" + ("" if levels is not None else " per bin"))
    if ratio:
        ax.axhline(1.0, color="0.35", linestyle="--", linewidth=0.9, label="ratio 1")
    use_log = _log_ok(v) or (ratio and v.size and np.all(v > 0))
    if use_log:
        ax.set_yscale("log")
    if failed.any():
        fx = xs[failed & np.isfinite(xs)]
        ax.plot(fx, np.ones_like(fx), transform=ax.get_xaxis_transform(), linestyle="none", marker="x",
                color=DIVERGED_COLOR, markersize=6, clip_on=False, label="diverged / failed")
    _categorical(ax, "x", xnames)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(label)
    ax.legend(fontsize=8, frameon=False, loc="best")
    return fig


def _cells(pos: np.ndarray, good: np.ndarray, names, n_good: int):
    """(edges, index of each value's cell, grid levels or None) of one heat-map axis; the
    cells come from the runs that finished."""
    finite = pos[good & np.isfinite(pos)]
    levels = np.unique(finite) if names is not None else _levels(finite)
    if levels is not None:
        edges = _edges_from_levels(levels)
        idx = np.searchsorted(levels, pos)
        idx = np.where(np.isfinite(pos), np.clip(idx, 0, len(levels) - 1), -1)
        return edges, idx, levels
    nb = int(np.clip(round(math.sqrt(max(n_good, 1) / 3)), 2, 25))
    edges = _bin_edges(finite, nb)
    idx = np.where(np.isfinite(pos), np.clip(np.digitize(pos, edges) - 1, 0, nb - 1), -1)
    return edges, idx, None


def _heatmap(xs, ys, values, good, failed, xnames, ynames, xlabel, ylabel, label, ratio) -> Figure:
    fig = Figure(figsize=(7.2, 5.6), layout="constrained")
    ax = fig.add_subplot()
    n_good = int(good.sum())
    xe, xi, xlev = _cells(xs, good, xnames, n_good)
    ye, yi, ylev = _cells(ys, good, ynames, n_good)
    grid = np.full((len(ye) - 1, len(xe) - 1), np.nan)
    for r in range(grid.shape[0]):
        for c in range(grid.shape[1]):
            sel = good & (xi == c) & (yi == r)
            if sel.any():
                grid[r, c] = np.median(values[sel])
    finite = grid[np.isfinite(grid)]
    if ratio and finite.size and np.all(finite > 0):
        span = max(float(np.max(np.abs(np.log10(finite)))), 0.05)
        norm, cmap = LogNorm(10 ** -span, 10 ** span), "RdBu_r"
    elif _log_ok(finite):
        norm, cmap = LogNorm(finite.min(), finite.max()), "viridis"
    else:
        norm, cmap = Normalize(finite.min(), finite.max() if finite.max() > finite.min() else finite.min() + 1), \
            "viridis"
    mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(grid), cmap=cmap, norm=norm, shading="flat")
    bar = fig.colorbar(mesh, ax=ax)
    bar.set_label(("median " if (xlev is None or ylev is None or n_good > grid.size) else "") + label, fontsize=9)
    bar.ax.tick_params(labelsize=8)
    ax.plot(xs[good], ys[good], linestyle="none", marker=".", markersize=2.5, color="white",
            markeredgecolor="black", markeredgewidth=0.3, alpha=0.7)
    handles = [Line2D([], [], linestyle="none", marker=".", color="white", markeredgecolor="black",
                      markersize=7, label="run")]
    bad = failed & np.isfinite(xs) & np.isfinite(ys)
    if bad.any():
        ax.plot(xs[bad], ys[bad], linestyle="none", marker="x", color=DIVERGED_COLOR, markersize=6)
        handles.append(Line2D([], [], linestyle="none", marker="x", color=DIVERGED_COLOR, label="diverged / failed"))
    if grid.size <= 64 and finite.size:
        for r in range(grid.shape[0]):
            for c in range(grid.shape[1]):
                if np.isfinite(grid[r, c]):
                    shade = mesh.cmap(mesh.norm(grid[r, c]))
                    dark = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] < 0.5
                    ax.text((xe[c] + xe[c + 1]) / 2, (ye[r] + ye[r + 1]) / 2, f"{grid[r, c]:.3g}",
                            ha="center", va="center", fontsize=7, color="white" if dark else "black")
    def limits(edges, pos):  # room for the failed runs outside the cells
        lo, hi = float(edges[0]), float(edges[-1])
        out = pos[bad]
        if out.size:
            pad = 0.03 * (hi - lo)
            lo, hi = min(lo, float(out.min()) - pad), max(hi, float(out.max()) + pad)
        return lo, hi

    ax.set_xlim(*limits(xe, xs))
    ax.set_ylim(*limits(ye, ys))
    _categorical(ax, "x", xnames)
    _categorical(ax, "y", ynames)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.tick_params(labelsize=8)
    ax.set_facecolor("0.93")
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    fig.hsmc_grid = grid
    return fig


# ----------------------------------------------------------------------------- the CLI body

def _error(message: str) -> None:
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


#: the image formats ``hsmc plot --out`` writes, by suffix
PLOT_SUFFIXES = (".png", ".svg", ".pdf")


def cli_plot(folder, x, y=None, metric: str = "rms_error", out=None, ratio_to=None) -> int:
    """``hsmc plot FOLDER --x KEY [--y KEY] [--metric M] [--ratio-to M_OR_DIR] [--out FILE]``.

    Writes the figure (PNG, or PDF / SVG by the suffix of ``out``; default
    ``FOLDER/plot_<metric>_<x>[_<y>].png``) atomically and prints its path.  Returns the
    exit code: 0 written; 2 bad input (no such folder or key, nothing to plot, ``out`` not
    writable), with a one-line ``error: ...`` on stderr and never a traceback."""
    try:
        folder = Path(folder)
        if out is not None and not Path(out).is_dir() and Path(out).suffix.lower() not in PLOT_SUFFIXES:
            _error(f"--out: {out}: the file name must end in {', '.join(PLOT_SUFFIXES)} (the image format)")
            return 2
        fig = plot_sweep(folder, x, y, metric, ratio_to=None if ratio_to in (None, "") else str(ratio_to))
        if out is None:
            parts = [_safe(_short(fig.hsmc_data["metric"])), _safe(_short(fig.hsmc_data["x_key"]))]
            if fig.hsmc_data["y_key"]:
                parts.append(_safe(_short(fig.hsmc_data["y_key"])))
            if ratio_to:
                parts.append("ratio")
            out = folder / ("plot_" + "_".join(parts) + ".png")
        out = Path(out)
        if out.is_dir():
            _error(f"--out: {out} is a folder; give a file name such as {out / 'plot.png'}")
            return 2
        if not out.parent.is_dir():
            _error(f"--out: cannot write {out} ({out.parent} is not a folder)")
            return 2
        from ..sim.plots import save_figure
        save_figure(fig, out)
    except ValueError as exc:
        _error(str(exc))
        return 2
    except OSError as exc:
        _error(f"cannot write {getattr(exc, 'filename', None) or out}: {exc.strerror or exc}")
        return 2
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except Exception as exc:  # noqa: BLE001 - a CLI never shows a traceback
        _error(f"plot failed: {exc.__class__.__name__}: {exc}")
        return 2
    print(f"wrote {out}", flush=True)
    return 0


def _safe(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "-" for ch in text)[:60]
