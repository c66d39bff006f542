"""--scheduler: the same sweep on a Dask cluster (a LocalCluster on loopback) gives the
same records as the local executor."""

import subprocess

import pytest

from test_sweep_records import CLI, records, short_config

distributed = pytest.importorskip("distributed")


@pytest.mark.slow
def test_scheduler_gives_the_same_records(tmp_path):
    cfg = short_config(tmp_path)
    args = ["--vary", "plant.theta=uniform:0.5:10", "--runs", "8", "--seed", "4"]
    local = subprocess.run(CLI + [str(cfg), "--out", str(tmp_path / "local"), *args], capture_output=True, text=True)
    assert local.returncode == 0, local.stderr
    with distributed.LocalCluster(host="127.0.0.1", protocol="tcp", processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        remote = subprocess.run(CLI + [str(cfg), "--out", str(tmp_path / "remote"), *args, "--scheduler",
                                       cluster.scheduler_address], capture_output=True, text=True, timeout=120)
    assert remote.returncode == 0, remote.stderr
    assert records(tmp_path / "remote") == records(tmp_path / "local")


@pytest.mark.slow
def test_an_unreachable_scheduler_is_exit_2(tmp_path):
    cfg = short_config(tmp_path)
    res = subprocess.run(CLI + [str(cfg), "--out", str(tmp_path / "o"), "--vary", "plant.theta=uniform:0.5:10",
                                "--runs", "2", "--scheduler", "tcp://127.0.0.1:1"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "--scheduler" in res.stderr and "Traceback" not in res.stderr
    assert res.stderr.strip().count("\n") == 0
    assert not (tmp_path / "o").exists()
