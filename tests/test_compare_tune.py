"""The auto-tune of a grid comparison (``study.tune``): each controller's own gains chosen by a
grid search on a training scenario that is not an evaluation scenario, the choice applied to
every cell, the procedure recorded; bad files refused in one line before anything runs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

import hsmc
from hsmc import Scenario
from hsmc.study import tune as T
from hsmc.study.compare import CompareError, auto_tune_lines, load_grid, run_grid

CONFIGS = Path(hsmc.__file__).parent / "configs"
SHORT = ('set = { "simulation.duration" = 3.0, "events.0.time" = 1.0, "events.1.time" = 2.0, '
         '"metrics.transient" = 0.2, "metrics.windows" = { a = [1.2, 2.0], b = [2.2, 3.0] } }')
TRAIN = ('[tuning]\nscenario = "{cfg}"\n'
         'set = {{ "events.0.theta" = [6.0, 6.0], "events.1.theta" = [3.0, 3.0], "reference.amplitude" = 0.8 }}\n')
CONTROLLERS = '''
[controllers.asmc]
tune = { "controller.gamma" = [2.0, 10.0, 40.0] }

[controllers.asmc_k]
tune_from = "asmc"
tune = { "controller.k" = [60.0, 125.0] }

[controllers.asmc_as_configured]
'''


def _file(tmp_path, body: str = CONTROLLERS, tuning: str | None = None, name="tune.toml") -> Path:
    cfg = CONFIGS / "fig3_asmc.toml"
    text = (f'name = "t"\nscenarios = ["{cfg}"]\n{SHORT}\n'
            + (TRAIN.format(cfg=cfg) if tuning is None else tuning) + body)
    path = tmp_path / name
    path.write_text(text)
    return path


def _trial(gamma=None, k=None):
    """One trial by hand: the training scenario with the grid's settings and the point's."""
    sets = ["simulation.duration=3.0", "events.0.time=1.0", "events.1.time=2.0", "metrics.transient=0.2",
            'metrics.windows={"a" = [1.2, 2.0], "b" = [2.2, 3.0]}',
            "events.0.theta=[6.0, 6.0]", "events.1.theta=[3.0, 3.0]", "reference.amplitude=0.8"]
    sets += [f"controller.gamma={gamma}"] if gamma is not None else []
    sets += [f"controller.k={k}"] if k is not None else []
    sc = Scenario.from_toml(CONFIGS / "fig3_asmc.toml", settings=sets)
    m = sc.metrics(sc.run())
    return sum(math.log(w["rms_error"]) for w in m["windows"].values()) / 2


def test_each_controller_gets_the_argmin_of_its_own_grid_on_the_training_scenario(tmp_path):
    grid = load_grid(_file(tmp_path))
    tuned = T.tune_grid(grid, workers=2)
    rec = tuned.auto_tune["controllers"]
    # the objective of every trial is the mean ln(RMS) of the training run, recomputed by hand
    by_hand = [_trial(gamma=g) for g in (2.0, 10.0, 40.0)]
    assert [t["objective"] for t in rec["asmc"]["trials"]] == pytest.approx(by_hand, rel=0, abs=1e-12)
    best = min(range(3), key=lambda i: by_hand[i])
    assert rec["asmc"]["chosen_index"] == best
    g = (2.0, 10.0, 40.0)[best]
    assert rec["asmc"]["chosen"] == [f"controller.gamma={g!r}"]
    # a choice at an end of a list of three is said (a list of two never is)
    assert rec["asmc"]["at_end"] == ([] if best == 1 else ["controller.gamma"]) and rec["asmc_k"]["at_end"] == []
    # tune_from: asmc_k starts from asmc's gamma and tunes only k
    assert rec["asmc_k"]["start"] == [f"controller.gamma={g!r}"]
    by_hand_k = [_trial(gamma=g, k=k) for k in (60.0, 125.0)]
    assert [t["objective"] for t in rec["asmc_k"]["trials"]] == pytest.approx(by_hand_k, rel=0, abs=1e-12)
    kk = (60.0, 125.0)[min(range(2), key=lambda i: by_hand_k[i])]
    assert (g, kk) != (10.0, 125.0)  # the choice differs from the configured gains: the check below can fail
    # the choice is what every cell runs; the untuned controller runs as configured
    cells = {c.controller: c.scenario.config.controller for c in tuned.cells}
    assert cells["asmc"].gamma == g and cells["asmc_k"].gamma == g and cells["asmc_k"].k == kk
    assert cells["asmc_as_configured"].gamma == 10.0 and cells["asmc_as_configured"].k == 125.0
    assert "asmc_as_configured" not in rec
    # the evaluation cells are not the training runs (other events), and the grid's own windows apply
    assert [e.theta for e in tuned.cells[0].scenario.config.events] == [[4.0, 4.0], [2.0, 2.0]]


def test_an_untuned_grid_with_tuning_is_refused_by_run_grid(tmp_path):
    grid = load_grid(_file(tmp_path))
    with pytest.raises(CompareError, match="tune_grid first"):
        run_grid(grid, tmp_path / "out")
    assert not (tmp_path / "out").exists()


BAD = [
    ("tuning on the evaluation scenario", dict(tuning='[tuning]\nscenario = "{cfg}"\n'),
     "tuning.scenario: the training scenario is the evaluation scenario"),
    ("tune_from a later controller", dict(body=CONTROLLERS.replace('tune_from = "asmc"', 'tune_from = "nope"')),
     "controllers.asmc_k.tune_from: 'nope' is not a tuned controller before it"),
    ("a tune that is not a list", dict(body='[controllers.a]\ntune = { "controller.gamma" = 2.0 }\n'),
     "controllers.a.tune.controller.gamma: must be a non-empty list"),
    ("too many points", dict(body='[controllers.a]\ntune = { "controller.gamma" = ' + str([1.0 + i for i in range(9)])
                             + ', "controller.k" = ' + str([50.0 + i for i in range(8)]) + ' }\n'),
     "controllers.a.tune: 72 points; at most 64"),
    ("tune on a condition", dict(body=CONTROLLERS + '[conditions.c]\ntune = { "controller.gamma" = [1.0] }\n'),
     "conditions.c.tune: a condition is not tuned"),
    ("no tune anywhere", dict(body="[controllers.a]\n"), "tuning: no controller has a tune grid"),
    ("tune without [tuning]", dict(tuning=""), "controllers.asmc.tune: needs a [tuning] table"),
    ("a bad value in the grid", dict(body='[controllers.a]\ntune = { "controller.gamma" = [1.0, -3.0] }\n'),
     "controllers.a.tune (controller.gamma=-3.0)"),
    ("an unknown [tuning] field", dict(tuning=TRAIN + 'seeds = 3\n'), "tuning.seeds: unknown field"),
    ("tuning a key outside the controller", dict(body='[controllers.a]\ntune = { "metrics.transient" = [0.1, 0.2] }\n'),
     "controllers.a.tune.metrics.transient: only a controller's own gains are tuned"),
    ("tuning the controller's kind", dict(body='[controllers.a]\ntune = { "controller.kind" = ["smc", "adaptive_smc"] }\n'),
     "controllers.a.tune.controller.kind: only a controller's own gains are tuned"),
    ("a condition changing a tuned gain", dict(body=CONTROLLERS + '[conditions.c]\nset = { "controller.gamma" = 99.0 }\n'),
     "conditions.c.set: sets controller.gamma, which the auto-tune chooses for controllers.asmc"),
    ("a set clashing with tune_from", dict(body=CONTROLLERS.replace('tune_from = "asmc"',
                                                                    'tune_from = "asmc"\nset = { "controller.gamma" = 3.0 }')),
     "controllers.asmc_k.set: sets controller.gamma, which its auto-tune chooses"),
    ("an empty tune_from", dict(body=CONTROLLERS.replace('tune_from = "asmc"', 'tune_from = ""')),
     "controllers.asmc_k.tune_from: must name an earlier tuned controller"),
    ("a malformed window", dict(tuning=TRAIN + 'windows = {{ a = [2.0, 1.0] }}\n'),
     "tuning.windows.a: must be [start, end] in seconds with start < end"),
    ("a window after the training run", dict(tuning=TRAIN + 'windows = {{ a = [5.0, 6.0] }}\n'),
     "tuning.windows: window a = [5, 6] s starts at or after the end of the training run (3 s)"),
    ("a missing training file", dict(tuning='[tuning]\nscenario = "nope.toml"\n'),
     "tuning.scenario: no such config file"),
    ("a comparison file as the training scenario", dict(tuning='[tuning]\nscenario = "tune.toml"\n'),
     "tuning.scenario: tune.toml is a comparison file, not a scenario config"),
    ("the evaluation scenario with another controller only",
     dict(tuning='[tuning]\nscenario = "{cfg}"\nset = {{ "controller.lam" = 2.0001 }}\n'),
     "tuning.scenario: the training scenario is the evaluation scenario"),
]


@pytest.mark.parametrize("label,kw,message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_auto_tune_is_one_line_naming_the_field(tmp_path, label, kw, message):
    if "tuning" in kw:
        kw = dict(kw, tuning=kw["tuning"].format(cfg=CONFIGS / "fig3_asmc.toml").replace("{{", "{").replace("}}", "}"))
    with pytest.raises(CompareError) as exc:
        T.plan_tuning(load_grid(_file(tmp_path, **kw)))
    text = str(exc.value)
    assert message in text and "\n" not in text and text.startswith(str(tmp_path / "tune.toml"))


def test_the_objective_is_the_mean_log_rms_over_the_windows():
    w = lambda *r: {"status": "ok", "windows": {f"w{i}": {"rms_error": x} for i, x in enumerate(r)}}  # noqa: E731
    assert T.objective(w(0.01, 0.0001)) == pytest.approx(math.log(1e-3), abs=1e-15)  # each window by its ratio
    assert T.objective({"status": "ok", "rms_error": 0.5}) == math.log(0.5)  # no windows: the whole run
    assert T.objective({**w(0.1), "status": "diverged"}) == math.inf
    assert T.objective(w(0.1, None)) == math.inf and T.objective(w(0.1, 0.0)) == -math.inf


def test_the_cli_tunes_then_runs_and_states_the_procedure(tmp_path):
    path = _file(tmp_path)
    out = tmp_path / "out"
    cli = [str(Path(sys.executable).parent / "hsmc")]
    r = subprocess.run(cli + ["compare", str(path), "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "auto-tune asmc: controller.gamma=" in r.stdout and "Traceback" not in r.stderr
    result = json.loads((out / "compare.json").read_text())
    rec = result["auto_tune"]["controllers"]
    assert set(rec) == {"asmc", "asmc_k"} and len(rec["asmc"]["trials"]) == 3
    md = (out / "compare.md").read_text()
    assert "## Auto-tune on a training scenario" in md and "**" + rec["asmc"]["chosen"][0].split("=")[1] in md
    # the gains table gives what each ran with: the chosen gamma
    gains = {c["controller"]: c["gains"] for c in result["cells"]}
    g = float(rec["asmc"]["chosen"][0].split("=")[1])
    assert gains["asmc"]["applied"]["gamma"] in (g, [g, g]) and gains["asmc_as_configured"]["applied"]["gamma"] in (
        10.0, [10.0, 10.0])
    # the HTML report renders the trials as tables, not raw Markdown
    from hsmc.report import build_report
    html = build_report(out)
    assert html.count('data-table="compare_auto_tune"') == 2 and "(chosen)" in html
    assert "<p>## Auto-tune" not in html and "<p>- asmc" not in html
    # a bad file: exit 2, one line, nothing written
    bad = _file(tmp_path, body='[controllers.a]\ntune = { "controller.gamma" = [1.0, -3.0] }\n', name="bad.toml")
    r = subprocess.run(cli + ["compare", str(bad), "--out", str(tmp_path / "out2")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "out2").exists()


def test_rounds_recentre_each_list_on_an_edge_choice_until_it_is_the_middle(tmp_path):
    """tuning.rounds (contract 3b): while the choice is at an end of its list, the list is
    re-centred on it at the same ratios and only the new points run; the last round's best is
    chosen.  Replayed by hand from the trials' objectives, each recomputed from its own run."""
    body = '[controllers.asmc]\ntune = { "controller.gamma" = [6.4, 25.6, 102.4] }\n'
    tuning = TRAIN.format(cfg=CONFIGS / "fig3_asmc.toml").replace("{{", "{").replace("}}", "}") + "rounds = 5\n"
    grid = load_grid(_file(tmp_path, body=body, tuning=tuning))
    plan = T.plan_tuning(grid)
    assert plan.rounds == 5 and plan.total == 15
    seen = []
    tuned = T.tune_grid(grid, plan, workers=2, progress=lambda k, n: seen.append((k, n)))
    rec = tuned.auto_tune["controllers"]["asmc"]
    # by hand: the pattern search over gamma with the objective of each trial's own run
    score, lists, path = {}, [6.4, 25.6, 102.4], []
    for rnd in range(1, 6):
        for g in lists:
            score.setdefault(g, _trial(gamma=g))
        best = min(range(3), key=lambda i: (score[lists[i]], i))
        path.append((rnd, list(lists), lists[best]))
        if best == 1:
            break
        lists = [float(f"{lists[best] * (v / lists[1]):.12g}") for v in lists]
    assert 1 < len(path) < 5, path  # moved, then stopped at a middle choice before the last round
    assert rec["rounds"] == len(path) and rec["runs"] == len(score)
    assert [t["round"] for t in rec["trials"]] == [r for r, lst, _ in path for _ in lst]
    assert [float(t["set"][0].split("=")[1]) for t in rec["trials"]] == [g for _, lst, _ in path for g in lst]
    assert [t["objective"] for t in rec["trials"]] == pytest.approx([score[g] for _, lst, _ in path for g in lst],
                                                                    rel=0, abs=1e-12)
    g = path[-1][2]
    assert rec["chosen"] == [f"controller.gamma={g!r}"] and tuned.cells[0].scenario.config.controller.gamma == g
    assert rec["at_end"] == []  # it stopped at a middle choice
    assert seen[-1] == (plan.total, plan.total)  # the bar ends full when fewer trials ran than could have
    lines = "\n".join(auto_tune_lines(tuned.auto_tune))
    assert f"asmc: {len(path)} rounds ({len(score)} trials run" in lines and "| round |" in lines


def test_rounds_that_end_on_an_end_choice_say_so(tmp_path):
    """Contract 3b and 5: with too few rounds to reach the middle, the last round's choice is at
    an end of its list, and the record says which key (the lists of the last round, not the
    next's)."""
    body = '[controllers.asmc]\ntune = { "controller.gamma" = [6.4, 25.6, 102.4] }\n'
    tuning = TRAIN.format(cfg=CONFIGS / "fig3_asmc.toml").replace("{{", "{").replace("}}", "}") + "rounds = 2\n"
    tuned = T.tune_grid(load_grid(_file(tmp_path, body=body, tuning=tuning)), workers=2)
    rec = tuned.auto_tune["controllers"]["asmc"]
    assert rec["rounds"] == 2 and rec["chosen"] == ["controller.gamma=1.6"] and rec["at_end"] == ["controller.gamma"]
    assert [float(t["set"][0].split("=")[1]) for t in rec["trials"][3:]] == [1.6, 6.4, 25.6]
    assert "at an end of its list: controller.gamma" in "\n".join(auto_tune_lines(tuned.auto_tune))


def test_a_later_rounds_refused_point_is_recorded_and_scores_inf(tmp_path):
    """Contract 3b: a re-centred value the schema refuses (here a negative k) is not run; its
    trial says why and scores +inf, while a valid point of the same round runs."""
    body = '[controllers.asmc]\ntune = { "controller.k" = [60.0, 125.0, 250.0] }\n'
    tuning = TRAIN.format(cfg=CONFIGS / "fig3_asmc.toml").replace("{{", "{").replace("}}", "}") + "rounds = 2\n"
    grid = load_grid(_file(tmp_path, body=body, tuning=tuning))
    plan = T.plan_tuning(grid)
    ct = plan.controllers[0]
    out = T._run_points(plan, ct, (), [("controller.k=-5.0",), ("controller.k=100.0",)], 2, workers=1, stop=None,
                        progress=None, offset=0)
    bad, score = out[("controller.k=-5.0",)]
    assert score == math.inf and bad["status"] == "error" and bad["error"].startswith("refused: ")
    assert "controller.k" in bad["error"] and bad["objective"] is None
    good, score = out[("controller.k=100.0",)]
    assert good["status"] == "ok" and score == pytest.approx(_trial(k=100.0), rel=0, abs=1e-12)


@pytest.mark.parametrize("rounds,body,message", [
    ("0", None, "tuning.rounds: must be a whole number from 1 to 8 (got 0)"),
    ("9", None, "tuning.rounds: must be a whole number from 1 to 8 (got 9)"),
    ('"2"', None, "tuning.rounds: must be a whole number from 1 to 8 (got '2')"),
    ("2", '[controllers.a]\ntune = { "controller.gamma" = [2.0, 10.0] }\n',
     "controllers.a.tune.controller.gamma: with tuning.rounds > 1 the values must be an odd number (at least 3)"),
    ("2", '[controllers.a]\ntune = { "controller.gamma" = [0.0, 10.0, 40.0] }\n',
     "controllers.a.tune.controller.gamma: with tuning.rounds > 1"),
])
def test_bad_rounds_are_one_line_naming_the_field(tmp_path, rounds, body, message):
    tuning = TRAIN.format(cfg=CONFIGS / "fig3_asmc.toml").replace("{{", "{").replace("}}", "}") + f"rounds = {rounds}\n"
    with pytest.raises(CompareError) as exc:
        T.plan_tuning(load_grid(_file(tmp_path, body=body or CONTROLLERS.replace("[60.0, 125.0]", "[60.0, 125.0, 250.0]"),
                                      tuning=tuning)))
    assert message in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("name,trials", [("paper_tuned", 102), ("ur5_tuned", 120), ("panda_tuned", 120)])
def test_the_shipped_tuned_grids_plan_the_documented_trials(name, trials):
    """configs/compare/*_tuned.toml: each validates, and its auto-tune is the rule of
    docs/comparison.md (every own gain at its shipped value and 4x either side; the hybrid
    starts from adaptive SMC's choice), with the number of trials the docs give."""
    from hsmc.study.compare import load_grid
    grid = load_grid(Path(hsmc.__file__).parent / "configs" / "compare" / f"{name}.toml")
    plan = T.plan_tuning(grid)
    assert sum(len(plan.points(ct)) for ct in plan.controllers) == trials
    for ct in plan.controllers:
        for _key, values in ct.tune:
            assert len(values) == 3 and values[2] / values[1] == pytest.approx(4.0, rel=0.05) \
                and values[1] / values[0] == pytest.approx(4.0, rel=0.05), (name, ct.name, _key, values)
    assert next(ct for ct in plan.controllers if ct.name == "hybrid").tune_from == "adaptive_smc"


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_the_shipped_round_grids_continue_the_one_round_files_rule(arm):
    """configs/compare/{ur5,panda}_friction_tuned_rounds.toml (docs/comparison.md, "Tuned in
    rounds"): the one-round file's controllers and lists, up to 4 rounds, and the hybrid's
    filter bandwidth and dwell tuned after its criterion (from its choice), x4 apart."""
    from hsmc.study.compare import load_grid
    folder = Path(hsmc.__file__).parent / "configs" / "compare"
    one = T.plan_tuning(load_grid(folder / f"{arm}_friction_tuned.toml"))
    plan = T.plan_tuning(load_grid(folder / f"{arm}_friction_tuned_rounds.toml"))
    assert one.rounds == 1 and plan.rounds == 4
    first = {ct.name: ct.tune for ct in one.controllers}
    mine = {ct.name: ct for ct in plan.controllers}
    assert all(mine[name].tune == tune for name, tune in first.items())
    extra = mine["hybrid_friction_model_filter"]
    assert extra.tune_from == "hybrid_friction_model" and [k for k, _ in extra.tune] == [
        "controller.criterion.filter_bandwidth", "controller.supervisor.dwell"]
    assert all(v[1] / v[0] == pytest.approx(4.0) and v[2] / v[1] == pytest.approx(4.0) for _, v in extra.tune)
    assert [len(plan.points(ct)) for ct in plan.controllers] == [27, 27, 9] and plan.total == 4 * 63
    # the noise-trained variant: the same grid, the sensor noise added to the training scenario only
    noisy = T.plan_tuning(load_grid(folder / f"{arm}_noise_tuned_rounds.toml"))
    assert [(ct.name, ct.tune, ct.tune_from) for ct in noisy.controllers] == [
        (ct.name, ct.tune, ct.tune_from) for ct in plan.controllers] and noisy.rounds == 4
    noise = {"simulation": {"noise": {"q": 1e-4, "dq": 1e-3}}}
    assert noisy.base["simulation"]["noise"] == {**plan.base["simulation"].get("noise", {}), **noise["simulation"]["noise"]}
    assert [c.scenario.to_dict() for c in noisy.grid.cells] == [c.scenario.to_dict() for c in plan.grid.cells]


def _documented_choices(md: Path) -> dict:
    """Per controller the settings compare.md's "Controllers and conditions" table gives (its
    own set and the auto-tune's choice)."""
    import re
    out = {}
    for line in md.read_text().splitlines():
        if line.startswith("| controller | "):
            cols = [c.strip() for c in line.strip("|").split(" | ")]
            out[cols[1]] = tuple(re.findall(r"`([^`]+)`", cols[-1]))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5_friction_tuned_rounds", "panda_friction_tuned_rounds",
                                  "ur5_noise_tuned_rounds", "panda_noise_tuned_rounds",
                                  "ur5_instruments_tuned_rounds", "panda_instruments_tuned_rounds"])
def test_the_documented_round_grids_are_what_the_files_give(name):
    """docs/results/compare_<name>/ (docs/comparison.md, "Tuned in rounds"): the shipped file with
    the choices compare.md records gives every documented run (the same run ids: the same
    resolved configs), and seed 0 of each cell under the noise reruns to the documented
    metrics, bit for bit.
    (The trials themselves take about a minute; the test of the rounds above checks them.)"""
    import pyarrow.parquet as pq
    from hsmc.study.batch import run_id
    root = Path(__file__).resolve().parents[1]
    folder = root / "docs" / "results" / f"compare_{name}"
    chosen = _documented_choices(folder / "compare.md")
    grid = load_grid(CONFIGS / "compare" / f"{name}.toml", tuned=chosen)
    table = pq.read_table(folder / "results.parquet").to_pylist()
    rows = {r["run_id"]: r for r in table}  # two cells may be one config (a choice of the shipped values)
    points = list(grid.points())
    assert sorted(run_id(sc) for sc, _ in points) == sorted(r["run_id"] for r in table) and len(table) == grid.total
    keys = ("m.rms_error", "m.windows.pickup_1s.rms_error", "m.windows.after_pickup.rms_error",
            "m.windows.drop_1s.rms_error", "m.windows.after_drop.rms_error", "m.resets")
    for sc, x in points:
        if x["seed"] == 0 and x["condition"] == "target_noise":  # the noisy condition's first seed
            m = sc.metrics(sc.run(raise_on_divergence=False))
            flat = {"m.rms_error": m["rms_error"], "m.resets": m["resets"],
                    **{f"m.windows.{w}.rms_error": v["rms_error"] for w, v in m["windows"].items()}}
            row = rows[run_id(sc)]
            assert [flat[k] for k in keys] == [row[k] for k in keys], (x, [flat[k] for k in keys])
