"""SWEEP.toml: grids and seeded draws over any key, event schedules varied with θ, kept
trajectories; the --vary flags are a shortcut for the same sweep."""

import numpy as np
import pytest

from helpers import cli_args, run_cli
from test_sweep_records import CLI, records, short_config

from hsmc import ConfigError, Scenario
from hsmc.study.sweep import Axis, Sweep, load_sweep


def _write(tmp_path, body, name="SWEEP.toml"):
    short_config(tmp_path)
    path = tmp_path / name
    path.write_text('base = "short.toml"\n' + body)
    return path


def test_sweep_file_equals_the_vary_shortcut(tmp_path):
    spec = _write(tmp_path, 'runs = 4\nseed = 5\naxes = [{key = "plant.theta", dist = "uniform", low = 0.5, '
                            'high = 9.0}]\n')
    a = run_cli(cli_args(CLI + [str(spec), "--out", str(tmp_path / "a")]))
    assert a.returncode == 0, a.stderr
    c = run_cli(cli_args(CLI + [str(tmp_path / "short.toml"), "--out", str(tmp_path / "c"), "--vary",
                                "plant.theta=uniform:0.5:9", "--runs", "4", "--seed", "5"]))
    assert c.returncode == 0
    assert records(tmp_path / "a") == records(tmp_path / "c")
    assert (tmp_path / "a" / "sweep.json").read_text() == (tmp_path / "c" / "sweep.json").read_text()


def test_grid_times_draws_with_controller_choice_and_kept_trajectories(tmp_path):
    spec = _write(tmp_path, 'runs = 2\nseed = 1\nkeep = [0, 3]\naxes = [\n'
                            '  {key = "controller.kind", grid = ["hybrid", "adaptive_smc"]},\n'
                            '  {key = "plant.theta", dist = "uniform", low = 1.0, high = 9.0},\n'
                            '  {key = "simulation.noise.seed", dist = "integers", low = 0, high = 1000},\n]\n')
    out = tmp_path / "out"
    res = run_cli(cli_args(CLI + [str(spec), "--out", str(out)]))
    assert res.returncode == 0, res.stderr
    recs = records(out)
    assert sorted(recs) == [0, 1, 2, 3] and all(r["status"] == "ok" for r in recs.values())
    assert [recs[i]["x"]["controller.kind"] for i in range(4)] == ["hybrid", "hybrid", "adaptive_smc", "adaptive_smc"]
    # common random numbers: each controller meets the same drawn plants
    assert recs[0]["x"]["plant.theta.0"] == recs[2]["x"]["plant.theta.0"] != recs[1]["x"]["plant.theta.0"]
    assert isinstance(recs[0]["x"]["simulation.noise.seed"], int)
    assert sorted(p.name for p in (out / "trajectories").iterdir()) == ["run_000000.csv", "run_000003.csv"]


def test_theta_with_events_scale_and_wildcard(tmp_path):
    base = Scenario.from_toml(short_config(tmp_path))
    ev0 = [list(e["theta"]) for e in base.to_dict()["events"]]
    th0 = np.array(base.to_dict()["plant"]["theta"])
    sw = Sweep(base, [Axis.from_dict({"key": "plant.theta", "dist": "uniform", "low": 0.5, "high": 10.0,
                                      "events": "scale"})], runs=3, seed=2)
    for sc, x in sw.points():
        th = np.array(sc.config.plant.theta)
        assert list(x) == ["plant.theta.0", "plant.theta.1"]
        for ev, e0 in zip(sc.config.events, ev0):
            np.testing.assert_allclose(ev.theta, np.array(e0) * th / th0)
    same = Sweep(base, [Axis.from_dict({"key": "plant.theta", "grid": [[3.0, 3.0]], "events": "same"})])
    assert [list(e.theta) for e in same.scenarios()[0].config.events] == [[3.0, 3.0], [3.0, 3.0]]
    star = Sweep(base, [Axis.from_dict({"key": "events.*.theta", "dist": "uniform", "low": 0.5, "high": 10.0})],
                 runs=2, seed=2)
    (sc, x), _ = list(star.points())
    assert sorted(x) == ["events.0.theta.0", "events.0.theta.1", "events.1.theta.0", "events.1.theta.1"]
    assert [list(e.theta) for e in sc.config.events] == [[x["events.0.theta.0"], x["events.0.theta.1"]],
                                                         [x["events.1.theta.0"], x["events.1.theta.1"]]]
    assert list(sc.config.plant.theta) == list(th0)


@pytest.mark.parametrize("body, field", [
    ('axes = [{key = "plant.theta", dist = "beta", low = 0, high = 1}]', "axes.plant.theta.dist"),
    ('axes = [{key = "plant.theta", dist = "uniform", low = 3, high = 1}]', "axes.plant.theta"),
    ('axes = [{key = "plant.nope", grid = [1.0]}]', "plant.nope"),
    ('axes = [{key = "plant.theta", grid = []}]', "axes.plant.theta.grid"),
    ('axes = [{key = "plant.q0", grid = [[1.0, 1.0]], events = "scale"}]', "axes.plant.q0.events"),
    ('runs = 2000000\naxes = []', "runs"),
    ('runs = 2\nkeep = [5]\naxes = []', "keep"),
    ('bogus = 1', "bogus"),
])
def test_bad_sweep_files_are_one_line_errors(tmp_path, body, field):
    spec = _write(tmp_path, body + "\n")
    with pytest.raises(ConfigError) as info:
        load_sweep(spec)
    assert info.value.field == field
    res = run_cli(cli_args(CLI + [str(spec), "--out", str(tmp_path / "o")]))
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and field in res.stderr
    assert not (tmp_path / "o").exists()
