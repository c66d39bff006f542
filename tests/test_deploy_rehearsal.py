"""hsmc rehearse: the UR adapter against a MuJoCo arm in another process, paced to
wall-clock time, over shared memory; Ctrl-C stops it safely and the outputs are written.
Short runs (about a second): the 20 s rehearsals and their timing targets are in the
benchmarks, never asserted here (the machine's load decides the timing)."""

import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from hsmc.deploy import rehearsal as R
from hsmc.report import build_report, detect_kind

LOOSE = {"max_period_ratio": 200.0}  # a busy test machine is not the robot's timing


@pytest.fixture(scope="module")
def ur5_second():
    return R.prepare("configs/ur5_payload.toml", robot="ur", duration=1.0)


@pytest.mark.slow
def test_a_rehearsal_runs_the_adapter_against_the_plant_process(ur5_second, tmp_path):
    rep = R.rehearse(ur5_second, limits=LOOSE, settle=0.2)
    assert rep["error"] is None and rep["ended"] == "reference_end"
    assert rep["robot"] == "ur" and rep["rate"] == 500.0 and rep["samples"] == 500
    assert rep["plant_cycles"] >= 500
    traj = rep["trajectory"]
    k = np.rint(traj.t / 0.002)
    # on the grid, in order; as many samples as this machine's load let the controller take
    assert traj.t.size > 50 and np.all(np.diff(k) >= 1) and np.allclose(traj.t, k * 0.002)
    assert rep["counters"]["skipped_samples"] + traj.t.size >= 450  # the rest: skipped at the end, past it
    assert np.all(traj.theta == 0.0)  # the plant's payload, logged by the plant process
    commands = sum(rep["latency"]["histogram_us"].values())
    assert commands == traj.t.size - rep["deadline_misses"] or commands <= traj.t.size
    # it tracks (how well depends on the samples the load let it take: the benchmark's 20 s
    # rehearsals compare it with the offline run)
    assert rep["tracking"]["ratio"]["rms_error"] is not None
    assert rep["tracking"]["rehearsal"]["rms_error"] < 0.05 and rep["tracking"]["offline"]["rms_error"] < 0.01
    files = R.write(rep, tmp_path / "reh", ur5_second.scenario.base_dir / "ur5_payload.toml")
    names = sorted(f.name for f in files)
    assert {"trajectory.csv", "trajectory.csv.json", "metrics.json", "rehearsal.json", "trajectory.png"} <= set(names)
    assert detect_kind(tmp_path / "reh") == "run" and "rehearsal" in build_report(tmp_path / "reh")


def test_stop_runs_the_safe_action_with_the_plant_still_running(ur5_second):
    stop = threading.Event()

    def progress(k):  # the caller stops it (Ctrl-C) at its 20th step
        if k == 20:
            stop.set()
    rep = R.rehearse(ur5_second, stop=stop, limits=LOOSE, settle=0.3, progress=progress)
    assert rep["ended"] == "stopped" and rep["trips"][0]["reason"] == "stopped"
    assert rep["trips"][0]["action"] == "damp"
    code = rep["controller"].log.arrays()["code"]
    assert np.sum(code != 0) >= 5 and np.all(code[np.argmax(code != 0):] != 0)  # damping until the end
    t_trip = rep["trips"][0]["t"]
    assert rep["plant_cycles"] * 0.002 >= t_trip + 0.25  # the plant ran on through the settle time


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert R.cli_rehearse("configs/ur5_payload.toml", tmp_path / "o", robot="kuka") == 2
    assert "--robot: unknown robot 'kuka'" in capsys.readouterr().err
    assert R.cli_rehearse("configs/ur5_payload_oracle.toml", tmp_path / "o") == 2
    assert "cannot run on a robot" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_ctrl_c_in_the_cli_stops_safely_and_writes_the_outputs(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p.endswith("src")) or "src")
    config = tmp_path / "ur5_payload.toml"  # the [deploy] table loosens the timing for a busy machine
    config.write_text(open("configs/ur5_payload.toml").read() + "\n[deploy]\nmax_period_ratio = 200.0\n")
    proc = subprocess.Popen([sys.executable, "-m", "hsmc.cli", "rehearse", str(config),
                             "--out", str(tmp_path / "out"), "--duration", "20"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    assert line.startswith("rehearsing ur5_payload"), line
    import time
    time.sleep(4.0)  # into the run (or still starting: then it stops at its first sample)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted: the safe action ran" in err and "Traceback" not in err
    folder = tmp_path / "out"
    assert (folder / "trajectory.csv").is_file() and (folder / "rehearsal.json").is_file()
    import json
    rec = json.loads((folder / "rehearsal.json").read_text())
    assert rec["ended"] == "stopped" and rec["trips"][0]["reason"] == "stopped"
    assert not list(folder.glob(".*.tmp"))  # nothing written half


def test_the_viewer_without_a_display_is_one_line(monkeypatch, capsys):
    from hsmc.models.mujoco_plant import MujocoTwoLink
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert R._viewer(MujocoTwoLink(), True) is None
    out = capsys.readouterr().out.strip().splitlines()
    assert out == ["viewer: no display (DISPLAY is not set); rehearsing without it"]
    assert R._viewer(MujocoTwoLink(), False) is None and not capsys.readouterr().out
