"""The auto-tune of a grid comparison: each controller's own gains chosen on a training
scenario, by the same procedure for every controller (issue 16, item 4).  The contract:

1. **The file.**  A grid comparison file (``study.compare``, contract 6) may have a
   ``[tuning]`` table: ``scenario``, the training scenario's config (a path relative to the
   file), ``set`` (dotted keys, as a controller's) applied to it after the grid's top-level
   ``set``, and optionally ``windows``, the metrics windows of the objective (default: the
   training scenario's own).  A controller may have ``tune = { KEY = [values, ...], ... }``,
   the grid of its own gains (keys under ``controller.``, not a ``kind``: what is scored must
   stay the same for every trial and every controller), and ``tune_from = "NAME"``, an
   earlier controller whose chosen values it starts from (the hybrid controller adapts with
   adaptive SMC's law: it can take adaptive SMC's tuned Γ and then tune its criterion).  A
   controller without ``tune`` runs as configured.
2. **Refused** (:class:`~hsmc.study.compare.CompareError`, one line naming the file and the
   field), before anything runs: a training scenario whose plant, reference, events and
   simulation are an evaluation scenario's under one of the conditions (tuning on it would
   tune to the test; a scenario that differs only by its controller is the same scenario);
   a ``tune`` that is not a table of non-empty lists, a key outside ``controller.`` or a
   ``kind``, more than :data:`MAX_TRIALS` points; a ``tune_from`` that is not an earlier
   tuned controller; a controller ``set`` or a condition ``set`` that sets a key the
   auto-tune chooses for that controller (the choice would be overridden or would override
   it); ``tune`` on a condition; a ``[tuning]`` without any ``tune`` or a ``tune`` without
   ``[tuning]``; objective windows that are not ``[start, end]`` with start < end or that
   start after the training run ends; and any trial whose config the schema or the
   components refuse.
3. **The trials.**  Every point of a controller's grid (the product of its lists, in file
   order, the last key fastest) is one run of the training scenario with, in this order:
   the grid's top-level ``set``, ``tuning.set``, the controller's ``set``, the ``tune_from``
   values, the point's values, the objective's windows.  Its noise seed is the training
   scenario's: the trials have no other random part, so the same file gives the same trials.
3b. **Rounds.**  With ``rounds = R`` in ``[tuning]`` (default 1: one grid search), a
   controller whose choice lies at an end of one of its lists is tuned again, up to R rounds
   in all: each list is re-centred on its choice, every value multiplied by the choice over
   the list's middle value (the same ratios: ``[v/4, v, 4v]`` becomes ``[c/4, c, 4c]``), and
   the new points run (a point of an earlier round is not run again: its trial is reused).
   The choice of a round is the best of that round's points; the tuning of that controller
   ends when every choice is its list's middle value or after R rounds.  With R > 1 every
   list must hold an odd number (at least 3) of positive numbers; a point of a later round
   whose config is refused (a value out of its range) is recorded with the reason and scores
   +inf, without running.  Every round's trials are recorded, each with its round.
4. **The objective** of a trial is the mean over the windows of ln(RMS error) (the whole
   run's RMS error when there are no windows): each window counts by its relative error, so
   a transient window and a steady one weigh the same.  A trial that does not end ok scores
   +inf; a window with an RMS error of exactly 0 scores -inf (no trial is better).  The chosen point is the smallest objective, the first in grid order on a tie; a
   controller none of whose trials ends ok is an error (nothing is run).
5. :func:`tune_grid` runs every controller's trials (``run_batch``: the workers, ``stop``,
   ``progress``), in file order (a ``tune_from`` needs its controller's choice), and returns
   the grid rebuilt with each tuned controller's ``set`` extended by its ``tune_from`` values
   and its choice (``load_grid(..., tuned=)``: every cell validated again), with
   ``grid.auto_tune`` the record of the procedure: the training scenario, the windows and per
   controller every trial's values, per-window RMS errors, status and objective, the choice,
   and ``at_end``: the keys whose choice is the first or last value of its (last round's) list
   of three or more, where a wider list might find more.  ``stop`` set: None (nothing chosen).
6. The tuned grid's identity holds its cells' resolved configs, so a rerun (a resumed grid)
   repeats the trials (seconds), makes the same choice and finds its records;
   ``run_grid`` refuses a grid with ``[tuning]`` that has not been tuned.  The trials run on
   this machine's threads (with ``--scheduler`` only the grid runs on the cluster), and a
   folder holding another comparison is refused after them (its identity needs the choice).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

from .compare import CompareError, Grid, _apply_or_fail, _build, _copy_data, _settings_of, load_grid, toml_value
from .config import ConfigError, parse_setting, read_toml

__all__ = ["MAX_TRIALS", "MAX_ROUNDS", "TUNING_KEYS", "TuningPlan", "plan_tuning", "tune_grid", "objective"]

#: the most points one controller's ``tune`` grid may have
MAX_TRIALS = 64
#: the most rounds of ``[tuning] rounds`` (contract 3b)
MAX_ROUNDS = 8
#: the keys of ``[tuning]``
TUNING_KEYS = ("description", "scenario", "set", "windows", "rounds")


class TuningPlan:
    """A validated auto-tune: the training scenario's data, the windows and per tuned
    controller its keys, its grid points (``KEY=VALUE`` tuples) and ``tune_from``."""

    def __init__(self, grid: Grid, path: Path, base: dict, windows, description: str, rounds: int = 1):
        self.grid, self.path, self.base, self.windows, self.description = grid, path, base, windows, description
        self.rounds = rounds
        self.controllers = [ct for ct in grid.controllers if ct.tune]

    def points(self, ct, lists=None) -> list:
        """The ``KEY=VALUE`` settings of each point of ``ct``'s grid (or of the grid of
        ``lists``, one list a key: a later round's), in grid order."""
        keys = [k for k, _ in ct.tune]
        lists = [vals for _, vals in ct.tune] if lists is None else lists
        return [tuple(f"{k}={toml_value(v)}" for k, v in zip(keys, combo)) for combo in itertools.product(*lists)]

    def trial_settings(self, ct, start: tuple, point: tuple) -> tuple:
        return ct.settings + start + point + self._window_setting()

    def _window_setting(self) -> tuple:
        return () if self.windows is None else (f"metrics.windows={toml_value(self.windows)}",)

    @property
    def total(self) -> int:
        """The number of trials (with rounds: at most, every round running all its points)."""
        return self.rounds * sum(len(self.points(ct)) for ct in self.controllers)


def _spec(grid: Grid) -> dict:
    src = str(grid.path)
    spec = grid.tuning_spec
    if not isinstance(spec, dict):
        raise CompareError(f"{src}: tuning: must be a table [tuning] with {', '.join(TUNING_KEYS)}")
    for key in spec:
        if key not in TUNING_KEYS:
            raise CompareError(f"{src}: tuning.{key}: unknown field ([tuning] has {', '.join(TUNING_KEYS)})")
    if not isinstance(spec.get("scenario"), str) or not spec["scenario"]:
        raise CompareError(f"{src}: tuning.scenario: must be the training scenario's config file (relative to "
                           "this file)")
    if not isinstance(spec.get("description", ""), str):
        raise CompareError(f"{src}: tuning.description: must be a string")
    windows = spec.get("windows")
    if windows is not None and (not isinstance(windows, dict) or not windows):
        raise CompareError(f"{src}: tuning.windows: must be a table of metrics windows, "
                           "{ name = [start, end], ... }")
    rounds = spec.get("rounds", 1)
    if isinstance(rounds, bool) or not isinstance(rounds, int) or not 1 <= rounds <= MAX_ROUNDS:
        raise CompareError(f"{src}: tuning.rounds: must be a whole number from 1 to {MAX_ROUNDS} (got {rounds!r})")
    return spec


def _check_recentrable(grid: Grid) -> None:
    """Contract 3b: with rounds, every list is an odd count (>= 3) of positive numbers."""
    for ct in grid.controllers:
        for key, vals in ct.tune:
            ok = (len(vals) >= 3 and len(vals) % 2 == 1
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
                          for v in vals))
            if not ok:
                raise CompareError(f"{grid.path}: controllers.{ct.name}.tune.{key}: with tuning.rounds > 1 the "
                                   "values must be an odd number (at least 3) of positive numbers, re-centred on "
                                   f"the choice by ratio each round (got {vals!r})")


def _check_controllers(grid: Grid) -> dict:
    """Contract 2 for the controllers and conditions; returns per tuned controller the keys its
    auto-tune sets (its own and those taken with ``tune_from``)."""
    src = str(grid.path)
    chosen: dict = {}
    for ct in grid.controllers:
        if ct.tune_from and ct.tune_from not in chosen:
            raise CompareError(f"{src}: controllers.{ct.name}.tune_from: {ct.tune_from!r} is not a tuned "
                               f"controller before it (tuned before it: {', '.join(chosen) or 'none'})")
        for key, _ in ct.tune:
            if not key.startswith("controller.") or key.rsplit(".", 1)[-1] == "kind":
                raise CompareError(f"{src}: controllers.{ct.name}.tune.{key}: only a controller's own gains are "
                                   "tuned (keys under controller., not a kind): the scenario, the windows and the "
                                   "controller scored stay the same for every trial")
        n = math.prod(len(vals) for _, vals in ct.tune) if ct.tune else 0
        if n > MAX_TRIALS:
            raise CompareError(f"{src}: controllers.{ct.name}.tune: {n} points; at most {MAX_TRIALS}")
        if not ct.tune:
            continue
        keys = {k for k, _ in ct.tune} | (chosen[ct.tune_from] if ct.tune_from else set())
        clash = sorted(keys & {parse_setting(x)[0] for x in ct.settings})
        if clash:
            raise CompareError(f"{src}: controllers.{ct.name}.set: sets {clash[0]}, which its auto-tune chooses "
                               "(tune or tune_from); remove one")
        chosen[ct.name] = keys
    for cd in grid.conditions:
        for key in (parse_setting(x)[0] for x in cd.settings):
            who = next((name for name, keys in chosen.items() if key in keys), None)
            if who is not None:
                raise CompareError(f"{src}: conditions.{cd.name}.set: sets {key}, which the auto-tune chooses for "
                                   f"controllers.{who}; a condition must not change a tuned gain")
    return chosen


def plan_tuning(grid: Grid) -> TuningPlan | None:
    """The validated auto-tune of ``grid`` (None: the file has none); CompareError (contract 2)."""
    src = str(grid.path)
    tuned = [ct.name for ct in grid.controllers if ct.tune]
    if grid.tuning_spec is None:
        if tuned:
            raise CompareError(f"{src}: controllers.{tuned[0]}.tune: needs a [tuning] table (the training "
                               "scenario)")
        return None
    spec = _spec(grid)
    if not tuned:
        raise CompareError(f"{src}: tuning: no controller has a tune grid")
    _check_controllers(grid)
    rounds = spec.get("rounds", 1)
    if rounds > 1:
        _check_recentrable(grid)
    path = (grid.path.parent / spec["scenario"]).resolve()
    try:
        raw = _training_data(path, src)
        extra = _settings_of(spec.get("set"), "tuning.set", src)
    except ConfigError as exc:
        raise CompareError(f"{src}: {exc.field}: {' '.join(exc.problem.split())}") from None
    base = _apply_or_fail(raw, grid.settings + extra, {}, "tuning.set", path, src)
    plan = TuningPlan(grid, path, base, spec.get("windows"), spec.get("description", ""), rounds)
    train = _build(_copy_data(base), path, "tuning.set", src)
    _check_windows(plan, train, src)
    _refuse_evaluation_scenario(plan, train)
    for ct in plan.controllers:  # every trial validated (schema, consistency, components)
        for point in plan.points(ct):
            where = f"controllers.{ct.name}.tune ({', '.join(point)})"
            data = _apply_or_fail(base, plan.trial_settings(ct, (), point), {}, where, path, src)
            _build(data, path, where, src)
    return plan


def _training_data(path: Path, src: str) -> dict:
    """The training scenario's raw config; ConfigError naming ``tuning.scenario``."""
    if not path.is_file():
        raise ConfigError("tuning.scenario", f"no such config file: {path}", src)
    try:
        raw = read_toml(path)
    except ConfigError as exc:
        raise ConfigError("tuning.scenario", f"{path.name}: {exc.field}: {exc.problem}", src) from None
    if "scenarios" in raw or "configs" in raw:
        raise ConfigError("tuning.scenario", f"{path.name} is a comparison file, not a scenario config", src)
    return raw


def _check_windows(plan: TuningPlan, train, src: str) -> None:
    """Contract 2: every objective window is [start, end], start < end, starting within the run."""
    duration = train.config.simulation.duration
    given = plan.windows is not None
    windows = plan.windows if given else (train.to_dict().get("metrics") or {}).get("windows") or {}
    where = "tuning.windows" if given else "tuning.windows (none given: the training scenario's metrics.windows)"
    for name, w in windows.items():
        ok = (isinstance(w, (list, tuple)) and len(w) == 2
              and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in w)
              and w[0] < w[1])
        if not ok:
            raise CompareError(f"{src}: tuning.windows.{name}: must be [start, end] in seconds with start < end "
                               f"(got {w!r})")
        if w[0] >= duration:
            raise CompareError(f"{src}: {where}: window {name} = [{w[0]:g}, {w[1]:g}] s starts at or after the end "
                               f"of the training run ({duration:g} s): it has no samples")


def _refuse_evaluation_scenario(plan: TuningPlan, train) -> None:
    """Contract 2: the training scenario's plant, reference, events and simulation must differ
    from every evaluation scenario's under every condition."""
    grid, src = plan.grid, str(plan.grid.path)
    mine = _comparable(train.to_dict())
    for path, label in dict.fromkeys((c.path, c.scenario_label) for c in grid.cells):
        raw = read_toml(path)
        for cd in grid.conditions:
            where = f"conditions.{cd.name}.set"
            data = _apply_or_fail(raw, grid.settings + cd.settings, {}, where, path, src)
            if _comparable(_build(data, path, where, src).to_dict()) == mine:
                raise CompareError(f"{src}: tuning.scenario: the training scenario is the evaluation scenario "
                                   f"{label} under condition {cd.name}; tune on another one (tuning.set: "
                                   "another reference, other payloads)")


def _comparable(d: dict) -> dict:
    """A resolved config without what does not make it another scenario: its name, description,
    metrics windows, controller and noise seed."""
    d = {k: v for k, v in d.items() if k not in ("name", "description", "metrics", "controller")}
    sim = dict(d.get("simulation") or {})
    noise = dict(sim.get("noise") or {})
    noise.pop("seed", None)
    sim["noise"] = noise
    d["simulation"] = sim
    return d


def objective(metrics: dict) -> float:
    """Contract 4: the mean of ln(RMS error) over the windows (or of the whole run); +inf unless ok."""
    if metrics.get("status", "ok") != "ok":
        return math.inf
    windows = metrics.get("windows") or {}
    rms = [w.get("rms_error") for w in windows.values()] if windows else [metrics.get("rms_error")]
    if not rms or any(r is None or not math.isfinite(r) or r < 0.0 for r in rms):
        return math.inf
    if any(r == 0.0 for r in rms):
        return -math.inf
    return sum(math.log(r) for r in rms) / len(rms)


def _trial_record(point: tuple, metrics: dict) -> dict:
    windows = metrics.get("windows") or {}
    return {"set": list(point), "status": metrics.get("status", "ok"), "error": metrics.get("error"),
            "rms_error": {k: w.get("rms_error") for k, w in windows.items()} or {"whole run": metrics.get("rms_error")},
            "objective": (lambda x: x if math.isfinite(x) else None)(objective(metrics))}  # strict JSON


def _tune_one(plan: TuningPlan, ct, start: tuple, *, workers, stop, progress, offset: int):
    """Run ``ct``'s trials, round after round (contract 3b); (chosen settings, record, the
    number of trials run) or None when stopped."""
    lists = [[float(v) for v in vals] if plan.rounds > 1 else list(vals) for _, vals in ct.tune]
    done: dict = {}  # point -> (trial record, objective): a point of an earlier round is not run again
    trials, ran = [], 0
    for rnd in range(1, plan.rounds + 1):
        points = plan.points(ct, lists)
        todo = [p for p in dict.fromkeys(points) if p not in done]
        out = _run_points(plan, ct, start, todo, rnd, workers=workers, stop=stop, progress=progress,
                          offset=offset + ran)
        if out is None:
            return None
        done.update(out)
        ran += len(todo)
        first = len(trials)
        trials += [dict(done[p][0], round=rnd) if plan.rounds > 1 else done[p][0] for p in points]
        scores = [done[p][1] for p in points]
        best = min(range(len(points)), key=lambda i: (scores[i], i))
        if scores[best] == math.inf:
            _no_finite_trial(plan, ct, trials[first:])
        pos = _positions(best, lists)
        if plan.rounds == 1 or all(i == len(v) // 2 for i, v in zip(pos, lists)) or rnd == plan.rounds:
            break
        # the choice exactly, the others at its ratios (12 digits: a value met before is the same point)
        lists = [[float(f"{vals[i] * (v / vals[len(vals) // 2]):.12g}") for v in vals] for vals, i in zip(lists, pos)]
    chosen = start + points[best]
    # contract 5's at_end: a choice at the first or last of its (last round's) list of three or more
    at_end = [key for (key, _), vals, i in zip(ct.tune, lists, pos) if len(vals) >= 3 and i in (0, len(vals) - 1)]
    rec = {"keys": [k for k, _ in ct.tune], "tune_from": ct.tune_from or None, "start": list(start),
           "trials": trials, "chosen": list(points[best]), "chosen_index": first + best,
           "objective": trials[first + best]["objective"], "at_end": at_end}
    return chosen, (rec if plan.rounds == 1 else dict(rec, rounds=rnd, runs=ran)), ran


def _positions(index: int, lists) -> list:
    """Each key's position in its list of point ``index`` of their product (the last key
    fastest, as :meth:`TuningPlan.points` orders them)."""
    out = []
    for vals in reversed(lists):
        index, i = divmod(index, len(vals))
        out.append(i)
    return out[::-1]


def _run_points(plan: TuningPlan, ct, start: tuple, points: list, rnd: int, *, workers, stop, progress, offset):
    """{point: (trial record, objective)} of running ``points`` on the training scenario; a
    later round's point whose config is refused is recorded with the reason (contract 3b)."""
    from .batch import run_batch
    src = str(plan.grid.path)
    out, scenarios, run = {}, [], []
    for point in points:
        where = f"controllers.{ct.name}.tune ({', '.join(point)})"
        try:
            data = _apply_or_fail(plan.base, plan.trial_settings(ct, start, point), {}, where, plan.path, src)
            scenarios.append(_build(data, plan.path, where, src))
            run.append(point)
        except CompareError as exc:
            if rnd == 1:  # refused by plan_tuning already
                raise
            m = {"status": "error", "error": f"refused: {str(exc).split(': ', 1)[-1]}"}
            out[point] = (_trial_record(point, m), math.inf)
    tick = None if progress is None else (lambda k, _n: progress(offset + k, plan.total))
    res = run_batch(scenarios, workers=workers, stop=stop, progress=tick)
    if res.interrupted:
        return None
    for point, m in zip(run, res.metrics):
        out[point] = (_trial_record(point, m), objective(m))
    return out


def _no_finite_trial(plan: TuningPlan, ct, trials: list):
    bad = next((t for t in trials if t["status"] != "ok"), trials[0])
    why = (f"{bad['status']}{': ' + bad['error'] if bad['error'] else ''}" if bad["status"] != "ok"
           else f"ok, but an RMS error per window of {bad['rms_error']}")
    raise CompareError(f"{plan.grid.path}: controllers.{ct.name}.tune: no trial gave a finite objective on the "
                       f"training scenario (the first: {why})")


def tune_grid(grid: Grid, plan: TuningPlan | None = None, *, workers=None, stop=None, progress=None) -> Grid | None:
    """Contract 5: the grid with each tuned controller's choice applied, ``auto_tune`` its record;
    ``grid`` itself when the file has no ``[tuning]`` or the grid is tuned already; None when
    ``stop`` was set.  ``plan``: :func:`plan_tuning`'s (validated once)."""
    if grid.auto_tune is not None:
        return grid
    plan = plan if plan is not None else plan_tuning(grid)
    if plan is None:
        return grid
    chosen: dict = {}
    record = {"scenario": str(plan.path), "set": list(_settings_of(grid.tuning_spec.get("set"), "tuning.set",
                                                                    str(grid.path))),
              "description": plan.description, "windows": plan.windows,
              "objective": "the mean over the windows of ln(RMS error), +inf for a run that did not end ok",
              "controllers": {}}
    if plan.rounds > 1:
        record["rounds"] = plan.rounds
    offset = 0
    for ct in plan.controllers:
        start = _start_of(plan, ct, chosen)
        out = _tune_one(plan, ct, start, workers=workers, stop=stop, progress=progress, offset=offset)
        if out is None:
            return None
        chosen[ct.name], record["controllers"][ct.name], ran = out
        offset += ran
    if progress is not None and offset < plan.total:  # rounds: fewer trials than the most there could be
        progress(plan.total, plan.total)
    tuned = load_grid(grid.path, grid.extra_settings, grid.seeds_given, tuned=chosen)
    tuned.auto_tune = record
    return tuned


def _start_of(plan: TuningPlan, ct, chosen: dict) -> tuple:
    """The ``tune_from`` controller's chosen values of the keys ``ct`` does not tune itself."""
    if not ct.tune_from:
        return ()
    own = {k for k, _ in ct.tune}
    return tuple(s for s in chosen[ct.tune_from] if s.split("=", 1)[0] not in own)
