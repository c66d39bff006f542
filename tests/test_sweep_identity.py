"""A sweep folder has an identity (refuses a different sweep unless --force-new) and a
lock (a second process refuses to run in it); run ids are stable hashes of the config."""

import fcntl
import json
import os
import subprocess
import sys
import time

import pytest

from helpers import cli_args, run_cli
from test_sweep_records import CLI, records, short_config, sweep

from hsmc import Scenario
from hsmc.study.batch import run_id


def test_run_id_is_a_stable_hash_of_the_resolved_config(tmp_path):
    cfg = short_config(tmp_path)
    a, b = Scenario.from_toml(cfg), Scenario.from_toml(cfg)
    assert run_id(a) == run_id(b) and len(run_id(a)) == 16
    assert run_id(a.with_overrides({"plant.theta": [1.0, 2.0]})) != run_id(a)
    # an explicit default is the same resolved config
    assert run_id(a.with_overrides({"plant.dq0": a.to_dict()["plant"]["dq0"]})) == run_id(a)


@pytest.mark.slow
def test_a_different_sweep_is_refused_unless_force_new(tmp_path):
    cfg = short_config(tmp_path)
    out = tmp_path / "out"
    assert sweep(cfg, out, runs=4, seed=5).returncode == 0
    before = (out / "sweep.jsonl").read_bytes()
    ident = json.loads((out / "sweep.json").read_text())
    assert ident["identity"]["seed"] == 5 and ident["identity"]["runs"] == 4 and len(ident["hash"]) == 16
    for changed in (dict(seed=6), dict(runs=5)):
        res = sweep(cfg, out, **{"runs": 4, "seed": 5, **changed})
        assert res.returncode == 2
        assert res.stderr.strip().count("\n") == 0 and "different sweep" in res.stderr and "--force-new" in res.stderr
        assert (out / "sweep.jsonl").read_bytes() == before
    other_vary = run_cli(cli_args(CLI + [str(cfg), "--out", str(out), "--vary", "plant.q0=normal:2:0.1", "--runs",
                                         "4", "--seed", "5"]))
    assert other_vary.returncode == 2 and "different sweep" in other_vary.stderr
    # the same sweep again is fine (resumes everything) ...
    same = sweep(cfg, out, runs=4, seed=5)
    assert same.returncode == 0 and json.loads((out / "summary.json").read_text())["resumed"] == 4
    # ... and --force-new starts over with the new one
    new = sweep(cfg, out, "--force-new", runs=3, seed=6)
    assert new.returncode == 0, new.stderr
    recs = records(out)
    assert sorted(recs) == [0, 1, 2]
    assert json.loads((out / "summary.json").read_text())["resumed"] == 0
    assert json.loads((out / "sweep.json").read_text())["identity"]["seed"] == 6


def test_a_locked_folder_is_refused(tmp_path):
    cfg = short_config(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        res = sweep(cfg, out, runs=3, process=True)  # the lock is another process's
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().count("\n") == 0 and "another hsmc sweep is running" in res.stderr
    assert not (out / "sweep.jsonl").exists()
    assert sweep(cfg, out, runs=3, process=True).returncode == 0  # the lock is gone with its holder


@pytest.mark.slow
def test_two_concurrent_sweeps_do_not_duplicate_work(tmp_path):
    cfg = short_config(tmp_path, duration=20.0)
    out = tmp_path / "out"
    # long enough (~5 s) that the second process starts (imports, validation) while it runs
    cmd = CLI + [str(cfg), "--out", str(out), "--vary", "plant.theta=uniform:0.5:10", "--runs", "1500",
                 "--workers", "1"]
    first = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not ((out / "sweep.jsonl").exists()
                                               and (out / "sweep.jsonl").read_bytes().count(b"\n") >= 1):
        time.sleep(0.005)
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert first.poll() is None, "the first sweep ended before the second started: make it longer"
    assert second.returncode == 2 and "another hsmc sweep is running" in second.stderr
    first.communicate(timeout=120)
    assert first.returncode == 0
    assert len(records(out)) == 1500


def test_bad_input_leaves_no_folder(tmp_path):
    cfg = short_config(tmp_path)
    res = run_cli(cli_args(CLI + [str(cfg), "--out", str(tmp_path / "o"), "--vary", "plant.nope=uniform:0:1"]))
    assert res.returncode == 2 and "plant.nope" in res.stderr and not (tmp_path / "o").exists()
    assert not os.path.exists(tmp_path / "o")
