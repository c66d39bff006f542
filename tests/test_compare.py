"""``hsmc compare`` (study/compare.py): configs side by side on short runs of the paper's Fig. 3.

* the table's numbers are each config's own ``hsmc run`` metrics.json, to the bit, and the
  ratios are value / the first config's;
* the gains each controller ran with are in compare.json and compare.md;
* with ``--seeds N`` the mean and the 95 % interval are numpy's and scipy's computation from
  the per-seed values, each of which is the seed's own run; the same seeds give the same numbers;
* a bad config (or fewer than 2, or --seeds without noise) is one line naming the file and
  field, exit 2, and nothing is written;
* ``hsmc report`` renders the comparison;
* a comparison file's seeded runs are recorded and resumed (the same compare.json);
  Ctrl-C writes nothing (the quick form) or keeps the records (a comparison file);
* the per-window torque metrics of study.metrics are numpy's and the same bits in pieces;
* the documented UR5 table (docs/comparison.md) reproduces, re-identification included.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import hsmc
from hsmc.study import compare as C

from test_cli import PNG_SIGNATURE, cli

CONFIG_DIR = Path(hsmc.__file__).parent / "configs"
HYBRID, ASMC = CONFIG_DIR / "fig3_alg2.toml", CONFIG_DIR / "fig3_asmc.toml"
# 0.3 s runs with both parameter jumps and two windows inside them
SHORT = ("simulation.duration=0.3", "events.0.time=0.1", "events.1.time=0.2", "metrics.transient=0.05",
         "metrics.windows={early=[0.0,0.15],late=[0.15,0.3]}")
NOISE = ("simulation.noise={q=1e-3,dq=1e-2,seed=0}",)


def _sets(settings):
    return [x for s in settings for x in ("--set", s)]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compare")
    res = cli("compare", HYBRID, ASMC, "--out", tmp / "cmp", *_sets(SHORT))
    assert res.returncode == 0, res.stderr
    runs = {}
    for cfg in (HYBRID, ASMC):
        r = cli("run", cfg, "--out", tmp / cfg.stem, *_sets(SHORT))
        assert r.returncode == 0, r.stderr
        runs[cfg.stem] = json.loads((tmp / cfg.stem / "metrics.json").read_text())
    return tmp / "cmp", json.loads((tmp / "cmp" / "compare.json").read_text()), runs, res


def test_table_is_each_runs_metrics_to_the_bit(compared):
    _, data, runs, _ = compared
    assert [c["name"] for c in data["configs"]] == ["fig3_alg2", "fig3_asmc"]
    for c in data["configs"]:
        m = runs[c["name"]]
        got = c["metrics"]
        for k in ("rms_error", "peak_error", "iae", "control_effort", "chattering", "peak_torque", "switches",
                  "resets"):
            assert got[k] == m[k], (c["name"], k)  # exact: the same float64 through JSON
        for w in ("early", "late"):
            for k in ("rms_error", "iae", "peak_error", "control_effort", "chattering", "peak_torque"):
                assert got[f"windows.{w}.{k}"] == m["windows"][w][k], (c["name"], w, k)
        assert c["status"] == "ok" and c["duration"] == 0.3
    hybrid, asmc = data["configs"]
    assert hybrid["metrics"]["final_candidate"] == runs["fig3_alg2"]["final_candidate"]
    assert asmc["metrics"]["final_candidate"] is None  # not hybrid
    assert hybrid["metrics"]["resets"] >= 1 and asmc["metrics"]["resets"] == 0
    # not the same run twice: the two controllers differ
    assert hybrid["metrics"]["chattering"] != asmc["metrics"]["chattering"]


def test_ratios_to_the_first_config(compared):
    _, data, _, _ = compared
    first, second = data["configs"]
    assert all(v == 1.0 for k, v in first["ratio"].items() if v is not None)
    for k, v in second["metrics"].items():
        ref = first["metrics"][k]
        if k == "final_candidate" or v is None or not ref:
            assert second["ratio"][k] is None, k
        else:
            assert second["ratio"][k] == v / ref, k
    assert second["ratio"]["chattering"] != 1.0


def test_gains_each_ran_with(compared):
    out, data, _, res = compared
    for c in data["configs"]:
        ct = c["controller"]
        assert ct["configured"] == {"lam": 2.0, "kd": 15.0, "k": 125.0, "phi": 0.7, "gamma": 10.0}
        assert ct["applied"] == {"lam": [2.0, 2.0], "kd": [15.0, 15.0], "k": [125.0, 125.0], "phi": [0.7, 0.7],
                                 "gamma": [10.0, 10.0]}
    assert data["configs"][0]["controller"]["kind"] == "hybrid"
    assert data["configs"][0]["controller"]["candidates"] == 41
    assert data["configs"][1]["controller"]["kind"] == "adaptive_smc"
    md = (out / "compare.md").read_text()
    assert "| fig3_alg2 | hybrid (alg2, measured, 41 candidates) | given | 2 | 15 | 125 | 0.7 | 10 |" in md
    assert "| fig3_asmc | adaptive_smc | given | 2 | 15 | 125 | 0.7 | 10 |" in md
    c0, c1 = data["configs"]
    row = next(ln for ln in md.splitlines() if ln.startswith("| chattering |"))
    assert row == (f"| chattering | N m/s | {c0['metrics']['chattering']:.4g} | "
                   f"{c1['metrics']['chattering']:.4g} ({c1['ratio']['chattering']:.3g}x) |")
    assert (out / "compare.png").read_bytes()[:8] == PNG_SIGNATURE
    assert not (out / "compare_box.png").exists()
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert "metrics" in res.stdout and "fig3_asmc" in res.stdout


def test_report_renders_the_comparison(compared):
    out, data, _, _ = compared
    res = cli("report", out)
    assert res.returncode == 0, res.stderr
    html = (out / "report.html").read_text()
    assert "hsmc compare report" in html
    assert 'data-table="compare"' in html and 'data-table="compare_gains"' in html
    assert html.count("data:image/png;base64,") == 1
    assert f"{data['configs'][1]['metrics']['windows.late.rms_error']:.4g}" in html


def test_seeds_mean_and_interval_are_numpys(tmp_path):
    res = cli("compare", HYBRID, ASMC, "--out", tmp_path / "s", "--seeds", "3", *_sets(SHORT + NOISE))
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "s" / "compare.json").read_text())
    assert data["seeds"] == 3
    t = stats.t.ppf(0.975, 2)
    for c in data["configs"]:
        assert c["status"] == ["ok"] * 3 and c["seeds"] == [0, 1, 2]
        for k, cell in c["metrics"].items():
            v = np.array([x for x in cell["values"] if x is not None], dtype=np.float64)
            if k == "final_candidate" and c["name"] == "fig3_asmc":
                assert cell["n"] == 0 and cell["mean"] is None
                continue
            assert cell["n"] == v.size == 3, k
            assert cell["mean"] == float(np.mean(v)), k
            assert cell["ci95"] == pytest.approx(t * np.std(v, ddof=1) / math.sqrt(3), rel=1e-12, abs=0), k
        # the noise acts: the seeds differ
        assert np.std(c["metrics"]["rms_error"]["values"]) > 0
        assert c["metrics"]["rms_error"]["ci95"] > 0
    first, second = data["configs"]
    assert second["ratio"]["rms_error"] == second["metrics"]["rms_error"]["mean"] / first["metrics"]["rms_error"]["mean"]
    assert (tmp_path / "s" / "compare_box.png").read_bytes()[:8] == PNG_SIGNATURE
    md = (tmp_path / "s" / "compare.md").read_text()
    cell = second["metrics"]["rms_error"]
    assert "| rms_error | rad | " in md and f"{cell['mean']:.4g} ± {cell['ci95']:.4g}" in md
    from hsmc.report import build_report
    html = build_report(tmp_path / "s")
    assert html.count("data:image/png;base64,") == 2  # the traces and the box plots
    assert f"{cell['mean']:.4g} ± {cell['ci95']:.4g}" in html and "over 3 seeds" in html
    # seed 1 of the asmc config is that seed's own run
    sc = hsmc.Scenario.from_toml(ASMC, SHORT + NOISE).with_overrides({"simulation.noise.seed": 1})
    assert second["metrics"]["rms_error"]["values"][1] == sc.metrics(sc.run())["rms_error"]


def test_same_seeds_same_numbers():
    entries, _ = C.load_entries([HYBRID, ASMC], SHORT + NOISE, seeds=2)
    a, _ = C.run_entries(entries)
    b, _ = C.run_entries(entries)
    ra, rb = C.build_result(entries, a, seeds=2), C.build_result(entries, b, seeds=2)
    assert ra["configs"] == rb["configs"]


def _one_error_line(res, *words):
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_bad_config_exit_2_nothing_written(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(ASMC.read_text().replace("phi = 0.7", "phi = -0.7"))
    out = tmp_path / "out"
    res = cli("compare", HYBRID, bad, "--out", out, *_sets(SHORT))
    _one_error_line(res, str(bad), "controller.phi")
    assert not out.exists()
    res = cli("compare", HYBRID, "--out", out)
    _one_error_line(res, "at least 2 configs")
    assert not out.exists()
    # the same checks, one line each, through the Python API (a subprocess costs seconds)
    for paths, settings, seeds, words in [
            ([HYBRID, tmp_path / "missing.toml"], (), None, ["missing.toml", "no such config file"]),
            ([HYBRID, ASMC], (), 3, [str(HYBRID), "simulation.noise", "no [simulation.noise] table"]),
            ([HYBRID, ASMC], ("simulation.noise={q=0.0,dq=0.0,seed=0}",), 3, [str(HYBRID), "every seed"]),
            ([HYBRID, ASMC], NOISE, 1, ["--seeds", "(got 1)"]),
            ([HYBRID, bad], SHORT, None, [str(bad), "controller.phi"])]:
        with pytest.raises(C.CompareError) as exc:
            C.load_entries(paths, settings, seeds)
        assert "\n" not in str(exc.value)
        for w in words:
            assert w in str(exc.value), (w, str(exc.value))


def test_one_warning_line_for_different_windows_and_durations():
    _, notes = C.load_entries([HYBRID, ASMC], ())
    assert notes == []
    _, notes = C.load_entries([HYBRID, CONFIG_DIR / "fig2_alg2.toml"], ())  # both 40 s, other windows
    assert len(notes) == 1 and "metrics windows" in notes[0] and "durations" not in notes[0]
    _, notes = C.load_entries([HYBRID, CONFIG_DIR / "ur5_payload_asmc.toml"], ())  # 40 s and 20 s, other windows
    assert len(notes) == 1 and "durations (fig3_alg2 40 s, ur5_payload_asmc 20 s" in notes[0]
    assert "metrics windows" in notes[0] and "\n" not in notes[0]


def test_labels_unique_for_the_same_config_twice():
    entries, _ = C.load_entries([ASMC, ASMC], SHORT)
    assert [e.label for e in entries] == ["fig3_asmc", "fig3_asmc#2"]


def _compare_file(tmp_path, **extra) -> Path:
    lines = [f'configs = ["{HYBRID}", "{ASMC}"]', "seeds = 3",
             "set = [" + ", ".join(f"'{s}'" for s in SHORT + NOISE) + "]"]
    lines += [f"{k} = {v}" for k, v in extra.items()]
    path = tmp_path / "cmp.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_compare_file_resumes_from_its_records(tmp_path):
    spec = _compare_file(tmp_path)
    out = tmp_path / "out"
    first = cli("compare", spec, "--out", out)
    assert first.returncode == 0, first.stderr
    records = (out / "compare.jsonl").read_text().splitlines()
    assert len(records) == 4  # seeds 1 and 2 of both configs (seed 0 is rerun for its traces)
    data = (out / "compare.json").read_text()
    again = cli("compare", spec, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "4 runs taken from" in again.stdout
    assert (out / "compare.jsonl").read_text().splitlines() == records  # nothing run twice
    assert (out / "compare.json").read_text() == data  # the same numbers from the records
    assert json.loads(data)["seeds"] == 3 and json.loads(data)["name"] == "cmp"
    assert (out / "compare.md").read_text().startswith("# Comparison: cmp (fig3_alg2, fig3_asmc)\n")


def test_compare_file_bad_key_exit_2(tmp_path):
    spec = _compare_file(tmp_path, controllers='["x"]')
    res = cli("compare", spec, "--out", tmp_path / "out")
    _one_error_line(res, str(spec), "controllers", "unknown key")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_ctrl_c_writes_nothing_and_a_compare_file_keeps_its_records(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    out = tmp_path / "quick"
    args = [sys.executable, "-m", "hsmc.cli", "compare", str(HYBRID), str(ASMC), "--seeds", "400", "--set", NOISE[0]]
    proc = subprocess.Popen(args + ["--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)  # loaded and running: 800 runs of 40 s take far longer
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and err.splitlines() == ["interrupted: nothing written"], err
    assert not out.exists()
    spec = tmp_path / "cmp.toml"
    spec.write_text(f'configs = ["{HYBRID}", "{ASMC}"]\nseeds = 400\nset = ["{NOISE[0]}"]\n')
    out = tmp_path / "file"
    proc = subprocess.Popen([sys.executable, "-m", "hsmc.cli", "compare", str(spec), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "compare.jsonl").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.splitlines() == [f"interrupted: the finished runs are kept in {out / 'compare.jsonl'}; rerun to resume"]
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["compare.jsonl"]


def test_a_diverged_run_is_written_marked_and_exits_1(tmp_path):
    diverge = ("controller.boundary=sign", "controller.k=1e6", "controller.phi=1e-6", "simulation.state_bound=50.0")
    short = ("simulation.duration=0.3", "events=[]", "metrics.windows={}")
    res = cli("compare", ASMC, CONFIG_DIR / "fig2_smc.toml", "--out", tmp_path / "d", *_sets(short + diverge))
    assert res.returncode == 1, res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith("error: 2 of 2 runs did not end ok (fig2_smc: diverged")
    data = json.loads((tmp_path / "d" / "compare.json").read_text())
    assert [c["status"] for c in data["configs"]] == ["diverged", "diverged"]
    assert all(c["errors"] and c["metrics"]["rms_error"] is not None for c in data["configs"])
    assert "status diverged" in (tmp_path / "d" / "compare.md").read_text()


@pytest.mark.slow
def test_the_documented_ur5_table_is_what_the_code_gives():
    """docs/comparison.md's first table (docs/results/compare_ur5/compare.json) reproduces."""
    root = Path(__file__).resolve().parents[1]
    doc = json.loads((root / "docs" / "results" / "compare_ur5" / "compare.json").read_text())
    paths = [root / c["path"] for c in doc["configs"]]
    entries, _ = C.load_entries(paths)
    metrics, trajs = C.run_entries(entries)
    fresh = json.loads(json.dumps(C.build_result(entries, metrics, trajectories=trajs), default=float))
    for old, new in zip(doc["configs"], fresh["configs"]):
        assert new["metrics"] == old["metrics"] and new["ratio"] == old["ratio"], old["name"]
        assert new["controller"] == old["controller"] and new.get("resets_log") == old.get("resets_log")
        assert new.get("reidentification") == old.get("reidentification")
    hybrid, asmc, paper = fresh["configs"]
    # what the docs say of it
    assert asmc["ratio"]["windows.after_pickup.rms_error"] > 4.5 and asmc["ratio"]["windows.after_drop.rms_error"] > 6
    assert paper["metrics"]["windows.after_pickup.rms_error"] > 10 * asmc["metrics"]["windows.after_pickup.rms_error"]
    assert hybrid["metrics"]["final_candidate"] == 5 and paper["metrics"]["final_candidate"] == 10
    # re-identification: the hybrid's from its reset log (candidate i <-> 0.25 (i - 1) kg), the paper's never
    for jump, mass in zip(hybrid["reidentification"], (3.0, 1.0)):
        i = jump["candidate_then"]
        assert abs(0.25 * (i - 1) - mass) <= 0.25 and 0 < jump["seconds"] < 0.5
        assert any(r["target"] == i and abs(r["t"] - jump["time"] - jump["seconds"]) < 1e-9
                   for r in hybrid["resets_log"])
        later = [r for r in hybrid["resets_log"] if jump["time"] + jump["seconds"] < r["t"] < jump["time"] + 7]
        assert all(abs(0.25 * (r["target"] - 1) - mass) <= 0.25 for r in later)
    assert [j["seconds"] for j in paper["reidentification"]] == [None, None]


def test_window_torque_metrics_are_numpys_and_piece_invariant():
    """study.metrics' per-window control effort, chattering and peak |tau| (added for the
    comparison): numpy's computation on the window's rows, and the same bits in pieces."""
    from hsmc.study.metrics import MetricsAccumulator
    sc = hsmc.Scenario.from_toml(HYBRID, SHORT)
    tr = sc.run()
    whole = sc.metrics(tr)
    acc = MetricsAccumulator(tr.period, tr.n, 0.05, dict(sc.config.metrics.windows))
    for piece in sc.run_segments(37):
        acc.add(piece)
    assert acc.result()["windows"] == whole["windows"]
    for name, (a, b) in sc.config.metrics.windows.items():
        tau = tr.tau[tr.window_slice(a, b)]
        w = whole["windows"][name]
        assert w["control_effort"] == pytest.approx(np.mean(np.sum(tau ** 2, axis=1)), rel=1e-13)
        assert w["chattering"] == pytest.approx(np.abs(np.diff(tau, axis=0)).sum() / (len(tau) * tr.period),
                                                rel=1e-13)
        assert w["peak_torque"] == np.abs(tau).max()
    assert whole["windows"]["early"]["control_effort"] != whole["windows"]["late"]["control_effort"]


# ----------------------------------------------------------------------------- the grid form

def _grid_file(tmp_path, body: str = "", seeds: int = 2, name: str = "grid.toml", head: str = "") -> Path:
    """A grid comparison file: fig3_alg2 shortened, hybrid and adaptive SMC, ideal and noisy (``head``:
    top-level keys, ``body``: tables after them)."""
    short = ", ".join(f'"{k}" = {v}' for k, v in (s.split("=", 1) for s in SHORT))
    text = (head + f'name = "g"\nseeds = {seeds}\nscenarios = ["{HYBRID}"]\nset = {{ {short} }}\n'
            '[controllers.hybrid]\n[controllers.asmc]\nset = { "controller.kind" = "adaptive_smc" }\n'
            '[conditions.ideal]\n[conditions.noisy]\n'
            'set = { "simulation.noise.q" = 1e-3, "simulation.noise.dq" = 1e-2 }\n' + body)
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grid")
    spec = _grid_file(tmp)
    res = cli("compare", spec, "--out", tmp / "out")
    assert res.returncode == 0, res.stderr
    return spec, tmp / "out", json.loads((tmp / "out" / "compare.json").read_text()), res


def test_grid_is_every_cell_and_seed_each_its_own_run(grid_run):
    import pandas as pd
    spec, out, data, res = grid_run
    assert data["kind"] == "compare_grid" and data["runs"] == 8 and data["seeds"] == 2
    assert [(c["controller"], c["condition"]) for c in data["cells"]] == [
        ("hybrid", "ideal"), ("hybrid", "noisy"), ("asmc", "ideal"), ("asmc", "noisy")]
    assert all(c["status"] == ["ok", "ok"] for c in data["cells"])
    # seed 1 of adaptive SMC under noise is that seed's own run, to the bit
    sc = hsmc.Scenario.from_toml(ASMC, SHORT + ("simulation.noise={q=1e-3,dq=1e-2,seed=1}",))
    m = sc.metrics(sc.run())
    cell = data["cells"][3]
    assert cell["gains"]["kind"] == "adaptive_smc"
    for k in ("rms_error", "chattering", "peak_torque", "resets"):
        assert cell["metrics"][k]["values"][1] == m[k], k
    assert cell["metrics"]["windows.late.rms_error"]["values"][1] == m["windows"]["late"]["rms_error"]
    v = np.array(cell["metrics"]["rms_error"]["values"])
    assert cell["metrics"]["rms_error"]["mean"] == float(np.mean(v))
    assert cell["metrics"]["rms_error"]["ci95"] == pytest.approx(stats.t.ppf(0.975, 1) * np.std(v, ddof=1) /
                                                                 math.sqrt(2), rel=1e-12)
    assert np.std(v) > 0  # the noise acts, seed by seed
    # the extras: ∫τᵀτ dt, the peak error after each change, re-identification (hybrid only)
    hyb = data["cells"][0]["metrics"]
    assert {"effort_integral", "change_1.peak_error", "change_2.peak_error", "change_1.reidentification"} <= set(hyb)
    assert "change_1.reidentification" not in cell["metrics"]
    assert cell["ratio"]["rms_error"] == cell["metrics"]["rms_error"]["mean"] / \
        data["cells"][1]["metrics"]["rms_error"]["mean"]
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 8 and list(table["x.controller"]) == ["hybrid"] * 4 + ["asmc"] * 4
    assert list(table["x.seed"]) == [0, 1] * 4 and table["m.effort_integral"].dtype == np.float64
    assert table["m.rms_error"].tolist()[7] == cell["metrics"]["rms_error"]["values"][1]
    for cond in ("ideal", "noisy"):
        for fig in ("box", "traces"):
            assert (out / f"{fig}_fig3_alg2_{cond}.png").read_bytes()[:8] == PNG_SIGNATURE
    md = (out / "compare.md").read_text()
    assert "| fig3_alg2 | asmc | all | adaptive_smc | given | 2 | 15 | 125 | 0.7 | 10 |" in md
    assert "the same applied λ, K_d and φ for every controller and condition" in md
    assert "## fig3_alg2, noisy" in md and "peak_error after change 1 (t = 0.1 s)" in md
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and p.name != ".lock"]


def test_grid_report_section(grid_run):
    _, out, data, _ = grid_run
    from hsmc.report import build_report
    html = build_report(out)
    assert 'data-table="compare_grid_arms"' in html and 'data-table="compare_gains"' in html
    assert html.count('data-table="compare"') == 2 and html.count("data:image/png;base64,") == 4
    cell = data["cells"][3]["metrics"]["rms_error"]
    assert f"{cell['mean']:.4g} ± {cell['ci95']:.4g}" in html


def test_grid_resumes_after_an_interruption_with_the_same_records(grid_run, tmp_path):
    import threading
    from hsmc.study.batch import strict_json
    from hsmc.study.sweep import SweepFolderError
    spec, _, data, _ = grid_run
    grid = C.load_grid(spec)
    # the stop must land while runs are in flight: the 8 runs (about 2.5 ms each) are handed to
    # the pool at once, and on a loaded machine all of them may end before it does; then the
    # batch is complete, not interrupted, and the attempt is repeated in a fresh folder
    for attempt in range(5):
        stop = threading.Event()
        out = tmp_path / f"out{attempt}"
        res, records, _ = C.run_grid(grid, out, workers=1, stop=stop,
                                     progress=lambda done, total, stop=stop: stop.set() if done >= 3 else None)
        if res.interrupted:
            break
    assert res.interrupted and records is None
    kept = (out / C.GRID_RECORDS).read_text().splitlines()
    assert 3 <= len(kept) < 8
    res, records, traces = C.run_grid(grid, out, workers=1)
    assert res.resumed == len(kept) and len(records) == 8 and sorted(traces) == [0, 1, 2, 3]
    assert (out / C.GRID_RECORDS).read_text().splitlines()[:len(kept)] == kept  # nothing rerun, appended
    result = json.loads(json.dumps(strict_json(C.build_grid_result(grid, records))))
    assert result == data  # the same numbers as the uninterrupted run
    # a changed file is refused (or starts fresh with force_new)
    other = C.load_grid(spec, seeds=3)
    with pytest.raises(SweepFolderError, match="holds a different comparison"):
        C.run_grid(other, out)
    assert (out / C.GRID_RECORDS).read_text().splitlines()[:len(kept)] == kept


def test_grid_bad_field_one_line_exit_2_nothing_written(tmp_path):
    out = tmp_path / "out"
    bad = _grid_file(tmp_path, '[controllers.smc]\nset = { "controller.kind" = "smc", "controller.k" = -1.0 }\n')
    res = cli("compare", bad, "--out", out)
    _one_error_line(res, str(bad), "controllers.smc.set", "controller.k")
    assert not out.exists()
    for body, words in [
            ('[controllers.x]\ngains = 1\n', ["controllers.x.gains", "unknown field"]),
            ('[conditions.x]\nset = { "simulation.nois.q" = 1e-3 }\n', ["conditions.x.set", "simulation.nois"]),
            ('[conditions.x]\nset = { "controller.nope" = 1.0 }\n', ["conditions.x.set", "controller.nope",
                                                                       "unknown key"]),
            ('[controllers.x]\nset = { "controller.kind" = "no_such_kind" }\n', ["controllers.x.set",
                                                                                 "controller.kind", "no_such_kind"]),
            ('[conditions.x]\nset = { "simulation.control_period" = -0.001 }\n', ["conditions.x.set",
                                                                                   "simulation.control_period"]),
            ('[conditions.x]\nset = { "events.5.time" = 1.0 }\n', ["conditions.x.set", "events"]),
            ('', ["extra", "unknown key"]),
            ('[conditions.x]\nset = 3\n', ["conditions.x.set", "must be a table"])]:
        path = _grid_file(tmp_path, body, name="bad.toml", head="" if body else "extra = 1\n")
        with pytest.raises(C.CompareError) as exc:
            C.load_grid(path)
        text = str(exc.value)
        assert "\n" not in text and text.startswith(str(path)), text
        for w in words:
            assert w in text, (w, text)
    with pytest.raises(C.CompareError, match="seeds"):
        C.load_grid(_grid_file(tmp_path, seeds=0, name="bad.toml"))


def test_grid_takes_any_dotted_override_as_set_does(tmp_path):
    from hsmc.study.config import apply_settings, read_toml
    body = ('[controllers.hybrid_paper]\nset = { "controller.criterion.kind" = "oracle", "controller.k" = 60.0 }\n'
            '[conditions.slow]\nset = { "simulation.control_period" = 0.002, "simulation.noise" = { q = 1e-4 } }\n')
    grid = C.load_grid(_grid_file(tmp_path, body, seeds=3))
    assert grid.total == 3 * 3 * 3
    cell = next(c for c in grid.cells if (c.controller, c.condition) == ("hybrid_paper", "slow"))
    cfg = cell.scenario.config
    assert cfg.controller.criterion.kind == "oracle" and cfg.controller.k == 60.0
    assert cfg.simulation.control_period == 0.002 and cfg.simulation.noise.q == 1e-4
    asmc = next(c for c in grid.cells if (c.controller, c.condition) == ("asmc", "noisy")).scenario.config
    assert asmc.controller.kind == "adaptive_smc" and asmc.simulation.noise.dq == 1e-2
    # the settings are --set's: the same text gives the same config
    text = SHORT + ("controller.criterion.kind=oracle", "controller.k=60.0", "simulation.control_period=0.002",
                    "simulation.noise={q=1e-4}", "simulation.noise.seed=0")
    from hsmc.study.config import parse_config
    want = parse_config(apply_settings(read_toml(HYBRID), text), str(HYBRID), HYBRID.parent)
    assert want.to_data() == cfg.to_data()
    seeds = [sc.config.simulation.noise.seed for sc, x in grid.points() if x["controller"] == "hybrid_paper"
             and x["condition"] == "slow"]
    assert seeds == [0, 1, 2]


@pytest.mark.slow
def test_the_documented_paper_grid_is_what_the_code_gives(tmp_path):
    """docs/comparison.md's Fig. 3 grid (docs/results/compare_paper/compare.json, ten controllers x two
    conditions x 20 seeds) reproduces: every cell's gains and the per-seed value of every metric on the
    first 2 seeds (seeds = 2: 40 of its 400 runs), and what the docs say of it."""
    root = Path(__file__).resolve().parents[1]
    doc = json.loads((root / "docs" / "results" / "compare_paper" / "compare.json").read_text())
    assert doc["seeds"] == 20 and len(doc["controllers"]) == 10
    grid = C.load_grid(CONFIG_DIR / "compare" / "paper.toml", seeds=2)
    res, records, _ = C.run_grid(grid, tmp_path / "out")
    fresh = C.build_grid_result(grid, records)
    from hsmc.study.batch import strict_json
    fresh = json.loads(json.dumps(strict_json(fresh)))
    for old, new in zip(doc["cells"], fresh["cells"], strict=True):
        where = (old["controller"], old["condition"])
        assert new["gains"] == old["gains"], where
        assert set(new["metrics"]) == set(old["metrics"]), where
        for key, m in new["metrics"].items():
            assert m["values"] == old["metrics"][key]["values"][:2], (where, key)
    assert fresh["tuning"] == {"fig3_alg2": {"same": True, "differ": []}}
    by = {(c["controller"], c["condition"]): c["metrics"] for c in doc["cells"]}
    # what the docs say of it
    h, a = by["hybrid", "ideal"], by["adaptive_smc", "ideal"]
    assert a["windows.before_jump.rms_error"]["mean"] > 200 * h["windows.before_jump.rms_error"]["mean"]
    assert h["change_1.peak_error"]["mean"] < a["change_1.peak_error"]["mean"]
    assert h["change_2.peak_error"]["mean"] > a["change_2.peak_error"]["mean"]  # where the hybrid loses
    assert h["change_2.reidentification"]["values"] == pytest.approx([2.087] * 20, abs=1e-9)
    rms = {k: {w: by[k][f"windows.{w}.rms_error"]["mean"] for w in ("before_jump", "between_jumps",
                                                                     "after_second_jump")} for k in by}
    for cond in ("ideal", "noisy"):
        # after the second jump the hybrid has the lowest error of all ten, computed torque with the true model
        # included; between the jumps switching and tuning beats it, and before the first jump composite
        # adaptation does (docs/comparison.md)
        assert all(rms["hybrid", cond]["after_second_jump"] < rms[k]["after_second_jump"]
                   for k in rms if k[1] == cond and k[0] != "hybrid"), cond
        assert rms["switching_tuning", cond]["between_jumps"] < rms["hybrid", cond]["between_jumps"]
        assert rms["composite_adaptive", cond]["before_jump"] < rms["hybrid", cond]["before_jump"]


@pytest.mark.slow
def test_grid_on_a_dask_cluster_gives_the_same_result(grid_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    from hsmc.study.batch import strict_json
    spec, _, data, _ = grid_run
    grid = C.load_grid(spec)
    with distributed.LocalCluster(host="127.0.0.1", protocol="tcp", processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res, records, traces = C.run_grid(grid, tmp_path / "out", client=client)
    assert res.done == 8 and sorted(traces) == [0, 1, 2, 3]
    assert json.loads(json.dumps(strict_json(C.build_grid_result(grid, records)))) == data


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5", "panda", "ur5_tuned", "panda_tuned"])
def test_the_shipped_robot_grids_validate_every_cell(name):
    """configs/compare/{ur5,panda}.toml: every controller x condition cell of the payload
    scenario is a valid config with buildable components (load_grid checks them all), and
    each non-ideality condition reaches the plant (its components carry it)."""
    path = Path(hsmc.__file__).parent / "configs" / "compare" / f"{name}.toml"
    grid = C.load_grid(path)
    assert len(grid.cells) == 10 * 6
    assert {"ideal", "noise", "encoders", "actuator", "friction"} <= {c.condition for c in grid.cells}
    friction = next(c for c in grid.cells if c.condition == "friction" and c.controller == "hybrid")
    assert friction.scenario.components().nonideal.friction is not None
