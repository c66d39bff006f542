"""The command-line interface: its entry point run in this process (tests/helpers.run_cli, the
same code as the console script without a new interpreter's ~2 s), and as the installed
console script / ``python -m hsmc.cli`` where the process matters (a run, a validate, Ctrl-C).

* ``hsmc run CONFIG --out DIR`` writes trajectory.csv, metrics.json and trajectory.png;
  the CSV has the documented columns, one row per control step, and the metrics agree
  with the CSV (RMS error, IAE, V = S^T M(q) S / 2 with M of eq. (4), ...);
* a bad config exits with code 2 and ONE line on stderr naming the field, no traceback,
  and leaves no output folder behind;
* ``hsmc validate`` accepts every bundled config; ``--path fast`` runs the compiled path;
* a diverging run exits with code 1 and writes its (shorter) outputs marked diverged.

The same validation through the Python API is in tests/test_config.py; here only a
representative subset of bad configs goes through the CLI.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hsmc

from helpers import run_cli, set_toml

CONFIG_DIR = Path(hsmc.__file__).parent / "configs"
BUNDLED = sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))
ASMC_TEXT = (CONFIG_DIR / "asmc_theta8.toml").read_text()

# the console script next to the interpreter (the venv's bin/); `python -m hsmc.cli` is
# the same entry point; cli(..., cmd=CLI or MODULE_CLI) runs them, cli(...) runs it in this process
SCRIPT = Path(sys.executable).parent / "hsmc"
CLI = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "hsmc.cli"]
MODULE_CLI = [sys.executable, "-m", "hsmc.cli"]

COLUMNS = ("t,q1,q2,dq1,dq2,q_des1,q_des2,dq_des1,dq_des2,ddq_des1,ddq_des2,e1,e2,s1,s2,tau1,tau2,"
           "theta_hat1,theta_hat2,theta1,theta2,candidate,V").split(",")
METRIC_KEYS = {"rms_error", "peak_error", "iae", "control_effort", "chattering", "peak_torque", "switches", "windows"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RTOL = 1e-8  # the CSV keeps 10 significant digits


def cli(*args, cmd=None, cwd=None) -> subprocess.CompletedProcess:
    """``hsmc ARGS``: in this process, or with ``cmd`` (CLI, MODULE_CLI) as a new process."""
    # a narrow terminal: a long message must still be one line (no wrapping)
    env = dict(os.environ, COLUMNS="80", NO_COLOR="1")
    if cmd is None:
        return run_cli(args, cwd=cwd, env=env, timeout=300)
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=300, cwd=cwd,
                          env=env)


def edit(*changes):
    """A function text -> text applying (section, key, value) changes with set_toml."""
    def apply(text):
        for section, key, value in changes:
            new = set_toml(text, section, key, value)
            assert new != text, (section, key, value)
            text = new
        return text
    return apply


def read_csv(path: Path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, {name: data[:, j] for j, name in enumerate(header)}


def mass_matrix_energy(q2, s1, s2, th1, th2):
    """V = 0.5 S^T M(q) S with M of eq. (4)."""
    m11 = th1 + 2 * th2 + 2 * th2 * np.cos(q2)
    m12 = th2 * (1 + np.cos(q2))
    m22 = th2
    return 0.5 * (m11 * s1 * s1 + 2 * m12 * s1 * s2 + m22 * s2 * s2)


def assert_one_line_error(proc, *fragments):
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"stderr is not one line:\n{proc.stderr}"
    assert "Traceback" not in proc.stderr
    for frag in fragments:
        assert frag in lines[0], f"{frag!r} not in {lines[0]!r}"
    return lines[0]


# ----------------------------------------------------------------------------- bad configs: exit 2

def _append(extra):
    return lambda text: text + extra


BAD_CLI = [
    ("wrong-type", edit(("controller", "phi", '"abc"')), "controller.phi"),
    ("unknown-key", edit(("controller", "foo", "1.0")), "controller.foo"),
    ("vector-length", edit(("plant", "theta", "[8.0]")), "plant.theta"),
    ("dt-zero", edit(("simulation", "dt", "0.0")), "simulation.dt"),
    ("omega-lower-above-upper", edit(("controller", "lower", "[11.0, -10.0]")), "controller.lower"),
    ("control-period-not-whole", edit(("simulation", "control_period", "0.0015")), "simulation.control_period"),
    ("non-pd-plant", edit(("plant", "theta", "[0.0, 8.0]")), "plant.theta"),
    ("event-after-end", _append("\n[[events]]\ntime = 50.0\ntheta = [4.0, 4.0]\n"), "events[0].time"),
    ("toml-syntax", lambda text: text.replace("[controller]", "[controller", 1), "not valid TOML"),
    ("missing-file", None, "no such config file"),
]


@pytest.mark.parametrize("make, fragment", [c[1:] for c in BAD_CLI], ids=[c[0] for c in BAD_CLI])
def test_run_rejects_bad_config(tmp_path, make, fragment):
    config = tmp_path / "bad.toml"
    if make is not None:
        text = make(ASMC_TEXT)
        assert text != ASMC_TEXT
        config.write_text(text)
    out = tmp_path / "out"
    proc = cli("run", config, "--out", out)
    assert proc.returncode == 2, proc.stderr
    line = assert_one_line_error(proc, fragment, "error:")
    if make is not None:
        assert str(config) in line  # the message names the file too
    assert proc.stdout.strip() == ""  # nothing ran
    assert not out.exists()


def test_validate_rejects_bad_config_via_python_m(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text(edit(("controller", "phi", "0.0"))(ASMC_TEXT))
    proc = cli("validate", config, cmd=MODULE_CLI)
    assert proc.returncode == 2
    assert_one_line_error(proc, "controller.phi", "> 0")
    assert "valid (" not in proc.stdout


def test_run_rejects_infinite_duration(tmp_path):
    config = tmp_path / "inf.toml"
    config.write_text(edit(("simulation", "duration", "inf"))(ASMC_TEXT))
    out = tmp_path / "out"
    proc = cli("run", config, "--out", out)
    assert not out.exists()
    assert proc.returncode == 2
    assert_one_line_error(proc, "simulation.duration")


# ----------------------------------------------------------------------------- validate

@pytest.mark.parametrize("name", BUNDLED)
def test_validate_accepts_bundled_config(name):
    cfg = hsmc.load_config(CONFIG_DIR / f"{name}.toml")
    # one through the console script: `hsmc validate` in a new process (its URDF loaded there)
    proc = cli("validate", CONFIG_DIR / f"{name}.toml", cmd=CLI if name == "xarm7_payload" else None)
    assert proc.returncode == 0, proc.stderr
    # no warning, but the coupling the third arm's config is shipped to show (docs/robots.md)
    expected = 2 if name == "xarm7_payload" else 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == expected and all("strongly coupled" in ln for ln in lines), proc.stderr
    said = " ".join(proc.stdout.split())  # rich wraps stdout at the terminal width
    assert f"valid ({cfg.controller.kind} controller, {cfg.simulation.duration:g} s)" in said


# ----------------------------------------------------------------------------- a good run

GOOD_DURATION, PERIOD = 5.0, 0.001
GOOD_WINDOWS = {"first_1s": (0.0, 1.0), "after_2s": (2.0, 5.0)}


@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("good")
    text = edit(("simulation", "duration", str(GOOD_DURATION)),
                ("metrics", "windows", "{ first_1s = [0.0, 1.0], after_2s = [2.0, 5.0] }"))(ASMC_TEXT)
    config = tmp / "asmc_short.toml"
    config.write_text(text)
    out = tmp / "results" / "run1"  # created with its parents
    proc = cli("run", config, "--out", out, cmd=CLI)  # `hsmc run` through the console script, a new process
    return proc, out


def test_run_writes_its_outputs(good_run):
    proc, out = good_run
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.strip() == ""
    assert sorted(p.name for p in out.iterdir()) == ["config.toml", "metrics.json", "provenance.json", "trajectory.csv",
                                                     "trajectory.png"]
    png = (out / "trajectory.png").read_bytes()
    assert png.startswith(PNG_SIGNATURE) and len(png) > 10_000
    assert "trajectory.csv" in proc.stdout and "asmc_theta8" in proc.stdout


def test_run_csv_header_rows_and_signals(good_run):
    _, out = good_run
    header, c = read_csv(out / "trajectory.csv")
    assert header == COLUMNS
    n_rows = round(GOOD_DURATION / PERIOD)
    assert c["t"].size == n_rows == 5000
    np.testing.assert_allclose(c["t"], np.arange(n_rows) * PERIOD, rtol=1e-9, atol=1e-12)
    # initial state of the config: q(0) = (2, 2), dq(0) = 0, theta_hat(0) = 0, plant (8, 8)
    np.testing.assert_array_equal([c["q1"][0], c["q2"][0], c["dq1"][0], c["dq2"][0]], [2.0, 2.0, 0.0, 0.0])
    np.testing.assert_array_equal([c["theta_hat1"][0], c["theta_hat2"][0]], [0.0, 0.0])
    assert np.all(c["theta1"] == 8.0) and np.all(c["theta2"] == 8.0)
    assert np.all(c["candidate"] == 0)  # adaptive SMC: no candidates
    assert np.ptp(c["theta_hat1"]) > 0.1  # the estimate adapts
    # e = q - q_des, S = de + lambda e (lambda = 2)
    for j in (1, 2):
        e = c[f"q{j}"] - c[f"q_des{j}"]
        np.testing.assert_allclose(c[f"e{j}"], e, rtol=0, atol=1e-8)
        s = (c[f"dq{j}"] - c[f"dq_des{j}"]) + 2.0 * c[f"e{j}"]
        np.testing.assert_allclose(c[f"s{j}"], s, rtol=0, atol=1e-7)
    # the tracking error shrinks: last second much better than the initial 2 rad
    assert np.max(np.abs(c["e1"][-1000:])) < 0.5


def test_run_csv_V_is_the_energy_of_eq3(good_run):
    _, out = good_run
    _, c = read_csv(out / "trajectory.csv")
    v = mass_matrix_energy(c["q2"], c["s1"], c["s2"], c["theta1"], c["theta2"])
    np.testing.assert_allclose(c["V"], v, rtol=1e-7, atol=1e-12)
    # at t = 0: S = de + 2e = (4, 4) with dq_des(0) = 0, q2 = 2
    assert c["V"][0] == pytest.approx(mass_matrix_energy(2.0, 4.0, 4.0, 8.0, 8.0), rel=RTOL)


def test_run_metrics_agree_with_the_csv(good_run):
    _, out = good_run
    m = json.loads((out / "metrics.json").read_text())
    _, c = read_csv(out / "trajectory.csv")
    assert METRIC_KEYS <= set(m)
    assert isinstance(m["windows"], dict) and set(m["windows"]) == set(GOOD_WINDOWS)
    assert m["diverged"] is False and m["status"] == "ok"
    assert m["path"] == "fast"  # "auto" picks the compiled path for built-in components
    assert m["duration"] == pytest.approx(GOOD_DURATION)
    assert m["scenario"] == "asmc_theta8"
    e = np.column_stack([c["e1"], c["e2"]])
    tau = np.column_stack([c["tau1"], c["tau2"]])
    assert m["rms_error"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=RTOL)
    assert m["iae"] == pytest.approx(np.sum(np.abs(e)) * PERIOD, rel=RTOL)
    after = c["t"] >= 2.0 - 1e-12  # transient = 2 s
    assert m["peak_error"] == pytest.approx(np.max(np.abs(e[after])), rel=RTOL)
    assert m["peak_torque"] == pytest.approx(np.max(np.abs(tau)), rel=RTOL)
    assert m["control_effort"] == pytest.approx(np.mean(np.sum(tau ** 2, axis=1)), rel=1e-7)
    assert m["chattering"] == pytest.approx(np.sum(np.abs(np.diff(tau, axis=0))) / GOOD_DURATION, rel=1e-6)
    assert m["switches"] == 0
    for name, (a, b) in GOOD_WINDOWS.items():
        w = m["windows"][name]
        assert (w["start"], w["stop"]) == (a, b)
        sel = (c["t"] >= a - 1e-12) & (c["t"] < b - 1e-12)
        assert w["rms_error"] == pytest.approx(np.sqrt(np.mean(e[sel] ** 2)), rel=RTOL)
    # the error decays: the late window is far better than the first second
    assert m["windows"]["after_2s"]["rms_error"] < 0.2 * m["windows"]["first_1s"]["rms_error"]


# ----------------------------------------------------------------------------- --path fast

def test_run_path_fast_on_a_hybrid_scenario(tmp_path):
    text = (CONFIG_DIR / "fig1_alg2.toml").read_text()
    text = edit(("simulation", "duration", "3.0"), ("metrics", "windows", "{ late = [1.0, 3.0] }"))(text)
    config = tmp_path / "hybrid_short.toml"
    config.write_text(text)
    out = tmp_path / "out"
    proc = cli("run", config, "--out", out, "--path", "fast")
    assert proc.returncode == 0, proc.stderr
    assert "fast path" in proc.stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["path"] == "fast" and m["status"] == "ok"
    header, c = read_csv(out / "trajectory.csv")
    assert header == COLUMNS and c["t"].size == 3000
    cand = c["candidate"]
    assert np.all(cand == np.round(cand)) and cand.min() >= 0 and cand.max() <= 41
    assert m["switches"] == np.count_nonzero(np.diff(cand))
    assert m["final_candidate"] == int(cand[-1])
    assert len(m["switch_log"]) == m["resets"] >= m["switches"]
    e = np.column_stack([c["e1"], c["e2"]])
    assert m["rms_error"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=RTOL)
    v = mass_matrix_energy(c["q2"], c["s1"], c["s2"], c["theta1"], c["theta2"])
    np.testing.assert_allclose(c["V"], v, rtol=1e-7, atol=1e-12)
    assert (out / "trajectory.png").read_bytes().startswith(PNG_SIGNATURE)


# ----------------------------------------------------------------------------- a diverging run: exit 1

DIV_DURATION = 2.0


@pytest.fixture(scope="module")
def diverged_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("diverge")
    text = edit(("controller", "boundary", '"sign"'), ("controller", "k", "1e6"), ("controller", "phi", "1e-6"),
                ("simulation", "state_bound", "50.0"), ("simulation", "duration", str(DIV_DURATION)),
                ("metrics", "windows", "{ first_1s = [0.0, 1.0] }"))((CONFIG_DIR / "fig2_smc.toml").read_text())
    config = tmp / "diverge.toml"
    config.write_text(text)
    out = tmp / "out"
    return cli("run", config, "--out", out), out


def test_diverging_run_exits_1_and_writes_marked_outputs(diverged_run):
    proc, out = diverged_run
    assert proc.returncode == 1, proc.stderr
    line = assert_one_line_error(proc, "diverged")
    for name in ("trajectory.csv", "metrics.json", "trajectory.png"):
        assert (out / name).is_file()
    m = json.loads((out / "metrics.json").read_text())
    assert m["diverged"] is True and m["status"] == "diverged"
    header, c = read_csv(out / "trajectory.csv")
    assert header == COLUMNS
    rows = c["t"].size
    assert 1 <= rows < round(DIV_DURATION / PERIOD)
    assert m["duration"] == pytest.approx(rows * PERIOD)
    # the message names the time: the end of the last logged control period
    match = re.search(r"diverged at t = ([0-9.eE+-]+) s", m["message"])
    assert match, m["message"]
    assert float(match.group(1)) == pytest.approx(c["t"][-1] + PERIOD, rel=1e-5)
    assert f"t = {match.group(1)} s" in line  # stderr carries the same message
    # the logged samples are the ones before the state left the bound
    assert np.max(np.abs(np.column_stack([c["q1"], c["q2"], c["dq1"], c["dq2"]]))) <= 50.0
    e = np.column_stack([c["e1"], c["e2"]])
    assert m["rms_error"] == pytest.approx(np.sqrt(np.mean(e ** 2)), rel=RTOL)


def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name}")


def test_metrics_json_is_standard_json(diverged_run):
    _, out = diverged_run
    json.loads((out / "metrics.json").read_text(), parse_constant=_reject_constant)


def test_run_rejects_an_out_folder_under_a_file(tmp_path):
    """--out that cannot be a folder fails at once with exit 2 and creates nothing."""
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    proc = cli("run", CONFIG_DIR / "asmc_theta8.toml", "--out", blocker / "out")
    assert proc.returncode == 2
    assert_one_line_error(proc, "--out")
    assert blocker.read_text() == "x"


def test_ctrl_c_in_any_command_is_one_line_and_exit_130(tmp_path):
    """typer turns a Ctrl-C inside a command into a silent exit 130; hsmc says so in one
    line (commands with their own message, run and sweep, say only theirs)."""
    import signal
    import time
    proc = subprocess.Popen([sys.executable, "-m", "hsmc.cli", "reproduce", "all", "--out", str(tmp_path / "r")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / "r").exists() and time.monotonic() < deadline:
        time.sleep(0.05)  # the command is under way
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130 and stderr.splitlines() == ["interrupted"], stderr


def test_ctrl_c_dropped_in_a_callback_is_still_one_line_and_exit_130(tmp_path):
    """A Ctrl-C whose KeyboardInterrupt a ctypes callback drops ("Exception ignored", as in
    llvmlite's during a numba compile), after which the library fails with another error
    (numba: "no compiled object yet"): still the one line and exit 130, no traceback."""
    (tmp_path / "dropped.py").write_text(
        "import ctypes, signal\n"
        "import hsmc.cli as c\n"
        "CB = ctypes.CFUNCTYPE(None)\n"
        "def command(**kw):\n"
        "    CB(lambda: signal.raise_signal(signal.SIGINT))()  # the interrupt is dropped here\n"
        "    raise RuntimeError('no compiled object yet')\n"
        "c.app = command\n"
        "c.main()\n")
    proc = subprocess.run([sys.executable, "-m", "dropped"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130 and proc.stderr.splitlines() == ["interrupted"], (proc.returncode, proc.stderr)
    (tmp_path / "other.py").write_text("import hsmc.cli as c\n"
                                       "def command(**kw):\n"
                                       "    raise RuntimeError('a real bug')\n"
                                       "c.app = command\n"
                                       "c.main()\n")
    proc = subprocess.run([sys.executable, "-m", "other"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "a real bug" in proc.stderr  # without a Ctrl-C: the error, as before


def test_an_interrupt_left_by_an_exec_is_forgotten_before_exit_130():
    """CPython marks a KeyboardInterrupt that leaves an ``exec`` of a string as unhandled
    (numba compiles through them), caught or not, and may then end the process by SIGINT
    (return code -2) instead of main()'s exit 130; main() clears the mark first."""
    import ctypes
    from hsmc import cli as cli_mod
    try:
        mark = ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt")
    except ValueError:
        pytest.skip("this Python does not export the mark")
    try:
        exec("raise KeyboardInterrupt")
    except KeyboardInterrupt:
        pass
    assert mark.value == 1
    cli_mod._forget_unhandled_interrupt()
    assert mark.value == 0


# ----------------------------------------------------------------------------- the in-process runner

def test_in_process_runner_prints_what_the_console_script_prints(tmp_path):
    """run_cli is the console script without the new process: the same exit code, stdout and
    stderr; a message longer than COLUMNS=80 is one line both ways (the Consoles are built
    for the call, with its environment)."""
    bad = tmp_path / ("a_config_file_with_a_long_name_" * 3 + ".toml")
    bad.write_text(edit(("controller", "phi", "0.0"))(ASMC_TEXT))
    for args, code in ((["example", "no_such_scenario"], 2), (["validate", bad], 2), (["example", "--list"], 0),
                       (["--help"], 0), ([], 0), (["run", bad, "--out", tmp_path / "o"], 2)):
        here, there = cli(*args), cli(*args, cmd=CLI)
        assert (here.returncode, here.stdout, here.stderr) == (there.returncode, there.stdout, there.stderr), args
        assert here.returncode == code, (args, here.stderr)
        if code == 2:
            line = assert_one_line_error(here, "error:")
            assert len(line) > 80, line
    assert "\x1b[" not in here.stdout  # NO_COLOR, not a terminal


def test_in_process_runner_puts_back_what_the_cli_changes(tmp_path, monkeypatch):
    """Signal handlers (sweep installs its own; main() un-ignores SIGINT), os.environ, the
    working directory, sys.argv/stdout/stderr, warnings, matplotlib's rcParams and the
    Consoles are as before each call, also after a crash (exit 1, its traceback on stderr);
    a warning or a write to fd 2 during the call is on its stderr, as in a new process."""
    import signal
    import warnings

    import matplotlib

    from hsmc import cli as cli_mod

    def state():
        sigs = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGPIPE)}
        return (sigs, dict(os.environ), os.getcwd(), list(sys.argv), sys.stdout, sys.stderr, list(warnings.filters),
                warnings.showwarning, dict(matplotlib.rcParams), cli_mod.out_console, cli_mod.err_console,
                list(cli_mod._INTERRUPT_SAID))

    old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a shell's background job starts
    try:
        before = state()
        res = run_cli(["sweep", CONFIG_DIR / "fig2_asmc.toml", "--vary", "plant.theta=uniform:4:6", "--runs", "2",
                       "--set", "simulation.duration=0.2", "--out", "s"], cwd=tmp_path,
                      env=dict(os.environ, HSMC_TEST_VAR="1"))
        assert res.returncode == 0, res.stderr
        assert (tmp_path / "s" / "summary.json").is_file() and "outputs:" in res.stdout
        assert state() == before
        real = cli_mod._bundled

        def noisy():
            warnings.warn("careful", RuntimeWarning)
            os.write(2, b"written to fd 2\n")
            return real()
        monkeypatch.setattr(cli_mod, "_bundled", noisy)
        res = run_cli(["example", "--list"])
        assert res.returncode == 0 and "RuntimeWarning: careful" in res.stderr and "written to fd 2" in res.stderr
        assert state() == before

        def crash():
            raise RuntimeError("boom")
        monkeypatch.setattr(cli_mod, "_bundled", crash)
        res = run_cli(["example", "--list"], cwd=tmp_path)
        assert res.returncode == 1 and "Traceback (most recent call last)" in res.stderr
        assert res.stderr.strip().endswith("RuntimeError: boom")
        assert state() == before
    finally:
        signal.signal(signal.SIGINT, old_int)
