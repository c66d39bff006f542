"""hsmc.report and hsmc.study.sweep_plots: one self-contained HTML report per output
folder (run, reproduce, sweep), sweep curves and heat maps, and the report in a real
headless browser (Debian's chromium, installed by the set-up when it is missing)."""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.report import cli_report, detect_kind, write_report
from hsmc.study.sweep_plots import cli_plot, load_sweep, plot_sweep

from helpers import run_cli, set_toml

CONFIG_DIR = Path(hsmc.__file__).parent / "configs"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
IMG = re.compile(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"')
HOSTILE = 'run <script>alert("x")</script> & <b>bold</b>'  # user text that must come out escaped
DURATION = 5.0
WINDOWS = {"first_2s": [0.0, 2.0], "after_2s": [2.0, 5.0]}


# ----------------------------------------------------------------------------- folders

def short(config: str, overrides=None):
    """A bundled scenario, 5 s long with windows inside the run (and no parameter jumps)."""
    sc = hsmc.Scenario.from_toml(CONFIG_DIR / f"{config}.toml")
    return sc.with_overrides({"simulation.duration": DURATION, "events": [], "metrics.windows": WINDOWS,
                              **(overrides or {})})


def flatten(prefix, value, into):
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}", v, into)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            flatten(f"{prefix}.{i}", v, into)
    else:
        into[prefix] = value


def write_parquet_sweep(folder: Path, name: str, thetas, extra_rows=(), scenario_name=None):
    """A sweep folder in the results.parquet schema: run_id, status, error, x.*, m.*."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from hsmc.study.batch import run_batch

    base = short(name, {"name": scenario_name} if scenario_name else None)
    scenarios = [base.with_overrides({"plant.theta": list(t)}) for t in thetas]
    res = run_batch(scenarios, workers=2)
    rows = []
    for i, (t, m) in enumerate(zip(thetas, res.metrics)):
        row = {"run_id": f"r{i:03d}", "status": m["status"], "error": None}
        flatten("x.plant.theta", list(t), row)
        for k, v in m.items():
            if k not in ("status", "switch_log"):
                flatten(f"m.{k}", v, row)
        rows.append(row)
    for extra in extra_rows:
        row = {k: None for k in rows[0]}
        row.update(extra)
        rows.append(row)
    folder.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), folder / "results.parquet")
    (folder / "summary.json").write_text(json.dumps({"runs": len(rows), "config": f"{name}.toml", "seed": 3}))
    return rows


THETAS = [(float(a), float(b)) for a in (2.0, 5.0, 8.0) for b in (2.0, 5.0, 8.0)]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """``hsmc run`` on a short hybrid scenario (whose name is hostile HTML), plus its config."""
    tmp = tmp_path_factory.mktemp("run")
    text = (CONFIG_DIR / "fig2_alg2.toml").read_text()
    text = set_toml(text, "", "name", json.dumps(HOSTILE))
    text = set_toml(text, "simulation", "duration", str(DURATION))
    text = set_toml(text, "metrics", "windows", "{ first_2s = [0.0, 2.0], after_2s = [2.0, 5.0] }")
    config = tmp / "scenario.toml"
    config.write_text(text)
    out = tmp / "run1"
    proc = run_cli(["run", config, "--out", out], timeout=300)
    assert proc.returncode == 0, proc.stderr
    shutil.copy(config, out / "config.toml")
    return out


@pytest.fixture(scope="module")
def reproduce_dir(tmp_path_factory):
    from hsmc.paper.experiments import reproduce
    out = tmp_path_factory.mktemp("reproduce") / "repro"
    reproduce(["fig1"], out)
    return out


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """A parquet sweep of the hybrid controller over a 3 x 3 grid of theta, one failed run."""
    out = tmp_path_factory.mktemp("sweep") / "hybrid"
    write_parquet_sweep(out, "fig2_alg2", THETAS, scenario_name="hybrid",
                        extra_rows=[{"run_id": "bad", "status": "error", "error": HOSTILE,
                                     "x.plant.theta.0": 9.0, "x.plant.theta.1": 9.0}])
    return out


@pytest.fixture(scope="module")
def baseline_dir(tmp_path_factory):
    """The same grid with adaptive SMC: the baseline of a ratio."""
    out = tmp_path_factory.mktemp("sweep") / "asmc"
    write_parquet_sweep(out, "fig2_asmc", THETAS, scenario_name="asmc")
    return out


@pytest.fixture(scope="module")
def jsonl_dir(tmp_path_factory):
    """An older sweep folder: sweep.jsonl records without drawn values, summary.json with
    config / vary / seed (the draws are recomputed from them)."""
    from hsmc.study.sweep import monte_carlo, parse_variation

    tmp = tmp_path_factory.mktemp("jsonl")
    config = tmp / "base.toml"
    text = (CONFIG_DIR / "fig2_alg2.toml").read_text()
    text = set_toml(text, "simulation", "duration", str(DURATION))
    text = set_toml(text, "metrics", "windows", "{ first_2s = [0.0, 2.0], after_2s = [2.0, 5.0] }")
    config.write_text(text)
    vary = ["plant.theta=uniform:2:9"]
    scenarios = monte_carlo(hsmc.Scenario.from_toml(config), [parse_variation(v) for v in vary], 10, 7)
    out = tmp / "old"
    out.mkdir()
    lines = []
    for i, sc in enumerate(scenarios):
        tr = sc.run(raise_on_divergence=False)
        m = sc.metrics(tr)
        lines.append(json.dumps({"index": i, "key": f"k{i}", "path": tr.path, "metrics": m}))
    lines.reverse()  # records come in completion order, not run order
    (out / "sweep.jsonl").write_text("\n".join(lines) + "\n" + '{"index": 99, "key": "torn", "metr')
    (out / "summary.json").write_text(json.dumps({"runs": 10, "config": str(config), "vary": vary, "seed": 7}))
    draws = [sc.to_dict()["plant"]["theta"] for sc in scenarios]
    return out, draws


def report_of(folder: Path, tmp_path: Path) -> tuple[Path, str]:
    out = write_report(folder, tmp_path / f"{folder.name}.html")
    return out, out.read_text(encoding="utf-8")


def pngs_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*.png"))


def tables(text: str) -> list[str]:
    return re.findall(r'<table data-table="([^"]*)"', text)


def assert_self_contained(text: str):
    assert text.startswith("<!DOCTYPE html>")
    assert not re.search(r"https?://", text), "an http(s) link: the page must open offline"
    assert "<script" not in text.lower()
    assert "<link" not in text.lower()
    for src in re.findall(r'\ssrc="([^"]*)"', text):
        assert src.startswith("data:image/png;base64,"), src[:60]
    for b64 in IMG.findall(text):
        assert base64.b64decode(b64).startswith(PNG_SIGNATURE)
    # every hostile string is escaped: no tag from the folder's text gets through
    assert "<script>" not in text and "<b>bold</b>" not in text


# ----------------------------------------------------------------------------- kinds

def test_detect_kind(run_dir, reproduce_dir, sweep_dir, jsonl_dir, tmp_path):
    assert detect_kind(run_dir) == "run"
    assert detect_kind(reproduce_dir) == "reproduce"
    assert detect_kind(sweep_dir) == "sweep"
    assert detect_kind(jsonl_dir[0]) == "sweep"
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a run, reproduce or sweep folder"):
        detect_kind(tmp_path / "empty")
    with pytest.raises(ValueError, match="no such folder"):
        detect_kind(tmp_path / "missing")


# ----------------------------------------------------------------------------- the reports

def test_run_report(run_dir, tmp_path):
    out, text = report_of(run_dir, tmp_path)
    assert_self_contained(text)
    assert len(IMG.findall(text)) == len(pngs_in(run_dir)) == 1  # trajectory.png
    assert {"metrics", "per_joint", "theta_hat", "windows", "switch_log", "files"} <= set(tables(text))
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert f"{metrics['rms_error']:.4g}" in text
    for window in WINDOWS:
        assert window in text
    assert 'data-config="config.toml"' in text and "[controller.supervisor]" in text
    assert "run &lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in text
    assert "<title>Run: run &lt;script&gt;" in text


def test_reproduce_report(reproduce_dir, tmp_path):
    out, text = report_of(reproduce_dir, tmp_path)
    assert_self_contained(text)
    assert len(IMG.findall(text)) == len(pngs_in(reproduce_dir)) == 2  # fig1.png, fig1_zoom.png
    claims = json.loads((reproduce_dir / "claims.json").read_text())
    assert {"claims", "metrics:fig1", "windows:fig1"} <= set(tables(text))
    for c in claims:
        assert html.escape(c["tested_claim"]) in text and html.escape(c["paper_claim"]) in text
        if c["margin"] is not None:  # the margin as a factor (> 1: holds)
            assert f"×{c['margin']:.3g}" in text
    held = sum(c["holds"] for c in claims)
    assert f"<b>{held} of {len(claims)}</b><span>tested claims hold" in text
    assert text.count('<td class="yes">✓ yes</td>') + text.count('<td class="no">✗ NO</td>') == len(claims)
    for run in ("alg1", "alg2"):
        assert f"config of fig1/{run}" in text
    metrics = json.loads((reproduce_dir / "metrics.json").read_text())
    for run in metrics.get("fig1_variants", {}):  # the baselines behind the claims
        assert f"{run} (variant)" in text
    if (reproduce_dir / "transient.json").is_file():
        assert "file:transient.json" in tables(text)


def test_sweep_report(sweep_dir, tmp_path):
    out, text = report_of(sweep_dir, tmp_path)
    assert_self_contained(text)
    # the default plots: the heat map over theta0 x theta1 and a curve against each
    assert len(IMG.findall(text)) == 3 + len(pngs_in(sweep_dir))
    assert {"summary", "drawn", "failed", "definition", "files"} <= set(tables(text))
    assert "windows.after_2s.rms_error" in text  # window metrics are in the summary table
    assert "Sweep: hybrid (10 runs)" in text
    assert HOSTILE not in text and "&lt;script&gt;" in text  # the failed run's error, escaped


def test_sweep_report_embeds_the_folder_pngs(sweep_dir, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(sweep_dir, folder)
    assert cli_plot(folder, "plant.theta.0", None, "rms_error", None) == 0
    assert cli_report(folder, None) == 0
    text = (folder / "report.html").read_text()
    assert len(IMG.findall(text)) == 3 + 1
    assert 'data-source="plot_rms_error_plant.theta.0.png"' in text


def test_old_jsonl_sweep_report(jsonl_dir, tmp_path):
    folder, _ = jsonl_dir
    out, text = report_of(folder, tmp_path)
    assert_self_contained(text)
    assert len(IMG.findall(text)) == 3
    assert "1 unreadable line of sweep.jsonl skipped" in text


def test_report_is_written_atomically_and_in_place(run_dir, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(run_dir, folder)
    path = write_report(folder)
    assert path == folder / "report.html"
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []  # no temporary file left
    before = path.read_bytes()
    (folder / "metrics.json").write_text("{torn")
    with pytest.raises(ValueError, match="metrics.json"):
        write_report(folder)
    assert path.read_bytes() == before  # a failed report leaves the old one as it was


# ----------------------------------------------------------------------------- sweep plots

def test_plot_curve_and_heat_map(sweep_dir):
    fig = plot_sweep(sweep_dir, "plant.theta.0")
    assert len(fig.axes) == 1
    assert fig.hsmc_data["x"].size == len(THETAS)  # the failed run is not a point
    fig = plot_sweep(sweep_dir, "x.plant.theta.0", "plant.theta.1", metric="windows.after_2s.rms_error")
    assert len(fig.axes) == 2  # the map and its colour bar
    assert fig.hsmc_grid.shape == (3, 3) and np.isfinite(fig.hsmc_grid).all()  # a grid: one cell per value
    data = load_sweep(sweep_dir)
    ok = data.ok()
    expect = data.columns["m.windows.after_2s.rms_error"][ok]
    assert sorted(fig.hsmc_grid.ravel()) == pytest.approx(sorted(expect))


def test_plot_bins_random_draws(jsonl_dir):
    folder, draws = jsonl_dir
    data = load_sweep(folder)
    assert len(data) == 10
    got = np.column_stack([data.columns["x.plant.theta.0"], data.columns["x.plant.theta.1"]])
    assert got == pytest.approx(np.array(draws))  # recomputed from summary.json's seed and --vary
    fig = plot_sweep(folder, "plant.theta.0", "plant.theta.1")
    assert fig.hsmc_grid.shape == (2, 2)  # 10 random draws: binned, sqrt(10 / 3) ~ 2 bins per axis


def test_plot_ratios(sweep_dir, baseline_dir):
    fig = plot_sweep(sweep_dir, "plant.theta.0", ratio_to="rms_error")
    assert fig.hsmc_data["value"] == pytest.approx(1.0)
    fig = plot_sweep(sweep_dir, "plant.theta.0", "plant.theta.1", metric="windows.after_2s.rms_error",
                     ratio_to=str(baseline_dir))
    h, a = load_sweep(sweep_dir), load_sweep(baseline_dir)
    key = "m.windows.after_2s.rms_error"
    ratios = h.columns[key][: len(THETAS)] / a.columns[key]  # the same grid, in the same order
    assert sorted(fig.hsmc_grid.ravel()) == pytest.approx(sorted(ratios))
    assert "ratio to asmc" in fig.hsmc_data["label"]


@pytest.mark.parametrize("kwargs, fragments", [
    (dict(x="plant.mass"), ["x: no drawn value 'plant.mass'", "drawn values: plant.theta.0, plant.theta.1"]),
    (dict(x="plant.theta"), ["'plant.theta' is a vector", "plant.theta.0, plant.theta.1"]),
    (dict(x="plant.theta.0", y="plant.theta.0"), ["same key as x"]),
    (dict(x="plant.theta.0", metric="rmse"), ["metric: no metric 'rmse'", "rms_error", "windows.after_2s.iae"]),
    (dict(x="plant.theta.0", ratio_to="nope"), ["ratio_to: no metric 'nope'", "baseline sweep folder"]),
])
def test_plot_errors_name_the_key_and_list_the_keys(sweep_dir, kwargs, fragments):
    with pytest.raises(ValueError) as info:
        plot_sweep(sweep_dir, **kwargs)
    for f in fragments:
        assert f in str(info.value)


def test_plot_ratio_to_an_unrelated_sweep(sweep_dir, jsonl_dir):
    with pytest.raises(ValueError, match="no run of .* has the drawn values"):
        plot_sweep(sweep_dir, "plant.theta.0", ratio_to=str(jsonl_dir[0]))


def test_every_run_failed_and_list_columns(sweep_dir, tmp_path, capsys):
    """A sweep where nothing finished still gets a report (saying so); cli_plot refuses it.
    Vector values stored as Parquet list columns are read as their entries."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = pq.read_table(sweep_dir / "results.parquet").to_pylist()
    for r in rows:
        r["status"], r["error"] = "diverged", "state bound exceeded at t = 1 s"
        r["x.plant.theta"] = [r.pop("x.plant.theta.0"), r.pop("x.plant.theta.1")]
    folder = tmp_path / "failed"
    folder.mkdir()
    pq.write_table(pa.Table.from_pylist(rows), folder / "results.parquet")
    data = load_sweep(folder)
    assert data.x_keys == ["x.plant.theta.0", "x.plant.theta.1"]
    out, text = report_of(folder, tmp_path)
    assert_self_contained(text)
    assert "every run diverged or failed" in text and "failed" in tables(text)
    assert cli_plot(folder, "plant.theta.0", None, "rms_error", None) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "10 of 10 runs diverged or failed" in err


# ----------------------------------------------------------------------------- the CLI bodies

def test_cli_plot_and_report_exit_codes(sweep_dir, run_dir, tmp_path, capsys):
    out = tmp_path / "map.svg"
    assert cli_plot(sweep_dir, "plant.theta.0", "plant.theta.1", "iae", out) == 0
    assert out.read_text().lstrip().startswith("<?xml")
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    cases = [lambda: cli_plot(sweep_dir, "bogus", None, "rms_error", None),
             lambda: cli_plot(tmp_path / "missing", "a", None, "rms_error", None),
             lambda: cli_plot(run_dir, "a", None, "rms_error", None),
             lambda: cli_plot(sweep_dir, "plant.theta.0", None, "rms_error", tmp_path / "no" / "x.png"),
             lambda: cli_report(tmp_path / "missing", None),
             lambda: cli_report(tmp_path, None),
             lambda: cli_report(run_dir, tmp_path / "no" / "r.html")]
    for case in cases:
        assert case() == 2
        captured = capsys.readouterr()
        assert captured.out == ""
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
        assert "Traceback" not in captured.err
    assert cli_report(run_dir, tmp_path / "r.html") == 0
    assert (tmp_path / "r.html").is_file()


# ----------------------------------------------------------------------------- a real browser

CHROMIUM = "/usr/bin/chromium"
INSTALL_TIMEOUT = 1200  # s: apt-get update + install of chromium and its libraries


@pytest.fixture(scope="module")
def chromium():
    """Debian's chromium; installed with apt-get when missing (skipped only if that fails)."""
    path = shutil.which("chromium") or (CHROMIUM if os.path.exists(CHROMIUM) else None)
    if path:
        return path
    if shutil.which("apt-get") is None:
        pytest.skip("chromium is not installed and there is no apt-get to install it")
    if os.geteuid() != 0:
        pytest.skip("chromium is not installed and installing it needs root (apt-get install -y chromium)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "--no-install-recommends", "chromium"]):
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=INSTALL_TIMEOUT, env=env)
        except subprocess.TimeoutExpired:
            pytest.skip(f"installing chromium: {' '.join(cmd)} took more than {INSTALL_TIMEOUT} s")
        if proc.returncode != 0:
            tail = " | ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])
            pytest.skip(f"installing chromium failed ({' '.join(cmd)}: exit {proc.returncode}: {tail})")
    path = shutil.which("chromium") or (CHROMIUM if os.path.exists(CHROMIUM) else None)
    if not path:
        pytest.skip("apt-get install chromium succeeded but no chromium executable was found")
    return path


def browse(chromium: str, page: Path, tmp: Path, *mode: str) -> subprocess.CompletedProcess:
    args = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", f"--user-data-dir={tmp / 'profile'}", "--enable-logging=stderr", "--v=0",
            "--window-size=1200,2000", *mode, page.resolve().as_uri()]
    return subprocess.run(args, capture_output=True, text=True, timeout=180, cwd=tmp)


CONSOLE_ERROR = re.compile(r"CONSOLE.*|Uncaught|Refused to|Failed to load resource|net::ERR_", re.I)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["run", "reproduce", "sweep"])
def test_report_in_a_headless_browser(kind, chromium, run_dir, reproduce_dir, sweep_dir, tmp_path):
    folder = {"run": run_dir, "reproduce": reproduce_dir, "sweep": sweep_dir}[kind]
    page, text = report_of(folder, tmp_path)
    shot = tmp_path / "shot.png"
    t0 = time.perf_counter()
    proc = browse(chromium, page, tmp_path, f"--screenshot={shot}")
    took = time.perf_counter() - t0
    assert shot.is_file() and shot.stat().st_size > 0, f"no screenshot ({took:.1f} s): {proc.stderr[-2000:]}"
    console = [ln for ln in proc.stderr.splitlines() if CONSOLE_ERROR.search(ln)]
    assert not console, "console errors:\n" + "\n".join(console)

    from PIL import Image
    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert pixels.shape[:2] == (2000, 1200)
    assert pixels.std() > 10, "the screenshot is blank"
    not_white = (pixels.min(axis=2) < 235).mean()
    assert not_white > 0.02, f"the screenshot is nearly blank ({not_white:.1%} of pixels drawn)"
    assert len(np.unique(pixels.reshape(-1, 3)[::7], axis=0)) > 50  # figures, not only text

    proc = browse(chromium, page, tmp_path, "--dump-dom")
    dom = proc.stdout
    console = [ln for ln in proc.stderr.splitlines() if CONSOLE_ERROR.search(ln)]
    assert not console, "console errors:\n" + "\n".join(console)
    assert len(IMG.findall(dom)) == len(IMG.findall(text)) > 0
    assert tables(dom) == tables(text) and len(tables(dom)) >= 3
    assert "<tbody>" in dom and dom.count("<tr>") >= text.count("<tr>")


def test_the_console_check_sees_errors(chromium, tmp_path):
    """The console check can fail: a page with a script error and a blocked resource logs it."""
    page = tmp_path / "broken.html"
    page.write_text("<!DOCTYPE html><html><head><meta http-equiv=\"Content-Security-Policy\" "
                    "content=\"default-src 'none'\"></head><body><p>x</p>"
                    "<script>undefined_function()</script></body></html>")
    proc = browse(chromium, page, tmp_path, "--dump-dom")
    assert any(CONSOLE_ERROR.search(ln) for ln in proc.stderr.splitlines()), proc.stderr[-2000:]
