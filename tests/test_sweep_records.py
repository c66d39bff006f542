"""Sweep records are never lost or mixed: strict JSON lines, torn tails repaired,
SIGINT/SIGTERM stop cleanly (exit 130) and resume to the same records, bad outputs and
bad numbers are one-line errors (exit 2), a sweep where every run diverged exits 1."""

import fcntl
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from helpers import cli_args, run_cli

from hsmc.paper.experiments import config_path

CLI = [sys.executable, "-m", "hsmc.cli", "sweep"]  # a new process: the signal and concurrency tests


def short_config(tmp_path, duration=3.0, name="short.toml"):
    """Fig. 3 (with its two jumps, moved to 1/3 and 2/3 of the run), ``duration`` s."""
    text = config_path("fig3", "alg2").read_text()
    text = (text.replace("duration = 40.0", f"duration = {duration}")
            .replace("time = 12.0", f"time = {duration / 3}").replace("time = 30.0", f"time = {2 * duration / 3}"))
    lines = [ln if not ln.startswith("windows") else
             f"windows = {{ first = [0.0, {duration / 3}], last = [{2 * duration / 3}, {duration}] }}"
             for ln in text.splitlines()]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def sweep(cfg, out, *extra, runs=12, seed=5, process=False, **kw):
    """``hsmc sweep`` in this process (tests/helpers.run_cli), or with ``process`` a new one."""
    cmd = CLI + [str(cfg), "--out", str(out), "--vary", "plant.theta=uniform:0.5:10", "--runs", str(runs),
                 "--seed", str(seed), *extra]
    if not process:
        return run_cli(cli_args(cmd), timeout=120, **kw)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, **kw)


def records(out):
    """The records of OUT/sweep.jsonl by index (strict JSON: NaN/Infinity rejected)."""
    def strict(name):
        raise ValueError(name)
    recs = [json.loads(line, parse_constant=strict) for line in (out / "sweep.jsonl").read_text().splitlines()]
    by_index = {r["index"]: r for r in recs}
    assert len(by_index) == len(recs), "a run was recorded twice"
    return by_index


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted sweep of 12 runs: its config and records."""
    tmp = tmp_path_factory.mktemp("ref")
    cfg = short_config(tmp)
    res = sweep(cfg, tmp / "out")
    assert res.returncode == 0, res.stderr
    return cfg, records(tmp / "out"), (tmp / "out" / "sweep.jsonl").read_bytes()


def test_records_are_strict_json_with_ids_and_drawn_values(tmp_path):
    cfg = short_config(tmp_path, duration=1.5)  # shorter than the 2 s transient: peak_error is NaN
    res = sweep(cfg, tmp_path / "out", runs=3)
    assert res.returncode == 0, res.stderr
    recs = records(tmp_path / "out")
    assert sorted(recs) == [0, 1, 2]
    for r in recs.values():
        assert r["metrics"]["peak_error"] is None and r["status"] == "ok" and r["error"] is None
        assert len(r["id"]) == 16 and set(r["x"]) == {"plant.theta.0", "plant.theta.1"}
        assert "Infinity" not in json.dumps(r) and "NaN" not in json.dumps(r)
    assert len({r["id"] for r in recs.values()}) == 3


def _damaged(last, damage):
    return {"mid_line": last[: len(last) // 2], "newline_only": last[:-1], "not_utf8": b"\xff\xfe\xfa{\n",
            "not_json": b"this is not json\n", "field_missing": b'{"index": 3, "metrics": {}}\n',
            "nan": last.replace(b'"rms_error":', b'"rms_error":NaN,"x_":', 1)}[damage]


@pytest.mark.parametrize("damage", ["mid_line", "newline_only", "not_utf8", "not_json", "field_missing", "nan"])
def test_read_checkpoint_drops_a_damaged_tail(tmp_path, reference, damage):
    from hsmc.study.batch import read_checkpoint

    _, want, raw = reference
    lines = raw.splitlines(keepends=True)
    path = tmp_path / "sweep.jsonl"
    path.write_bytes(b"".join(lines[:-1]) + _damaged(lines[-1], damage))
    messages = []
    got = read_checkpoint(path, warn=messages.append)
    assert len(messages) == 1 and "recomputed" in messages[0] and "\n" not in messages[0]
    assert {i: next(iter(r.values())) for i, r in got.items()} == {i: want[i] for i in got}
    assert len(got) == len(want) - 1
    assert path.read_bytes() == b"".join(lines[:-1])  # repaired: later appends start on a fresh line


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["mid_line", "newline_only", "not_utf8"])
def test_a_damaged_tail_is_reported_dropped_and_recomputed(tmp_path, reference, damage):
    cfg, want, raw = reference
    out = tmp_path / "out"
    out.mkdir()
    first = sweep(cfg, out)  # same sweep, own folder
    assert first.returncode == 0
    lines = (out / "sweep.jsonl").read_bytes().splitlines(keepends=True)
    body = b"".join(lines[:-1])
    last = lines[-1]
    tail = _damaged(last, damage)
    (out / "sweep.jsonl").write_bytes(body + tail)
    again = sweep(cfg, out)
    assert again.returncode == 0, again.stderr
    warnings = [ln for ln in again.stderr.splitlines() if ln.strip()]
    assert len(warnings) == 1 and warnings[0].startswith("warning: ") and "recomputed" in warnings[0]
    assert records(out) == want
    # a clean folder again: the rerun after the repair reports nothing
    third = sweep(cfg, out)
    assert third.returncode == 0 and third.stderr.strip() == ""


RUNS = 600  # ~4 s of simulation on 2 cores: stopping must take far less


def _interrupt(tmp_path, sig, count):
    cfg = short_config(tmp_path, duration=20.0)
    out = tmp_path / "out"
    cmd = CLI + [str(cfg), "--out", str(out), "--vary", "plant.theta=uniform:0.5:10", "--runs", str(RUNS),
                 "--seed", "3", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONFAULTHANDLER": "1"})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        path = out / "sweep.jsonl"
        if path.exists() and path.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.005)
    sent = time.monotonic()
    for _ in range(count):
        proc.send_signal(sig)
        time.sleep(0.01)
    try:
        stdout, stderr = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:  # a hang: show where (PYTHONFAULTHANDLER dumps the threads on SIGABRT)
        proc.send_signal(signal.SIGABRT)
        stdout, stderr = proc.communicate(timeout=30)
        pytest.fail(f"the sweep did not stop:\n{stderr[-6000:]}")
    return cmd, proc.returncode, stderr, time.monotonic() - sent, out


@pytest.mark.slow
@pytest.mark.parametrize("sig, count", [(signal.SIGINT, 1), (signal.SIGINT, 3), (signal.SIGTERM, 1)])
def test_a_signal_stops_the_sweep_and_a_rerun_completes_it(tmp_path, sig, count):
    cmd, code, stderr, took, out = _interrupt(tmp_path, sig, count)
    assert code == 130, stderr
    assert "Traceback" not in stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    n = len(records(out))
    assert 3 <= n < RUNS // 2
    assert lines[0] == f"interrupted: {n} of {RUNS} done; rerun to resume"
    # about one run's time (~15 ms) plus writing the tables; generous for a loaded machine: the
    # evidence that it stopped early is n < RUNS / 2 above, not the wall clock
    assert took < 10.0, took
    # the tables of what finished are written, and say the sweep is incomplete
    partial = json.loads((out / "summary.json").read_text())
    assert (partial["complete"], partial["done"], partial["total"], partial["runs"]) == (False, n, RUNS, n)
    import pyarrow.parquet as pq
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == n and sorted(table.column("run_id").to_pylist()) == sorted(r["id"] for r in records(out).values())
    again = run_cli(cli_args(cmd), timeout=120)  # the rerun needs no new process
    assert again.returncode == 0, again.stderr
    resumed = records(out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed"] == n and summary["runs"] == RUNS and summary["complete"] is True
    assert pq.read_table(out / "results.parquet").num_rows == RUNS
    if (sig, count) != (signal.SIGINT, 1):
        return
    fresh = run_cli(cli_args(cmd[:6] + [str(tmp_path / "fresh")] + cmd[7:]), timeout=120)
    assert fresh.returncode == 0
    assert resumed == records(tmp_path / "fresh")


def test_python_api_stop_event(tmp_path):
    import threading

    from hsmc import Scenario, run_batch

    base = Scenario.from_toml(short_config(tmp_path))
    scs = [base.with_overrides({"plant.theta": [1.0 + i / 10, 2.0]}) for i in range(40)]
    stop = threading.Event()
    res = run_batch(scs, workers=2, checkpoint=tmp_path / "c.jsonl", stop=stop,
                    progress=lambda done, total: done >= 4 and stop.set())
    assert res.interrupted and 4 <= res.done < 40 and len(res) == 40
    assert res.metrics[-1] is None
    full = run_batch(scs, workers=2, checkpoint=tmp_path / "c.jsonl")
    assert not full.interrupted and full.resumed == res.done and full.done == 40


def test_ctrl_c_during_a_batch_raises_after_the_pool_not_in_the_main_threads_code(tmp_path):
    """Ctrl-C while the pool runs (Python's own SIGINT handler) does not raise
    KeyboardInterrupt at whatever line the main thread is on, where it can leave a lock held
    (``study.batch._ctrl_c_stops``): here the signal arrives inside the progress callback,
    which runs to its end; the runs under way end and are recorded, then run_batch raises
    KeyboardInterrupt; a rerun resumes them."""
    import threading

    from hsmc import Scenario, run_batch

    base = Scenario.from_toml(short_config(tmp_path))
    scs = [base.with_overrides({"plant.theta": [1.0 + i / 10, 2.0]}) for i in range(40)]
    calls, ended = [], []

    def progress(done, total):
        calls.append(done)
        if done == 4:
            signal.raise_signal(signal.SIGINT)  # handled before the next line with Python's handler
        for _ in range(1000):  # bytecode enough for a pending handler to run here
            pass
        ended.append(done)

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert threading.current_thread() is threading.main_thread()
        with pytest.raises(KeyboardInterrupt):
            run_batch(scs, workers=2, checkpoint=tmp_path / "c.jsonl", progress=progress)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back
    finally:
        signal.signal(signal.SIGINT, old)
    assert ended == calls and 4 <= len(calls) < 40
    lines = (tmp_path / "c.jsonl").read_text().splitlines()
    assert len(lines) == len(calls)
    full = run_batch(scs, workers=2, checkpoint=tmp_path / "c.jsonl")
    assert full.resumed == len(calls) and full.done == 40


def test_bad_numbers_are_one_line_errors_and_leave_nothing(tmp_path):
    cfg = short_config(tmp_path)
    for extra, field in ((["--workers", "-1"], "--workers"), (["--seed", "-1"], "--seed"),
                         (["--runs", str(10 ** 12)], "--runs"), (["--runs", "0"], "--runs")):
        out = tmp_path / f"out{field}{extra[1]}"
        cmd = CLI + [str(cfg), "--out", str(out), "--vary", "plant.theta=uniform:0.5:10", *extra]
        start = time.monotonic()
        res = run_cli(cli_args(cmd), timeout=60)
        assert res.returncode == 2, (extra, res.stderr)
        assert res.stderr.strip().count("\n") == 0 and field in res.stderr and "Traceback" not in res.stderr
        assert not out.exists()
        assert time.monotonic() - start < 20


def test_unwritable_out_is_exit_2_before_any_run(tmp_path):
    cfg = short_config(tmp_path, duration=20.0)
    for out in ("/proc/hsmc-sweep-test", "/proc/self/hsmc-sweep-test"):
        res = sweep(cfg, out, runs=1000)
        assert res.returncode == 2, res.stderr
        assert res.stderr.strip().count("\n") == 0 and "--out" in res.stderr and "Traceback" not in res.stderr


def test_a_write_failure_mid_sweep_is_a_clean_message(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from hsmc import cli
    from hsmc.study import batch

    calls = []

    def full_disk(self, record):
        calls.append(record)
        if len(calls) > 2:
            raise OSError(28, "No space left on device")
        return real(self, record)

    real = batch._Appender.write
    monkeypatch.setattr(batch._Appender, "write", full_disk)
    cfg = short_config(tmp_path)
    res = CliRunner().invoke(cli.app, ["sweep", str(cfg), "--out", str(tmp_path / "out"), "--vary",
                                       "plant.theta=uniform:0.5:10", "--runs", "8", "--workers", "1"])
    assert res.exit_code == 2
    assert "No space left on device" in res.output and "Traceback" not in res.output
    assert len(records(tmp_path / "out")) == 2


def test_every_run_diverged_exits_1(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[plant]\ntheta = [8.0, 8.0]\n[controller]\nkind = "smc"\nboundary = "sign"\nk = 1e6\nphi = 1e-6\n'
                   '[simulation]\nduration = 2.0\nstate_bound = 50.0\n')
    res = sweep(cfg, tmp_path / "out", runs=3)
    assert res.returncode == 1, res.stderr
    assert "all 3 runs diverged" in res.stderr and "Traceback" not in res.stderr
    assert all(r["status"] == "diverged" for r in records(tmp_path / "out").values())
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["diverged"] == 3
