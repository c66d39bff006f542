"""Monte Carlo sweeps: seeded draws, validation, resumable CLI."""

import json
import sys

import numpy as np
import pytest

from helpers import cli_args, run_cli

from hsmc import ConfigError
from hsmc.paper.experiments import config_path, paper_scenario
from hsmc.study.sweep import monte_carlo, parse_variation, summarize


def _base():
    return paper_scenario("fig2", "alg2").with_overrides({"simulation.duration": 4.0})


def test_same_seed_same_scenarios_and_draws_in_range():
    var = [parse_variation("plant.theta=uniform:0.5:10"), parse_variation("plant.q0=normal:2:0.1")]
    a = monte_carlo(_base(), var, 5, seed=11)
    b = monte_carlo(_base(), var, 5, seed=11)
    c = monte_carlo(_base(), var, 5, seed=12)
    assert [s.to_dict() for s in a] == [s.to_dict() for s in b]
    assert [s.to_dict() for s in a] != [s.to_dict() for s in c]
    thetas = np.array([s.config.plant.theta for s in a])
    assert thetas.shape == (5, 2) and np.all((thetas >= 0.5) & (thetas <= 10)) and len(set(thetas[:, 0])) == 5


@pytest.mark.parametrize("text", ["plant.theta", "plant.theta=beta:1:2", "plant.theta=uniform:3:1",
                                  "plant.theta=normal:0:-1", "plant.theta=uniform:a:b"])
def test_bad_variations_are_rejected(text):
    with pytest.raises(ConfigError):
        parse_variation(text)


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError) as info:
        monte_carlo(_base(), [parse_variation("plant.mass=uniform:0:1")], 2)
    assert info.value.field == "plant.mass"


def test_summary_statistics():
    s = summarize([{"diverged": False, "rms_error": x, "switches": 1} for x in (1.0, 2.0, 3.0)]
                  + [{"diverged": True, "rms_error": 99.0, "switches": 0}])
    assert s["runs"] == 4 and s["diverged"] == 1
    assert s["metrics"]["rms_error"]["mean"] == 2.0 and s["metrics"]["rms_error"]["median"] == 2.0


def test_cli_sweep_resumes(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text(config_path("fig2", "asmc").read_text().replace("duration = 40.0", "duration = 4.0"))
    cmd = [sys.executable, "-m", "hsmc.cli", "sweep", str(cfg), "--out", str(tmp_path / "out"),
           "--vary", "plant.theta=uniform:1:9", "--runs", "12", "--seed", "5"]
    first = run_cli(cli_args(cmd))
    assert first.returncode == 0, first.stderr
    lines = (tmp_path / "out" / "sweep.jsonl").read_text().splitlines()
    assert len(lines) == 12
    again = run_cli(cli_args(cmd))
    assert again.returncode == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["runs"] == 12 and summary["resumed"] == 12
    assert summary["metrics"]["rms_error"]["q05"] <= summary["metrics"]["rms_error"]["median"]
    bad = run_cli(cli_args(cmd[:-6] + ["--vary", "plant.theta=uniform:9:1"] + ["--out", str(tmp_path / "bad")]))
    assert bad.returncode == 2 and not (tmp_path / "bad").exists()
    assert bad.stderr.strip().count("\n") == 0 and "--vary" in bad.stderr
