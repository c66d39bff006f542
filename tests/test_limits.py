"""Whatever `validate` accepts, `run` can run: sizes that would exhaust memory or overflow
the engine's integers are config errors naming the field (they were MemoryError or numba
"Int value is too large" tracebacks after validation)."""

import pytest

import hsmc

BASE = "configs/fig3_alg2.toml"


@pytest.mark.parametrize("over, field", [
    ({"simulation.duration": 1e9}, "simulation.duration"),
    ({"simulation.dt": 1e-9}, "simulation.dt"),
    ({"simulation.duration": 3000.0, "simulation.control_period": 1e-5, "simulation.dt": 1e-5},
     "simulation.duration"),
    ({"controller.candidates": {"kind": "grid", "lower": [0.0, 0.0], "upper": [10.0, 10.0], "step": [0.001, 0.001]}},
     "controller.candidates"),
    ({"controller.supervisor.dwell": 1e20}, "controller.supervisor.dwell"),
    ({"controller.supervisor.algorithm": "alg1", "controller.supervisor.max_passes": 2**62},
     "controller.supervisor.max_passes"),
])
def test_oversized_runs_are_config_errors(over, field):
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_toml(BASE).with_overrides({"events": [], **over})
    assert info.value.field == field


def test_the_limits_leave_real_runs_alone():
    sc = hsmc.Scenario.from_toml(BASE).with_overrides({"events": [], "simulation.duration": 2000.0,
                                                       "controller.supervisor.dwell": 1.0e6})
    assert sc.config.simulation.duration == 2000.0
