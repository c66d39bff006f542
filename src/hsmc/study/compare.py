"""``hsmc compare``: controllers side by side (issue 16, item 4).  The contract:

1. **The quick form** (configs on the command line, or a comparison file with ``configs``):
   :func:`load_entries` validates every config first (``Scenario.from_toml``: ``load_config`` and
   ``check_consistency``; then its components are built, so a bad gain is refused here too) and
   says in one warning line when their durations or metrics windows differ.
2. :func:`run_entries` runs them (``run_batch``, all cores) and :func:`build_result` gathers, per
   config, its controller kind and the gains it ran with (:func:`gains_of`), its metrics
   (``study.metrics``, the numbers ``hsmc run`` writes into metrics.json, to the bit) and the
   ratio of each to the first config's.
3. :func:`write_outputs` writes ``compare.json``, ``compare.md``, ``compare.png`` (the error and
   torque norms overlaid) and, with seeds, ``compare_box.png``; each atomically, all of them only
   once every run is done.
4. With ``seeds = N`` every config runs with ``simulation.noise.seed = 0 .. N-1``; each metric is
   then the mean over the seeds with the half-width of its 95 % confidence interval, Student's t:
   ``t.ppf(0.975, n - 1) * std(ddof=1) / sqrt(n)`` over the n seeds whose value is finite
   (:func:`confidence`; std is exactly 0 when the values are equal).
5. Bad input is :class:`CompareError`, one line naming the file and the field.
6. **The grid** (a comparison file with ``scenarios``, :func:`load_grid`): each (scenario,
   controller, condition, seed) is one run; a controller's or condition's ``set`` (dotted keys)
   applies on top of the scenario exactly as ``--set`` does (``apply_settings``), in the order
   file, top-level ``set``, ``--set``, controller, condition, ``simulation.noise.seed``; a changed
   ``SECTION.kind`` drops the keys the new kind does not take.  Any key the config schema accepts
   works: nothing here knows the fields.
7. Every cell is validated (schema, consistency, components) before any run and before OUT is
   made; a bad field is one line naming the comparison file, the part of it responsible and the
   config's field.
8. :func:`run_grid` runs on the sweep machinery: ``run_batch`` with OUT/compare.jsonl as its
   checkpoint (strict records, tagged), a ``SweepFolder`` identity and lock (a changed grid is
   refused, ``force_new`` starts fresh), the ``stop`` event, a Dask client, a progress callback.
   The same file gives the same numbers, resumed or not (the runs are deterministic; records are
   strict JSON float64).
9. :func:`run_extras` adds, per run, from its trajectory: ∫τᵀτ dt, the peak error after each
   parameter jump and the time to re-identify within one candidate (:func:`reidentification`);
   they are recorded with the run's metrics.
10. :func:`build_grid_result` gives per cell the mean and 95 % CI over seeds of every metric, the
    gains (:func:`gains_of`), the ratio to the first controller in the same scenario and
    condition, and the fair-tuning statement (:func:`tuning`: are λ, K_d, φ shared?).
11. :func:`write_grid_outputs` writes results.parquet (one row per run, from the records), per
    scenario and condition the box plots and the traces (seed 0), compare.md, and compare.json
    last; each atomically, all after every run has ended.
12. float64 throughout; functions of at most 100 lines.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._io import atomic_open
from .config import ConfigError, apply_settings, read_toml
from .scenario import Scenario

__all__ = ["CompareError", "Entry", "CompareFile", "is_compare_file", "load_compare_file", "load_entries",
           "run_entries", "build_result", "write_outputs", "markdown", "confidence", "METRICS", "WINDOW_METRICS",
           "GAINS", "OUTPUTS", "MAX_SEEDS", "Grid", "Cell", "Arm", "is_grid_file", "load_grid", "run_grid",
           "run_extras", "build_grid_result", "grid_table", "grid_markdown", "write_grid_outputs"]

#: whole-run metrics of ``study.metrics`` shown, with their units
METRICS = {"rms_error": "rad", "peak_error": "rad", "iae": "rad s", "control_effort": "(N m)^2",
           "chattering": "N m/s", "peak_torque": "N m", "switches": "", "resets": "", "final_candidate": ""}
#: per-window metrics of ``study.metrics``
WINDOW_METRICS = {"rms_error": "rad", "iae": "rad s", "peak_error": "rad", "control_effort": "(N m)^2",
                  "chattering": "N m/s", "peak_torque": "N m"}
#: the gains reported per controller, where the controller has them (config key: controller attribute)
GAINS = ("lam", "kd", "k", "phi", "gamma", "kp", "k1", "k2")
#: no ratio for these (an index, not an amount)
NO_RATIO = ("final_candidate",)
OUTPUTS = ("compare.json", "compare.md", "compare.png")
MAX_SEEDS = 10_000


class CompareError(ValueError):
    """Bad input to a comparison: the message is one line naming the file and field."""


@dataclass
class Entry:
    """One config of the comparison: its label, file, and the scenarios it runs (one, or one per seed)."""

    label: str
    path: Path
    scenarios: list
    warnings: list = field(default_factory=list)

    @property
    def scenario(self) -> Scenario:
        return self.scenarios[0]


def _named(path: Path, exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return text if text.startswith(str(path)) else f"{path}: {text}"


def _load_one(path: Path, settings, seeds: int | None) -> tuple[Scenario, list]:
    """The validated scenario of ``path`` (its components built) and its warnings; CompareError."""
    try:
        sc = Scenario.from_toml(path, settings)
        if seeds is not None:
            _check_noise(path, settings, sc)
        sc.components()
        return sc, list(sc.warnings())
    except ConfigError as exc:
        raise CompareError(_named(path, exc)) from None
    except (ValueError, OSError) as exc:  # a component's own check, a MuJoCo model, an unreadable URDF
        raise CompareError(_named(path, exc)) from None


def _check_noise(path: Path, settings, sc: Scenario) -> None:
    """--seeds needs a [simulation.noise] table (in the file or made by --set) with some noise."""
    data = apply_settings(read_toml(path), settings)
    if not isinstance(data.get("simulation"), dict) or "noise" not in data["simulation"]:
        raise ConfigError("simulation.noise", "--seeds varies simulation.noise.seed, and this config has no "
                                              "[simulation.noise] table (add one, or --set simulation.noise.q=...)",
                          str(path))
    nz = sc.config.simulation.noise
    if not (np.any(np.asarray(nz.q, float) > 0) or np.any(np.asarray(nz.dq, float) > 0)):
        raise ConfigError("simulation.noise", "q and dq are 0: every seed would give the same run", str(path))


def _labels(scenarios) -> list[str]:
    """The configs' names, made unique (``name``, ``name#2``, ...)."""
    seen: dict = {}
    out = []
    for sc in scenarios:
        seen[sc.name] = seen.get(sc.name, 0) + 1
        out.append(sc.name if seen[sc.name] == 1 else f"{sc.name}#{seen[sc.name]}")
    return out


def load_entries(paths, settings=(), seeds: int | None = None) -> tuple[list[Entry], list[str]]:
    """Every config validated before anything runs; returns the entries and the comparison's
    warnings (one line when durations or metrics windows differ).  CompareError (one line
    naming the file and field) for fewer than 2 configs, a bad config or a bad ``seeds``."""
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise CompareError(f"configs: give at least 2 configs to compare (got {len(paths)})")
    if seeds is not None and (isinstance(seeds, bool) or not 2 <= int(seeds) <= MAX_SEEDS):
        raise CompareError(f"--seeds: needs 2 to {MAX_SEEDS} seeds for a confidence interval (got {seeds})")
    loaded = [_load_one(p, tuple(settings or ()), seeds) for p in paths]
    labels = _labels([sc for sc, _ in loaded])
    entries = []
    for label, path, (sc, warns) in zip(labels, paths, loaded):
        scs = [sc] if seeds is None else [sc.with_overrides({"simulation.noise.seed": s}) for s in range(seeds)]
        entries.append(Entry(label, path, scs, warns))
    return entries, _differences(entries)


def _differences(entries) -> list[str]:
    """One line when the configs' durations or metrics windows differ (else none)."""
    parts = []
    durations = {e.label: e.scenario.config.simulation.duration for e in entries}
    if len(set(durations.values())) > 1:
        parts.append("durations (" + ", ".join(f"{k} {v:g} s" for k, v in durations.items()) +
                     "; whole-run metrics cover different spans)")
    windows = {e.label: dict(e.scenario.config.metrics.windows) for e in entries}
    if len({tuple(sorted((k, tuple(v)) for k, v in w.items())) for w in windows.values()}) > 1:
        parts.append("metrics windows (" + "; ".join(
            f"{k}: " + (", ".join(f"{n} [{a:g}, {b:g})" for n, (a, b) in w.items()) or "none")
            for k, w in windows.items()) + "; a window a config lacks is blank in its column)")
    return ["the configs differ in " + " and in ".join(parts)] if parts else []


# ----------------------------------------------------------------------------- COMPARE.toml

#: the keys of a comparison file
FILE_KEYS = ("name", "description", "configs", "seeds", "set")
CHECKPOINT = "compare.jsonl"


@dataclass
class CompareFile:
    """A comparison file: the configs (paths relative to the file), the settings applied to
    every config, the seeds (None: one run each)."""

    path: Path
    name: str
    configs: list
    settings: tuple
    seeds: int | None


def is_compare_file(path) -> bool:
    """Whether ``path`` is a TOML comparison file (a top-level ``configs`` list), not a scenario."""
    try:
        return isinstance(read_toml(path).get("configs"), list)
    except (ConfigError, OSError):
        return False


def load_compare_file(path, settings=(), seeds: int | None = None) -> CompareFile:
    """Read and check a comparison file; ``settings`` (--set) come after the file's ``set``,
    ``seeds`` (--seeds) replaces the file's.  ConfigError naming the file and the key."""
    path = Path(path)
    data = read_toml(path)
    src = str(path)
    for key in data:
        if key not in FILE_KEYS:
            raise ConfigError(key, f"unknown key in a comparison file (expected {', '.join(FILE_KEYS)})", src)
    configs = data.get("configs")
    if not isinstance(configs, list) or not all(isinstance(c, str) and c for c in configs):
        raise ConfigError("configs", "must be a list of scenario file paths (relative to this file)", src)
    given = data.get("set", [])
    if not isinstance(given, list) or not all(isinstance(x, str) for x in given):
        raise ConfigError("set", 'must be a list of "KEY=VALUE" strings, as --set takes', src)
    file_seeds = data.get("seeds")
    if file_seeds is not None and (isinstance(file_seeds, bool) or not isinstance(file_seeds, int)):
        raise ConfigError("seeds", f"must be a whole number of seeds (got {file_seeds!r})", src)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise ConfigError("name", "must be a string", src)
    return CompareFile(path, name, [path.parent / c for c in configs], tuple(given) + tuple(settings or ()),
                       file_seeds if seeds is None else seeds)


def identity_hash(entries) -> str:
    """A hash of every run of the comparison (the resolved configs of each seed), the tag of
    its records in compare.jsonl."""
    import hashlib
    import json
    text = json.dumps([[sc.to_dict() for sc in e.scenarios] for e in entries], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- running

def run_entries(entries, workers: int | None = None, progress=None, checkpoint=None, resumed=None, stop=None):
    """Run every scenario: returns (metrics, trajectories) per entry, the metrics a list over
    seeds and the trajectory that of the first scenario (seed 0).  Ctrl-C, or ``stop`` (a
    :class:`threading.Event`) once set, raises KeyboardInterrupt once the runs under way
    end (``run_batch``).

    With ``checkpoint`` (a JSON-lines file, the comparison file's form) the runs of seeds
    1 .. N-1 are recorded there as they end, tagged with :func:`identity_hash`, and a later
    call skips those already recorded (resumed); their metrics come back as recorded (strict
    JSON: the same float64 values).  The first run of each config is always computed (its
    trajectory is plotted).  ``resumed`` (a list) receives the number of runs resumed."""
    from .batch import run_batch
    total = sum(len(e.scenarios) for e in entries)
    done = [0]

    def tick(k, _total):
        if progress is not None:
            progress(done[0] + k, total)

    def stopped():
        if stop is not None and stop.is_set():
            raise KeyboardInterrupt

    first = run_batch([e.scenario for e in entries], workers=workers, keep_trajectories=True, progress=tick,
                      stop=stop)
    stopped()
    done[0] = len(entries)
    rest_scs = [sc for e in entries for sc in e.scenarios[1:]]
    kw = {} if checkpoint is None else {"checkpoint": checkpoint, "tag": identity_hash(entries)}
    later = run_batch(rest_scs, workers=workers, progress=tick, stop=stop, **kw) if rest_scs else None
    stopped()
    rest = later.metrics if later is not None else []
    if resumed is not None:
        resumed.append(later.resumed if later is not None else 0)
    metrics, k = [], 0
    for i, e in enumerate(entries):
        more = len(e.scenarios) - 1
        metrics.append([first.metrics[i]] + list(rest[k:k + more]))
        k += more
    return metrics, list(first.trajectories)


# ----------------------------------------------------------------------------- the result

def _vector(x) -> list:
    return [float(v) for v in np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel()]


def gains_of(sc: Scenario) -> dict:
    """The controller's kind and gains: as configured (``gains`` mode, scalars or per joint)
    and as applied (per joint / parameter, after ``gains = "scaled"``), for lam, kd, k, phi,
    gamma where the controller has them (computed torque has no gamma; classical SMC's is 0)."""
    c = sc.config.controller
    ctrl = sc.components().controller
    base = getattr(ctrl, "base", ctrl)
    configured = {g: getattr(c, g) for g in GAINS if getattr(c, g, None) is not None}
    applied = {g: _vector(getattr(base, g)) for g in GAINS if getattr(base, g, None) is not None}
    if c.kind == "computed_torque":
        configured.pop("gamma", None)
        applied.pop("gamma", None)
    out = {"kind": c.kind, "boundary": getattr(c, "boundary", None), "gains_mode": c.gains,
           "configured": configured, "applied": applied}
    if c.kind == "hybrid":
        out["candidates"] = int(len(ctrl.thetas) - 1)
        out["supervisor"] = c.supervisor.algorithm
        out["criterion"] = c.criterion.kind
        cc = c.candidates  # the candidates' own K_i, phi_i when the config gives them (else the base's)
        out["candidate_gains"] = {g: (None if getattr(cc, g) is None else getattr(cc, g)) for g in ("k", "phi")}
    return out


def flat_metrics(m: dict, hybrid: bool) -> dict:
    """The compared metrics of one run's metrics dict, flat: ``rms_error``, ...,
    ``windows.<name>.<metric>``, ``limit_violations.<kind>`` (samples; with the robot's limits).
    ``final_candidate`` is None for a controller that is not hybrid.  Values as computed."""
    if m.get("status") == "error":
        return {}
    out = {k: m.get(k) for k in METRICS}
    if not hybrid:
        out["final_candidate"] = None
    for name, w in (m.get("windows") or {}).items():
        for k in WINDOW_METRICS:
            out[f"windows.{name}.{k}"] = w.get(k)
    for kind, v in (m.get("limit_violations") or {}).items():
        out[f"limit_violations.{kind}"] = None if v is None else v.get("samples")
    return out


def _finite(x) -> bool:
    return x is not None and not isinstance(x, bool) and math.isfinite(float(x))


def confidence(values) -> dict:
    """Mean, std (ddof 1; exactly 0 when the values are equal), n and the 95 % CI half-width
    (Student t) of the finite values."""
    from scipy.stats import t as student_t
    v = np.array([float(x) for x in values if _finite(x)], dtype=np.float64)
    n = int(v.size)
    mean = float(v.mean()) if n else None
    # equal values (seeds that do not change the run): 0, not the rounding of their mean (1e-17)
    std = (0.0 if np.all(v == v[0]) else float(v.std(ddof=1))) if n > 1 else None
    ci = float(student_t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else None
    return {"mean": mean, "ci95": ci, "std": std, "n": n,
            "low": None if ci is None else mean - ci, "high": None if ci is None else mean + ci}


def _ratio(x, ref):
    if not (_finite(x) and _finite(ref)) or float(ref) == 0.0:
        return None
    return float(x) / float(ref)


def _keys(rows) -> list[str]:
    """Every metric key of the rows, in first-seen order."""
    return list(dict.fromkeys(k for r in rows for k in r))


def build_result(entries, metrics, settings=(), warnings=(), seeds: int | None = None, trajectories=None,
                 name: str | None = None) -> dict:
    """The comparison as JSON-ready data (compare.json); with ``trajectories`` (the first run of
    each config) also each config's reset log: time, source and target candidate."""
    configs = []
    for i, (e, runs) in enumerate(zip(entries, metrics)):
        hybrid = e.scenario.config.controller.kind == "hybrid"
        flats = [flat_metrics(m, hybrid) for m in runs]
        row = {"name": e.label, "scenario": e.scenario.name, "path": str(e.path),
               "description": e.scenario.config.description, "controller": gains_of(e.scenario),
               "duration": e.scenario.config.simulation.duration,
               "status": [m.get("status", "ok") for m in runs] if seeds else runs[0].get("status", "ok"),
               "sim_path": runs[0].get("path"), "warnings": list(e.warnings)}
        errors = [m.get("error") or m.get("message") for m in runs if m.get("status", "ok") != "ok"]
        if errors:
            row["errors"] = errors
        if seeds is None:
            row["metrics"] = flats[0]
            if hybrid and runs[0].get("status") != "error":
                row["final_candidate_label"] = e.scenario.candidate_label(runs[0].get("final_candidate"))
        else:
            row["seeds"] = list(range(seeds))
            row["metrics"] = {k: {**confidence([f.get(k) for f in flats]), "values": [f.get(k) for f in flats]}
                              for k in _keys(flats)}
        tr = trajectories[i] if trajectories is not None else None
        if tr is not None and e.scenario.config.controller.kind == "hybrid":
            tail = "_seed0" if seeds else ""
            row["resets_log" + tail] = [
                {"t": float(r.t), "source": int(r.source), "target": int(r.target)} for r in tr.switches]
            row["reidentification" + tail] = reidentification(e.scenario, tr)
        configs.append(row)
    _add_ratios(configs, seeds is not None)
    return {"kind": "compare", "name": name, "seeds": seeds, "settings": list(settings or ()), "warnings": list(warnings),
            "keys": _keys([c["metrics"] for c in configs]), "units": _units(configs), "configs": configs}


def _spacing(sc, thetas) -> np.ndarray:
    """One candidate's spacing per parameter: the family's step (grid, diagonal), or for a
    list the smallest max-norm distance between two distinct candidates."""
    cc = sc.config.controller.candidates
    p = thetas.shape[1]
    if cc.kind in ("grid", "diagonal"):
        return np.broadcast_to(np.asarray(cc.step, dtype=np.float64), (p,)).copy()
    cand = thetas[1:]
    d = np.abs(cand[:, None, :] - cand[None, :, :]).max(axis=2)
    d = d[d > 0]
    return np.full(p, d.min() if d.size else np.inf)


def reidentification(sc, traj) -> list[dict]:
    """Per parameter jump of the plant: the time after it from which the candidate in the loop
    lies within one candidate spacing of the plant's new theta (every parameter the candidates
    model: with friction in the model, the payload's) and stays
    there until the next jump (or the end); None if it never does."""
    ctrl = sc.components().controller
    p = getattr(ctrl.model, "p_base", ctrl.model.p)  # with friction in the model: the payload's entries
    thetas = np.asarray(ctrl.thetas, dtype=np.float64)[:, :p]
    tol = _spacing(sc, thetas)
    events = sc.components().events
    end = traj.t[-1] + traj.period if len(traj.t) else 0.0
    out = []
    for k, ev in enumerate(events):
        stop = events[k + 1].time if k + 1 < len(events) else end
        sl = traj.window_slice(ev.time, stop)
        cand, t = traj.candidate[sl].astype(np.int64), traj.t[sl]
        near = np.all(np.abs(thetas - np.asarray(ev.theta, dtype=np.float64)[:p]) <= tol * (1 + 1e-9), axis=1)
        near[0] = False  # the initial controller is no candidate
        bad = np.flatnonzero(~near[np.clip(cand, 0, len(near) - 1)])
        first = 0 if bad.size == 0 else int(bad[-1]) + 1
        out.append({"time": float(ev.time), "theta": [float(x) for x in ev.theta], "within": tol.tolist(),
                    "seconds": float(t[first] - ev.time) if first < len(t) else None,
                    "candidate_then": int(cand[first]) if first < len(t) else None})
    return out


def _value(cell, seeded: bool):
    return (cell or {}).get("mean") if seeded else cell


def _add_ratios(configs, seeded: bool) -> None:
    """``ratio[key]`` = the config's value (mean, with seeds) / the first config's."""
    ref = configs[0]["metrics"]
    for c in configs:
        c["ratio"] = {k: (None if k.rsplit(".", 1)[-1] in NO_RATIO else
                          _ratio(_value(v, seeded), _value(ref.get(k), seeded)))
                      for k, v in c["metrics"].items()}


def _units(configs) -> dict:
    out = {}
    for c in configs:
        for k in c["metrics"]:
            last = k.rsplit(".", 1)[-1]
            out[k] = WINDOW_METRICS.get(last, "") if k.startswith("windows.") else METRICS.get(last, "samples")
    return out


# ----------------------------------------------------------------------------- Markdown

def _num(x) -> str:
    if x is None:
        return "–"
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    x = float(x)
    return "NaN" if math.isnan(x) else f"{x:.4g}"


def _vec(v) -> str:
    v = _vector(v)
    return _num(v[0]) if len(set(v)) == 1 else "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def gains_rows(result) -> tuple[list, list]:
    """(header, rows) of the gains table: each config's controller and the gains it ran with."""
    header = ["config", "controller", "gains", *GAINS]
    rows = []
    for c in result["configs"]:
        ct = c["controller"]
        kind = ct["kind"] + (f" ({ct['supervisor']}, {ct['criterion']}, {ct['candidates']} candidates)"
                             if ct["kind"] == "hybrid" else "")
        conf = ct.get("configured", {})
        mode = ct["gains_mode"] + (f" (kd {_vec(conf['kd'])}, k {_vec(conf['k'])} x 1/(M^-1)_jj at q0)"
                                   if ct["gains_mode"] == "scaled" and "kd" in conf and "k" in conf else "")
        rows.append([c["name"], kind, mode] + [_vec(ct["applied"][g]) if g in ct["applied"] else "–"
                                               for g in GAINS])
    return header, rows


def _cell(c, key, seeded: bool, first: bool) -> str:
    v = c["metrics"].get(key)
    if key == "final_candidate" and not seeded and c.get("final_candidate_label"):
        return c["final_candidate_label"]
    if seeded:
        v = v or {}
        if key == "final_candidate":
            vals = [x for x in v.get("values", []) if x is not None]
            if not vals:
                return "–"
            top = max(set(vals), key=vals.count)
            return f"{top} ({vals.count(top)}/{len(v['values'])} seeds)"
        text = _num(v.get("mean")) + ("" if v.get("ci95") is None else f" ± {_num(v['ci95'])}")
    else:
        text = _num(v)
    r = c["ratio"].get(key)
    return text if first or r is None else f"{text} ({r:.3g}x)"


def metric_rows(result) -> tuple[list, list]:
    """(header, rows) of the metrics table: a row per metric, a column per config."""
    seeded = bool(result["seeds"])
    header = ["metric", "unit"] + [c["name"] for c in result["configs"]]
    rows = [[k, result["units"].get(k, "")] +
            [_cell(c, k, seeded, i == 0) for i, c in enumerate(result["configs"])] for k in result["keys"]]
    return header, rows


def reidentification_rows(result):
    """(header, rows) of the re-identification table (a row per hybrid config), or None."""
    tail = "_seed0" if result["seeds"] else ""
    rows_in = [(c["name"], c.get("reidentification" + tail)) for c in result["configs"]]
    rows_in = [(n, r) for n, r in rows_in if r]
    if not rows_in:
        return None
    jumps = max(len(r) for _, r in rows_in)
    first = rows_in[0][1]
    header = ["config"] + [f"jump {k + 1} at {first[k]['time']:g} s to {_vec(first[k]['theta'])}"
                           if k < len(first) else f"jump {k + 1}" for k in range(jumps)]
    rows = [[n] + [("never" if x["seconds"] is None else f"{x['seconds']:.3g} s") for x in r]
            + [""] * (jumps - len(r)) for n, r in rows_in]
    return header, rows


def _md_table(header, rows) -> str:
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(map(esc, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines)


def markdown(result) -> str:
    """compare.md: the gains table and the metrics table, with how to read them."""
    seeded = result["seeds"]
    names = ", ".join(c["name"] for c in result["configs"])
    out = [f"# Comparison: {result['name']} ({names})" if result.get("name") else f"# Comparison: {names}", ""]
    if result["settings"]:
        out += ["Settings applied to every config: " + ", ".join(f"`--set {s}`" for s in result["settings"]), ""]
    out += [f"- {c['name']}: `{c['path']}`, status {c['status'] if not seeded else _statuses(c['status'])}"
            for c in result["configs"]]
    out += ["", "## Controllers and the gains they ran with", "",
            "Applied gains: per joint (per parameter for gamma) after `gains = \"scaled\"`; one number when every "
            "joint has it.", "", _md_table(*gains_rows(result)), "", "## Metrics", ""]
    if seeded:
        out += [f"Mean ± half-width of the 95 % confidence interval over {seeded} seeds "
                f"(simulation.noise.seed = 0 .. {seeded - 1}; Student t). "]
    out += ["In parentheses: the ratio to the first config's value" + (" (of the means)" if seeded else "") +
            " (below 1: smaller than the first). Window metrics are `windows.<name>.<metric>`.", "",
            _md_table(*metric_rows(result)), ""]
    reid = reidentification_rows(result)
    if reid is not None:
        out += ["## Re-identification after each parameter jump" + (" (seed 0)" if seeded else ""), "",
                "Seconds after the jump from which the candidate in the loop stays within one candidate spacing "
                "of the plant's new parameters until the next jump (`never`: it does not); hybrid configs only.",
                "", _md_table(*reid), ""]
    out += [f"Warning: {w}" for w in result["warnings"]]
    return "\n".join(out).rstrip() + "\n"


def _statuses(statuses) -> str:
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    return ", ".join(f"{v} {k}" for k, v in counts.items())


# ----------------------------------------------------------------------------- figures

def plot_traces(entries, trajectories, seeded: bool = False):
    """compare.png: the error norm |e(t)| and the torque norm |tau(t)| of every config on shared
    axes (seed 0 with seeds), the plant's parameter jumps as dash-dot lines, each config's
    resets as ticks at the top of the error panel."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from ..sim.plots import DPI, EVENT_COLOR
    fig = Figure(figsize=(10, 6.4), layout="constrained", dpi=DPI)
    ax_e, ax_t = fig.subplots(2, 1, sharex=True)
    events = set()
    handles = []
    for i, (e, tr) in enumerate(zip(entries, trajectories)):
        color = f"C{i % 10}"
        if tr is None or not len(tr.t):
            continue
        z = 3 + len(entries) - i  # the first config on top (the reference of the ratios)
        ax_e.plot(tr.t, np.linalg.norm(tr.e, axis=1), color=color, linewidth=0.9, zorder=z)
        ax_t.plot(tr.t, np.linalg.norm(tr.tau, axis=1), color=color, linewidth=0.9, zorder=z)
        resets = [r.t for r in tr.switches]
        if resets:
            ax_e.vlines(resets, 0.95 - 0.03 * i, 1.0 - 0.03 * i, transform=ax_e.get_xaxis_transform(),
                        colors=color, linewidths=0.8)
        events.update(float(x) for x in tr.event_times or ())
        handles.append(Line2D([], [], color=color, label=e.label + (" (diverged)" if tr.diverged else "")))
    for ax in (ax_e, ax_t):
        if events:
            ax.vlines(sorted(events), 0.0, 1.0, transform=ax.get_xaxis_transform(), colors=EVENT_COLOR,
                      linestyles="-.", linewidths=1.0, alpha=0.75)
        ax.grid(True, linewidth=0.4, alpha=0.4)
    ax_e.set_yscale("log")
    ax_e.set_ylabel("|e(t)| [rad]")
    ax_t.set_ylabel("|τ(t)| [N·m]")
    ax_t.set_xlabel("t [s]")
    if events:
        handles.append(Line2D([], [], color=EVENT_COLOR, linestyle="-.", label="parameter jump (plant)"))
    handles.append(Line2D([], [], color="0.3", linewidth=0.8, label="ticks at top: estimator resets"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 5), fontsize=8, frameon=False)
    fig.suptitle("error and torque norms (Euclidean over the joints)" + (", seed 0" if seeded else ""), fontsize=10)
    return fig


def _box_figure(panels: int, dpi):
    """A figure of ``panels`` box-plot axes, four per row (the unused ones hidden)."""
    from matplotlib.figure import Figure
    ncols = 4
    nrows = max(1, math.ceil(panels / ncols))
    fig = Figure(figsize=(3.2 * ncols, 2.5 * nrows), layout="constrained", dpi=dpi)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax in axes[panels:]:
        ax.set_visible(False)
    return fig, axes


def _box_panel(ax, cells, key, names, title, fontsize, log_apart: bool):
    """One metric's box per cell (its finite values over the seeds); ``log_apart``: a log axis
    where the values are more than 20 times apart."""
    data = [np.array([float(x) for x in (c["metrics"].get(key) or {}).get("values", []) if _finite(x)])
            for c in cells]
    ax.boxplot([d if d.size else np.array([np.nan]) for d in data], tick_labels=names)
    every = np.concatenate(data)
    if log_apart and every.size and every.min() > 0 and every.max() > 20 * every.min():  # controllers orders apart
        ax.set_yscale("log")
    ax.set_title(title, fontsize=fontsize)
    ax.tick_params(labelsize=7)
    ax.tick_params(axis="x", labelrotation=20)
    ax.grid(True, axis="y", linewidth=0.4, alpha=0.4)


def plot_boxes(result):
    """compare_box.png: a box per config over the seeds, one panel per metric."""
    from ..sim.plots import DPI
    keys = [k for k in result["keys"] if k.rsplit(".", 1)[-1] not in NO_RATIO]
    fig, axes = _box_figure(len(keys), DPI)
    names = [c["name"] for c in result["configs"]]
    for ax, k in zip(axes, keys):
        _box_panel(ax, result["configs"], k, names, f"{k} [{result['units'].get(k) or '-'}]", 8, log_apart=False)
    fig.suptitle(f"{result['seeds']} seeds per config (simulation.noise.seed = 0 .. {result['seeds'] - 1})",
                 fontsize=10)
    return fig


# ----------------------------------------------------------------------------- writing

def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def write_outputs(result, entries, trajectories, out) -> list[Path]:
    """Render everything in memory, then write each file atomically into ``out`` (created);
    returns the paths.  An error while rendering writes nothing."""
    from .batch import strict_json
    import json
    files = {"compare.json": (json.dumps(strict_json(result), indent=2, allow_nan=False) + "\n").encode(),
             "compare.md": markdown(result).encode(),
             "compare.png": _png(plot_traces(entries, trajectories, bool(result["seeds"])))}
    if result["seeds"]:
        files["compare_box.png"] = _png(plot_boxes(result))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in files.items():
        with atomic_open(out / name, "wb") as fh:
            fh.write(data)
        written.append(out / name)
    stale = out / "compare_box.png"
    if "compare_box.png" not in files and stale.is_file():
        os.unlink(stale)  # from an earlier comparison with seeds into the same folder
    return written


# ============================================================================ the grid
# A comparison file with ``scenarios``: scenarios x controllers x conditions x seeds (contract 6-12).

#: the keys of a grid comparison file, and of each of its controllers and conditions
GRID_KEYS = ("name", "description", "seeds", "scenarios", "set", "controllers", "conditions", "tuning")
ARM_KEYS = ("description", "set", "tune", "tune_from")
#: the grid's own files in OUT (besides the figures); the folder's identity and records
GRID_OUTPUTS = ("compare.json", "compare.md", "results.parquet")
GRID_IDENTITY, GRID_RECORDS = "compare_grid.json", "compare.jsonl"
#: the per-run metrics a grid adds, computed from each run's trajectory (``run_extras``)
EXTRA_UNITS = {"effort_integral": "(N m)^2 s", "peak_error": "rad", "reidentification": "s"}
#: the grid's table rows, in order (``windows.*`` and ``change_*`` are expanded per scenario)
GRID_ROWS = ("rms_error", "windows.*.rms_error", "change_*.peak_error", "change_*.reidentification",
             "effort_integral", "chattering", "peak_torque", "limit_violations.*", "resets")
#: the gains every controller should share for a fair comparison (``tuning``)
SHARED_GAINS = ("lam", "kd", "phi")


@dataclass
class Arm:
    """A controller or a condition of a grid: its name, description and settings (``KEY=VALUE``)."""

    name: str
    description: str = ""
    settings: tuple = ()
    tune: tuple = ()  #: (KEY, [values]) per key of a controller's auto-tune grid (``study.tune``)
    tune_from: str = ""


@dataclass
class Cell:
    """One (scenario, controller, condition) of a grid, validated, with seed 0 set (``scenario``)."""

    scenario_label: str
    path: Path
    controller: str
    condition: str
    scenario: Scenario


@dataclass
class Grid:
    """A validated grid comparison file: every cell built, runs numbered cell-major, seed inner."""

    path: Path
    name: str
    description: str
    seeds: int
    settings: tuple
    scenario_labels: list
    controllers: list
    conditions: list
    cells: list
    tuning_spec: dict | None = None  #: the file's [tuning] table (``study.tune``)
    auto_tune: dict | None = None  #: the record of the auto-tune, once done (``study.tune.tune_grid``)
    extra_settings: tuple = ()  #: --set, as given to load_grid
    seeds_given: int | None = None  #: --seeds, as given to load_grid

    @property
    def total(self) -> int:
        return len(self.cells) * self.seeds

    def points(self):
        """(scenario, drawn) per run in run order; drawn names the run's cell and seed (Parquet ``x.*``)."""
        for cell in self.cells:
            for s in range(self.seeds):
                sc = cell.scenario if s == 0 else cell.scenario.with_overrides({"simulation.noise.seed": s})
                yield sc, {"scenario": cell.scenario_label, "controller": cell.controller,
                           "condition": cell.condition, "seed": s}

    def identity(self) -> dict:
        """What makes two grids the same: every cell's resolved config (seed 0) and the seeds."""
        from .batch import strict_json
        return {"format": "hsmc-compare-grid/1", "seeds": self.seeds,
                "cells": [[c.scenario_label, c.controller, c.condition, strict_json(c.scenario.to_dict())]
                          for c in self.cells]}


def is_grid_file(path) -> bool:
    """Whether ``path`` is a grid comparison file (a top-level ``scenarios`` list)."""
    try:
        return isinstance(read_toml(path).get("scenarios"), list)
    except (ConfigError, OSError):
        return False


def toml_value(v) -> str:
    """A TOML value as the text ``--set`` parses back to it (``parse_setting``)."""
    import json
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(str(v))  # a TOML date or time: as text (the schema has none)


def _settings_of(value, where: str, src: str) -> tuple:
    """A ``set``: a table of dotted keys (``{"controller.kind" = "smc"}``) or a list of
    ``"KEY=VALUE"`` strings, as ``KEY=VALUE`` strings; ConfigError naming ``where``."""
    if value is None:
        return ()
    if isinstance(value, dict):
        return tuple(f"{k}={toml_value(v)}" for k, v in value.items())
    if isinstance(value, list) and all(isinstance(x, str) for x in value):
        return tuple(value)
    raise ConfigError(where, 'must be a table of dotted keys, { "controller.kind" = "smc" }, or a list of '
                             '"KEY=VALUE" strings', src)


def _arms(data, key: str, src: str) -> list:
    """The controllers or conditions of a grid file (default: one, ``configured``, with no settings)."""
    table = data.get(key)
    if table is None:
        return [Arm("configured")]
    if not isinstance(table, dict) or not table:
        raise ConfigError(key, f"must be tables [{key}.NAME] (at least one)", src)
    out = []
    for name, spec in table.items():
        if not isinstance(spec, dict):
            raise ConfigError(f"{key}.{name}", f"must be a table [{key}.{name}] with {', '.join(ARM_KEYS)}", src)
        for field_name in spec:
            if field_name not in ARM_KEYS:
                raise ConfigError(f"{key}.{name}.{field_name}", f"unknown field (a {key[:-1]} has "
                                                                f"{', '.join(ARM_KEYS)})", src)
        desc = spec.get("description", "")
        if not isinstance(desc, str):
            raise ConfigError(f"{key}.{name}.description", "must be a string", src)
        out.append(Arm(name, desc, _settings_of(spec.get("set"), f"{key}.{name}.set", src),
                       *_tune_of(spec, f"{key}.{name}", key == "controllers", src)))
    return out


def _tune_of(spec: dict, where: str, controller: bool, src: str) -> tuple:
    """(tune, tune_from) of a controller's table (``study.tune`` contract 1); ConfigError."""
    tune, tune_from = spec.get("tune"), spec.get("tune_from")
    if not controller and (tune is not None or tune_from is not None):
        raise ConfigError(f"{where}.{'tune' if tune is not None else 'tune_from'}",
                          "a condition is not tuned (tune is a controller's)", src)
    if tune_from is not None and (not isinstance(tune_from, str) or not tune_from or tune is None):
        raise ConfigError(f"{where}.tune_from", "must name an earlier tuned controller, beside a tune grid", src)
    if tune is None:
        return (), ""
    if not isinstance(tune, dict) or not tune:
        raise ConfigError(f"{where}.tune", 'must be a table { "controller.gamma" = [1.0, 4.0], ... }', src)
    for k, v in tune.items():
        if not isinstance(v, list) or not v:
            hint = ' (a dotted key must be quoted: "controller.gamma" = [...])' if isinstance(v, dict) else ""
            raise ConfigError(f"{where}.tune.{k}", f"must be a non-empty list of values{hint}", src)
    return tuple((k, list(v)) for k, v in tune.items()), tune_from or ""


def _grid_header(path: Path, data: dict, seeds) -> tuple:
    """name, description, seeds, scenario paths and top-level settings of a grid file."""
    src = str(path)
    for key in data:
        if key not in GRID_KEYS:
            raise ConfigError(key, f"unknown key in a comparison file with scenarios (expected "
                                   f"{', '.join(GRID_KEYS)})", src)
    scs = data.get("scenarios")
    if not scs or not all(isinstance(c, str) and c for c in scs):
        raise ConfigError("scenarios", "must be a non-empty list of scenario file paths (relative to this file)", src)
    n = data.get("seeds", 1) if seeds is None else seeds
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SEEDS:
        raise ConfigError("--seeds" if seeds is not None else "seeds",
                          f"must be a whole number of seeds, 1 to {MAX_SEEDS} (got {n!r})", src)
    name, desc = data.get("name", path.stem), data.get("description", "")
    for key, v in (("name", name), ("description", desc)):
        if not isinstance(v, str):
            raise ConfigError(key, "must be a string", src)
    paths = [Path(os.path.normpath(path.parent / c)) for c in scs]
    return name, desc, n, paths, _settings_of(data.get("set"), "set", src)


def _apply(base: dict, settings, kinds: dict) -> dict:
    """``base`` (copied) with ``settings`` applied as ``--set`` applies them; a ``SECTION.kind``
    set also drops the keys the new kind does not take (as a sweep's grid over it does)."""
    from .config import parse_setting
    from .sweep import _copy, _prune_for_kind
    data = apply_settings(_copy(base), settings)
    own = []
    for text in settings:
        key, value = parse_setting(text)
        if key.endswith(".kind") and isinstance(value, str):
            kinds[key] = value
        else:
            own.append(text)
    for key, value in kinds.items():
        _prune_for_kind(data, key, value)
    return apply_settings(data, own)  # a key set here and dropped with the old kind: the schema names it


def _build(data: dict, path: Path, where: str, grid_src: str) -> Scenario:
    """The scenario of config ``data`` with its components built; CompareError naming the grid
    file, the part of it responsible (``where``) and the config's field."""
    from .config import parse_config
    try:
        sc = Scenario(parse_config(data, str(path), path.parent), path.parent)
        sc.components()
        return sc
    except (ConfigError, ValueError, OSError) as exc:
        field_text = (f"{exc.field}: {exc.problem}" if isinstance(exc, ConfigError) else
                      " ".join(str(exc).split()).removeprefix(f"{path}: "))
        raise CompareError(f"{grid_src}: {where} (on {path.name}): {field_text}") from None


def load_grid(path, settings=(), seeds: int | None = None, tuned: dict | None = None) -> Grid:
    """Read a grid comparison file and validate every (scenario, controller, condition) before
    anything runs: CompareError, one line naming the file and the field.  ``settings``
    (--set) come after the file's top-level ``set``; ``seeds`` (--seeds) replaces its ``seeds``;
    ``tuned``: per controller the ``KEY=VALUE`` settings its auto-tune chose, applied after its
    ``set`` (``study.tune``)."""
    path = Path(path)
    src = str(path)
    try:
        data = read_toml(path)
        name, desc, n, paths, top = _grid_header(path, data, seeds)
        controllers, conditions = _arms(data, "controllers", src), _arms(data, "conditions", src)
        top = top + tuple(settings or ())
        controllers = [Arm(a.name, a.description, a.settings + tuple((tuned or {}).get(a.name, ())), a.tune,
                           a.tune_from) for a in controllers]
    except ConfigError as exc:
        raise CompareError(" ".join(str(exc).split())) from None
    cells, labels = [], []
    for p in paths:
        try:
            raw = read_toml(p)
        except ConfigError as exc:
            raise CompareError(f"{src}: scenarios: {' '.join(str(exc).split())}") from None
        kinds: dict = {}
        base = _apply_or_fail(raw, top, kinds, "set", p, src)
        labels.append(_build(_copy_data(base), p, "set", src).name)
        for ct in controllers:
            ck = dict(kinds)
            with_ct = _apply_or_fail(base, ct.settings, ck, f"controllers.{ct.name}.set", p, src)
            _build(_copy_data(with_ct), p, f"controllers.{ct.name}.set", src)
            for cd in conditions:
                where = f"conditions.{cd.name}.set (with controllers.{ct.name})"
                full = _apply_or_fail(with_ct, cd.settings + ("simulation.noise.seed=0",), dict(ck), where, p, src)
                cells.append(Cell("", p, ct.name, cd.name, _build(full, p, where, src)))
    labels = _unique(labels)
    per = len(controllers) * len(conditions)
    for i, cell in enumerate(cells):
        cell.scenario_label = labels[i // per]
    return Grid(path, name, desc, n, top, labels, controllers, conditions, cells, data.get("tuning"),
                None, tuple(settings or ()), seeds)


def _copy_data(data):
    from .sweep import _copy
    return _copy(data)


def _apply_or_fail(base, settings, kinds, where, path, src):
    try:
        return _apply(base, settings, kinds)
    except ConfigError as exc:
        raise CompareError(f"{src}: {where} (on {path.name}): {exc.field}: {exc.problem}") from None


def _unique(names) -> list:
    seen: dict = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}#{seen[n]}")
    return out


# ----------------------------------------------------------------------------- running a grid

def run_extras(sc: Scenario, traj) -> dict:
    """The per-run metrics a grid adds, from the trajectory: ``effort_integral`` = Σ_k τ_kᵀτ_k T
    (∫τᵀτ dt), and per parameter jump k (1-based) of the plant ``change_k.peak_error`` = max |e|
    over [t_k, t_{k+1}) (the next jump or the end) and, for a hybrid controller,
    ``change_k.reidentification`` (:func:`reidentification`'s seconds; None: never)."""
    tau, e = np.asarray(traj.tau, dtype=np.float64), np.asarray(traj.e, dtype=np.float64)
    out = {"effort_integral": float(np.sum(tau * tau) * traj.period)}
    events = sc.components().events
    end = traj.t[-1] + traj.period if len(traj.t) else 0.0
    for k, ev in enumerate(events):
        sl = traj.window_slice(ev.time, events[k + 1].time if k + 1 < len(events) else end)
        part = np.abs(e[sl])
        out[f"change_{k + 1}.peak_error"] = float(part.max()) if part.size else None
    if sc.config.controller.kind == "hybrid" and len(traj.t):
        for k, r in enumerate(reidentification(sc, traj)):
            out[f"change_{k + 1}.reidentification"] = r["seconds"]
    return out


def _grid_folder_class():
    from .sweep import SweepFolder

    class GridFolder(SweepFolder):
        """A grid's output folder: the sweep's identity, lock and refusal, with the grid's files."""

        IDENTITY, RECORDS, WHAT = GRID_IDENTITY, GRID_RECORDS, "comparison"
        OUTPUTS = (GRID_RECORDS, GRID_IDENTITY) + GRID_OUTPUTS
        DIFFERENT = "other scenarios, controllers, conditions, settings or seeds"
    return GridFolder


def run_grid(grid: Grid, out, *, workers=None, client=None, stop=None, progress=None, force_new: bool = False,
             warn=None):
    """Run every run of ``grid`` on the sweep machinery (``run_batch`` with OUT/compare.jsonl as
    its checkpoint, tagged with the grid's identity; a Dask ``client``; ``stop``) and return
    ``(batch, records, traces)``: the records of the runs in run order (None when the batch was
    interrupted) and seed 0's trajectory per cell.  A seed-0 run taken from the records is
    rerun for its trace (the same numbers: the runs are deterministic).  SweepFolderError for
    a folder holding another comparison (unless ``force_new``) or locked by another process."""
    from .batch import checkpoint_records, run_batch
    if grid.tuning_spec is not None and grid.auto_tune is None:
        raise CompareError(f"{grid.path}: tuning: the grid has an auto-tune; run study.tune.tune_grid first")
    seeds = grid.seeds
    traces: dict = {}

    def on_trajectory(i, traj):
        cell = grid.cells[i // seeds]
        if i % seeds == 0:
            traces[i // seeds] = traj
        return run_extras(cell.scenario, traj)

    with _grid_folder_class()(out, grid.identity(), force_new) as folder:
        res = run_batch(grid.points(), total=grid.total, workers=workers, client=client, tag=folder.tag,
                        checkpoint=folder.records, progress=progress, stop=stop, keep=range(grid.total),
                        on_trajectory=on_trajectory, warn=warn, hold=False)
        if res.interrupted:
            return res, None, traces
        records = list(checkpoint_records(folder.records, res.ids, folder.tag))
    missing = [c for c in range(len(grid.cells)) if c not in traces]
    if missing:
        again = run_batch([grid.cells[c].scenario for c in missing], workers=workers, client=client,
                          keep_trajectories=True, stop=stop)
        traces.update(zip(missing, again.trajectories))
    return res, records, traces


# ----------------------------------------------------------------------------- a grid's result

def _grid_flat(m: dict, hybrid: bool) -> dict:
    """:func:`flat_metrics` of one run with the grid's extras (``run_extras``)."""
    out = flat_metrics(m, hybrid)
    if out:
        out.update({k: v for k, v in m.items() if k == "effort_integral" or k.startswith("change_")})
    return out


def _unit(key: str) -> str:
    last = key.rsplit(".", 1)[-1]
    if key.startswith("change_") or key == "effort_integral":
        return EXTRA_UNITS.get(last if key.startswith("change_") else key, "")
    if key.startswith("windows."):
        return WINDOW_METRICS.get(last, "")
    return METRICS.get(last, "samples")


def grid_rows(keys) -> list:
    """The table's rows (``GRID_ROWS``) among ``keys``, in that order."""
    import fnmatch
    out = []
    for pattern in GRID_ROWS:
        out += [k for k in keys if fnmatch.fnmatchcase(k, pattern) and k not in out and
                (pattern != "windows.*.rms_error" or k.count(".") == 2)]
    return out


def _cell_result(grid: Grid, cell: Cell, recs: list) -> dict:
    sc = cell.scenario
    hybrid = sc.config.controller.kind == "hybrid"
    flats = [_grid_flat(r["metrics"], hybrid) for r in recs]
    row = {"scenario": cell.scenario_label, "controller": cell.controller, "condition": cell.condition,
           "path": str(cell.path), "gains": gains_of(sc), "status": [r["status"] for r in recs],
           "run_ids": [r["id"] for r in recs], "duration": sc.config.simulation.duration,
           "events": [{"time": float(ev.time), "theta": _vector(ev.theta)} for ev in sc.components().events],
           "metrics": {k: {**confidence([f.get(k) for f in flats]), "values": [f.get(k) for f in flats]}
                       for k in _keys(flats)}}
    errors = [r["metrics"].get("error") for r in recs if r["status"] == "error"]
    if errors:
        row["errors"] = errors
    return row


def tuning(grid: Grid) -> dict:
    """The fair-tuning statement: per scenario, whether every controller (in every condition)
    that has the gain runs the same applied λ, K_d and φ, and which differ (PD plus gravity
    has no φ: it is not compared there)."""
    out = {}
    for label in grid.scenario_labels:
        cells = [(f"{c.controller}/{c.condition}", gains_of(c.scenario)["applied"]) for c in grid.cells
                 if c.scenario_label == label]
        applied = {g: {key: gains[g] for key, gains in cells if gains.get(g) is not None} for g in SHARED_GAINS}
        differ = [g for g, v in applied.items() if len({json_key(x) for x in v.values()}) > 1]
        out[label] = {"same": not differ, "differ": differ}
    return out


def json_key(x) -> str:
    import json
    return json.dumps(x, sort_keys=True)


def build_grid_result(grid: Grid, records: list) -> dict:
    """compare.json of a grid: per cell the per-seed values and mean ± 95 % CI of every metric,
    its gains and the ratio of each mean to the first controller's in the same scenario and
    condition; the rows of the table per scenario; the tuning statement."""
    cells = [_cell_result(grid, c, records[i * grid.seeds:(i + 1) * grid.seeds]) for i, c in enumerate(grid.cells)]
    for c in cells:
        ref = next(r for r in cells if r["scenario"] == c["scenario"] and r["condition"] == c["condition"])
        c["ratio"] = {k: (None if k.rsplit(".", 1)[-1] in NO_RATIO else
                          _ratio(v.get("mean"), (ref["metrics"].get(k) or {}).get("mean")))
                      for k, v in c["metrics"].items()}
    rows = {s: grid_rows(_keys([c["metrics"] for c in cells if c["scenario"] == s])) for s in grid.scenario_labels}
    units = {k: _unit(k) for c in cells for k in c["metrics"]}
    arm = lambda a: {"name": a.name, "description": a.description, "set": list(a.settings)}  # noqa: E731
    return {"kind": "compare_grid", "name": grid.name, "description": grid.description, "file": str(grid.path),
            "seeds": grid.seeds, "settings": list(grid.settings), "scenarios": list(grid.scenario_labels),
            "controllers": [arm(a) for a in grid.controllers], "conditions": [arm(a) for a in grid.conditions],
            "runs": grid.total, "tuning": tuning(grid), "auto_tune": grid.auto_tune, "rows": rows, "units": units,
            "cells": cells}


# ----------------------------------------------------------------------------- a grid's tables

def _row_label(key: str, events) -> str:
    """``change_2.peak_error`` -> ``peak_error after change 2 (t = 30 s)``."""
    if key.startswith("change_"):
        head, metric = key.split(".", 1)
        k = int(head.split("_")[1])
        when = f" (t = {events[k - 1]['time']:g} s)" if k <= len(events) else ""
        return f"{metric} after change {k}{when}"
    return key


def _grid_cell_text(c, key: str, seeds: int, first: bool) -> str:
    v = c["metrics"].get(key)
    if not v or (v.get("n") == 0 and not key.endswith(".reidentification")):
        return "–"
    if v.get("n") == 0:
        return f"never (0/{seeds})"
    text = _num(v["mean"]) + ("" if v.get("ci95") is None else f" ± {_num(v['ci95'])}")
    if v["n"] < seeds:
        text += f" ({v['n']}/{seeds} seeds)"
    r = c["ratio"].get(key)
    return text if first or r is None else f"{text} ({r:.3g}x)"


def grid_table(result, scenario: str, condition: str) -> tuple[list, list]:
    """(header, rows) of one scenario and condition: a row per metric, a column per controller."""
    cells = [c for c in result["cells"] if c["scenario"] == scenario and c["condition"] == condition]
    events = cells[0]["events"] if cells else []
    header = ["metric", "unit"] + [c["controller"] for c in cells]
    rows = [[_row_label(k, events), result["units"].get(k, "")] +
            [_grid_cell_text(c, k, result["seeds"], i == 0) for i, c in enumerate(cells)]
            for k in result["rows"][scenario]]
    return header, rows


def grid_gains_rows(result) -> tuple[list, list]:
    """(header, rows) of the gains table: per scenario and controller the gains it ran with
    (one row for all conditions when they leave the gains alone, else one per condition)."""
    header = ["scenario", "controller", "conditions", "kind", "gains", *GAINS]
    rows = []
    for s in result["scenarios"]:
        for ct in result["controllers"]:
            cells = [c for c in result["cells"] if c["scenario"] == s and c["controller"] == ct["name"]]
            same = len({json_key(c["gains"]) for c in cells}) == 1
            for c in cells[:1] if same else cells:
                g = gains_rows({"configs": [{"name": "", "controller": c["gains"]}]})[1][0]
                rows.append([s, ct["name"], "all" if same else c["condition"], *g[1:]])
    return header, rows


def _arms_rows(result) -> list:
    rows = [["controller", a["name"], a["description"], "; ".join(f"`{x}`" for x in a["set"]) or "(as configured)"]
            for a in result["controllers"]]
    return rows + [["condition", a["name"], a["description"], "; ".join(f"`{x}`" for x in a["set"]) or "(none)"]
                   for a in result["conditions"]]


def tuning_lines(result) -> list:
    """The fair-tuning procedure, stated, with what this grid's controllers actually ran."""
    auto = result.get("auto_tune")
    lines = ["Tuning procedure (the same for every controller" + (", nothing auto-tuned" if not auto else "")
             + "): every controller runs each scenario's own λ (`lam`), K_d (`kd`) and boundary layer φ (`phi`), "
             "and its own gains (K, Γ, the candidates') as the scenario configures them, unless its `set` above "
             "changes them" + ("" if not auto else " or its auto-tune below chose them") + "; the gains table gives "
             "what each ran with."]
    for s, t in result["tuning"].items():
        lines.append(f"- {s}: " + ("the same applied λ, K_d and φ for every controller and condition that has "
                                   "them" if t["same"]
                                   else "λ, K_d, φ differ between controllers or conditions: "
                                        + ", ".join(t["differ"]) + " (see the gains table)"))
    return lines


def auto_tune_parts(auto: dict, mark=("**", "**")) -> tuple[str, list]:
    """The auto-tune (``study.tune``) as (its statement, per tuned controller (its line, the
    trials' header, rows)); the chosen trial's values between ``mark``."""
    windows = (", ".join(f"{k} {v}" for k, v in auto["windows"].items()) if auto["windows"]
               else "the training scenario's metrics windows (the whole run without any)")
    intro = ("Each tuned controller's own gains are chosen by a grid search on the training scenario "
             f"{Path(auto['scenario']).name}" + (" with " + ", ".join(auto["set"]) if auto["set"] else "")
             + f" (another scenario than the evaluated ones). Objective: {auto['objective']}; windows: {windows}. "
             "The smallest objective wins (the first in grid order on a tie)."
             + (f" Up to {auto['rounds']} rounds: while a controller's choice is at an end of one of its lists, "
                "every list is re-centred on the choice (the same ratios) and the new points run."
                if auto.get("rounds") else "")
             + (f" {auto['description']}" if auto.get("description") else ""))
    parts = []
    for name, c in auto["controllers"].items():
        start = (f", starting from {c['tune_from']}'s choice " + ", ".join(c["start"]) if c["tune_from"] else "")
        rounds = c.get("rounds")
        count = (f"{len(c['trials'])} trials" if rounds is None else
                 f"{rounds} round{'s' if rounds > 1 else ''} ({c['runs']} trials run; each round re-centred on the "
                 "last choice while it was at an end of a list)")
        line = (f"{name}: {count} over {', '.join(c['keys'])}{start}; chosen "
                + ", ".join(c["chosen"]) + f" (objective {_num(c['objective'])})" + at_end_note(c))
        wins = list(c["trials"][0]["rms_error"])
        rows = [([] if rounds is None else [str(t["round"])])
                + [(mark[0] if i == c["chosen_index"] else "") + ", ".join(x.split("=", 1)[1] for x in t["set"])
                   + (mark[1] if i == c["chosen_index"] else "")]
                + [_num(t["rms_error"].get(w)) for w in wins] + [t["status"], _num(t["objective"])]
                for i, t in enumerate(c["trials"])]
        parts.append((line, ([] if rounds is None else ["round"]) + [", ".join(c["keys"])]
                      + [f"RMS {w} (rad)" for w in wins] + ["status", "objective"], rows))
    return intro, parts


def at_end_note(c: dict) -> str:
    """What a tuned controller's record says of choices at an end of their lists ('' if none)."""
    keys = c.get("at_end") or []
    return ("" if not keys else "; at an end of its list: " + ", ".join(keys)
            + " (the search may not have settled: a wider list or more rounds may find more)")


def auto_tune_lines(auto: dict) -> list:
    """The auto-tune in Markdown (compare.md): the statement, per tuned controller its line and
    its trials' table, the choice in bold."""
    intro, parts = auto_tune_parts(auto)
    out = ["## Auto-tune on a training scenario", "", intro]
    for line, header, rows in parts:
        out += ["", f"- {line}", "", _md_table(header, rows)]
    return out


def grid_figure_names(result) -> dict:
    """{(scenario, condition): (box plot file, traces file)}."""
    import re
    slug = lambda x: re.sub(r"[^A-Za-z0-9_.-]+", "_", x)  # noqa: E731
    return {(s, k["name"]): (f"box_{slug(s)}_{slug(k['name'])}.png", f"traces_{slug(s)}_{slug(k['name'])}.png")
            for s in result["scenarios"] for k in result["conditions"]}


def grid_markdown(result) -> str:
    """compare.md of a grid: the runs, the controllers and conditions, the tuning statement,
    the gains table and per scenario and condition the metrics table and its figures."""
    r = result
    n_s, n_c, n_k = len(r["scenarios"]), len(r["controllers"]), len(r["conditions"])
    out = [f"# Comparison: {r['name']}", ""] + ([r["description"], ""] if r["description"] else [])
    out += [f"`{r['file']}`: {n_s} scenario(s) × {n_c} controllers × {n_k} conditions × {r['seeds']} seeds "
            f"(simulation.noise.seed = 0 .. {r['seeds'] - 1}) = {r['runs']} runs.", ""]
    if r["settings"]:
        out += ["Settings applied to every run: " + ", ".join(f"`{x}`" for x in r["settings"]), ""]
    out += ["## Controllers and conditions", "", _md_table(["", "name", "description", "set"], _arms_rows(r)), "",
            "## Tuning and gains", ""] + tuning_lines(r) + ["", _md_table(*grid_gains_rows(r)), ""]
    if r.get("auto_tune"):
        out += auto_tune_lines(r["auto_tune"]) + [""]
    figs = grid_figure_names(r)
    for s in r["scenarios"]:
        for k in r["conditions"]:
            out += [f"## {s}, {k['name']}", "",
                    f"Mean ± half-width of the 95 % confidence interval over {r['seeds']} seeds (Student t; "
                    "over the seeds with a finite value, their count shown when fewer); in parentheses the ratio "
                    f"to {r['controllers'][0]['name']}'s mean.", "", _md_table(*grid_table(r, s, k["name"])), "",
                    f"![box plots]({figs[s, k['name']][0]}) ![error traces, seed 0]({figs[s, k['name']][1]})", ""]
    out += ["Rows: `rms_error` whole run and per metrics window; `peak_error after change k`: max |e| from the "
            "k-th parameter jump to the next (or the end); `reidentification after change k`: seconds until the "
            "candidate in the loop stays within one candidate spacing of the plant's parameters (hybrid only; "
            "`never (0/N)`: on no seed); `effort_integral` = ∫τᵀτ dt; `chattering`: total variation of τ per "
            "second; `peak_torque`: max |τ_j|; `limit_violations.*`: samples beyond the robot's limits; `resets`.",
            ""]
    return "\n".join(out).rstrip() + "\n"


# ----------------------------------------------------------------------------- a grid's figures and files

def plot_grid_boxes(result, scenario: str, condition: str):
    """One panel per table row (a metric with a finite value), a box per controller over the seeds."""
    from ..sim.plots import DPI
    cells = [c for c in result["cells"] if c["scenario"] == scenario and c["condition"] == condition]
    keys = [k for k in result["rows"][scenario]
            if any(_finite(x) for c in cells for x in (c["metrics"].get(k) or {}).get("values", []))]
    fig, axes = _box_figure(len(keys), DPI)
    names = [c["controller"] for c in cells]
    for ax, k in zip(axes, keys):
        _box_panel(ax, cells, k, names, f"{_row_label(k, cells[0]['events'])} [{result['units'].get(k) or '-'}]", 7,
                   log_apart=True)
    fig.suptitle(f"{scenario}, {condition}: {result['seeds']} seeds per controller", fontsize=10)
    return fig


@dataclass
class _Label:
    label: str


def write_grid_outputs(result, grid: Grid, traces: dict, out, records_path, ids) -> list[Path]:
    """Render the figures and tables in memory, then write each file atomically into ``out``:
    results.parquet (streamed from the records), the box plots and traces per scenario and
    condition, compare.md and, last, compare.json.  Returns the paths."""
    import json

    from .batch import strict_json, write_checkpoint_parquet
    out = Path(out)
    files = {}
    for (s, k), (box, tr) in grid_figure_names(result).items():
        idx = [i for i, c in enumerate(grid.cells) if c.scenario_label == s and c.condition == k]
        files[box] = _png(plot_grid_boxes(result, s, k))
        files[tr] = _png(plot_traces([_Label(grid.cells[i].controller) for i in idx], [traces.get(i) for i in idx],
                                     seeded=True))
    files["compare.md"] = grid_markdown(result).encode()
    files["compare.json"] = (json.dumps(strict_json(result), indent=1, allow_nan=False) + "\n").encode()
    written = [out / "results.parquet"]
    write_checkpoint_parquet(records_path, out / "results.parquet", ids)
    for name, data in files.items():
        with atomic_open(out / name, "wb") as fh:
            fh.write(data)
        written.append(out / name)
    return written
