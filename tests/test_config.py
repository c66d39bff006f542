"""Scenario config validation through the Python API.

* ``Scenario.from_dict`` / ``load_config`` / ``Scenario.from_toml`` reject every bad
  config with :class:`hsmc.ConfigError` whose ``.field`` is the dotted path of the
  offending key (wrong type, unknown key, wrong vector length, impossible value,
  cross-field inconsistencies);
* ``Scenario.with_overrides`` returns a new validated scenario and leaves the original
  unchanged;
* the bundled configs load and carry the paper's settings (Section IV, NOTES.md).

The CLI side of the same validation is in tests/test_cli.py.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.control.candidates import CandidateFamily
from hsmc.control.controllers import AdaptiveSMC, HybridSMC
from hsmc.control.criteria import MeasuredCriterion, OracleCriterion
from hsmc.sim.simulator import ParameterJump
from hsmc.control.supervisors import Instantaneous, PreRouted

from helpers import set_toml

CONFIG_DIR = Path(hsmc.__file__).parent / "configs"
BUNDLED = sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))
EXPECTED_BUNDLED = {"asmc_theta8", "fig1_alg1", "fig1_alg2", "fig2_alg2", "fig2_asmc", "fig2_asmc_gamma100",
                    "fig2_smc", "fig3_alg2", "fig3_alg2_oracle", "fig3_asmc"}
DELETE = object()


def bundled_dict(name: str) -> dict:
    return tomllib.loads((CONFIG_DIR / f"{name}.toml").read_text())


def modified(name: str, changes: dict) -> dict:
    """The bundled config ``name`` as a dict with dotted keys set (or DELETEd)."""
    data = bundled_dict(name)
    for key, value in changes.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        if value is DELETE:
            del node[parts[-1]]
        else:
            node[parts[-1]] = value
    return data


# ----------------------------------------------------------------------------- the API rejects bad configs

# (bundled config, {dotted key: new value}, expected ConfigError.field, fragment of the problem text)
BAD = [
    # wrong types
    ("asmc_theta8", {"simulation.dt": "x"}, "simulation.dt", "valid number"),
    ("asmc_theta8", {"plant.theta": "a"}, "plant.theta", "valid number"),
    ("asmc_theta8", {"plant.theta": ["a", 1.0]}, "plant.theta[0]", "valid number"),
    ("asmc_theta8", {"name": 3}, "name", "string"),
    ("asmc_theta8", {"controller.boundary": "tanh"}, "controller.boundary", "'sat' or 'sign'"),
    ("asmc_theta8", {"simulation.path": "slow"}, "simulation.path", "'auto', 'fast' or 'general'"),
    ("asmc_theta8", {"plant.robot": "puma"}, "plant.robot", "two_link_planar"),
    ("fig1_alg2", {"controller.supervisor.algorithm": "alg3"}, "controller.supervisor.algorithm", "'alg1' or 'alg2'"),
    ("fig1_alg2", {"controller.criterion.kind": "magic"}, "controller.criterion.kind", "'oracle' or 'measured'"),
    ("fig1_alg2", {"controller.candidates.kind": "spiral"}, "controller.candidates.kind", "'diagonal'"),
    # unknown keys, at every level
    ("asmc_theta8", {"foo": 1}, "foo", "unknown key"),
    ("asmc_theta8", {"plant.foo": 1}, "plant.foo", "unknown key"),
    ("asmc_theta8", {"controller.foo": 1}, "controller.foo", "unknown key"),
    ("asmc_theta8", {"simulation.step": 0.001}, "simulation.step", "unknown key"),
    ("asmc_theta8", {"reference.foo": 1}, "reference.foo", "unknown key"),
    ("asmc_theta8", {"controller.candidates": {}}, "controller.kind", "does not take candidates"),  # not a hybrid
    ("fig1_alg2", {"controller.supervisor.foo": 1}, "controller.supervisor.foo", "unknown key"),
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [4.0, 4.0], "x": 1}]}, "events[0].x", "unknown key"),
    # missing required keys
    ("asmc_theta8", {"controller": DELETE}, "controller", "missing"),
    ("fig3_alg2", {"events": [{"theta": [4.0, 4.0]}]}, "events[0].time", "missing"),
    # wrong vector lengths
    ("asmc_theta8", {"plant.theta": [8.0]}, "plant.theta", "2 values"),
    ("asmc_theta8", {"plant.theta": [8.0, 8.0, 8.0]}, "plant.theta", "2 values"),
    ("asmc_theta8", {"plant.q0": [1.0]}, "plant.q0", "2 values"),
    ("asmc_theta8", {"plant.dq0": [0.0, 0.0, 0.0]}, "plant.dq0", "2 values"),
    ("asmc_theta8", {"controller.phi": [0.7]}, "controller.phi", "2 values"),
    ("asmc_theta8", {"controller.lam": [2.0, 2.0, 2.0]}, "controller.lam", "2 values"),
    ("asmc_theta8", {"controller.gamma": [1.0, 2.0, 3.0]}, "controller.gamma", "2 values"),
    ("asmc_theta8", {"controller.theta_hat0": [0.0, 0.0, 0.0]}, "controller.theta_hat0", "2 values"),
    ("asmc_theta8", {"controller.lower": [-10.0]}, "controller.lower", "2 values"),
    ("fig2_smc", {"controller.theta_hat": [0.0]}, "controller.theta_hat", "2 values"),
    ("asmc_theta8", {"reference": {"kind": "sinusoid", "amplitude": [1.0, 1.0, 1.0]}}, "reference.amplitude",
     "2 values"),
    ("fig1_alg2", {"controller.candidates.phi": [0.7]}, "controller.candidates.phi", "2 values"),
    ("fig1_alg2", {"controller.candidates.lower": [-10.0, -10.0]}, "controller.candidates.lower", "scalar"),
    ("fig1_alg2", {"controller.candidates.kind": "grid", "controller.candidates.step": [0.5]},
     "controller.candidates.step", "2 values"),
    ("fig1_alg2", {"controller.candidates.kind": "list", "controller.candidates.thetas": [[1.0, 1.0], [2.0]]},
     "controller.candidates.thetas[1]", "2 values"),
    # impossible single values
    ("asmc_theta8", {"simulation.dt": 0.0}, "simulation.dt", "greater than 0"),
    ("asmc_theta8", {"simulation.dt": -1e-3}, "simulation.dt", "greater than 0"),
    ("asmc_theta8", {"simulation.duration": 0.0}, "simulation.duration", "greater than 0"),
    ("asmc_theta8", {"simulation.control_period": 0.0}, "simulation.control_period", "greater than 0"),
    ("asmc_theta8", {"simulation.state_bound": 0.0}, "simulation.state_bound", "greater than 0"),
    ("asmc_theta8", {"controller.phi": 0.0}, "controller.phi", "> 0"),
    ("asmc_theta8", {"controller.phi": -0.7}, "controller.phi", "> 0"),
    ("asmc_theta8", {"controller.phi": [0.7, -1.0]}, "controller.phi", "> 0"),
    ("asmc_theta8", {"controller.lam": 0.0}, "controller.lam", "> 0"),
    ("asmc_theta8", {"controller.k": -1.0}, "controller.k", ">= 0"),  # K = 0 is allowed: no switching term
    ("asmc_theta8", {"controller.tau_max": -5.0}, "controller.tau_max", "> 0"),
    ("asmc_theta8", {"controller.kd": -1.0}, "controller.kd", ">= 0"),
    ("asmc_theta8", {"controller.gamma": -1.0}, "controller.gamma", ">= 0"),
    ("asmc_theta8", {"controller.delta": 0.0}, "controller.delta", "> 0"),
    ("asmc_theta8", {"reference.period": 0.0}, "reference.period", "greater than 0"),
    ("asmc_theta8", {"reference.wn": -2.0}, "reference.wn", "greater than 0"),
    ("asmc_theta8", {"metrics.transient": -1.0}, "metrics.transient", "greater than or equal to 0"),
    ("fig1_alg2", {"controller.supervisor.dwell": 0.0}, "controller.supervisor.dwell", "greater than 0"),
    ("fig1_alg2", {"controller.supervisor.dead_zone": -0.1}, "controller.supervisor.dead_zone", "greater than or equal to 0"),
    ("fig1_alg2", {"controller.criterion.filter_bandwidth": 0.0}, "controller.criterion.filter_bandwidth",
     "greater than 0"),
    ("fig1_alg2", {"controller.candidates.k": -1.0}, "controller.candidates.k", ">= 0"),
    ("fig1_alg2", {"controller.candidates.phi": 0.0}, "controller.candidates.phi", "> 0"),
    ("fig1_alg2", {"controller.candidates.step": 0.0}, "controller.candidates.step", "> 0"),
    # non-positive-definite plants (theta1 <= 0 or theta2 <= 0)
    ("asmc_theta8", {"plant.theta": [0.0, 8.0]}, "plant.theta", "positive definite"),
    ("asmc_theta8", {"plant.theta": [-1.0, 8.0]}, "plant.theta", "positive definite"),
    ("asmc_theta8", {"plant.theta": [8.0, -1.0]}, "plant.theta", "positive definite"),
    ("asmc_theta8", {"plant.theta": [8.0, 0.0]}, "plant.theta", "positive definite"),
    # cross-field: Omega, timing, dwell, windows
    ("asmc_theta8", {"controller.lower": [11.0, -10.0]}, "controller.lower", "lower <= upper"),
    ("asmc_theta8", {"controller.upper": [10.0, -11.0]}, "controller.lower", "lower <= upper"),
    ("asmc_theta8", {"controller.theta_hat0": [20.0, 0.0]}, "controller.theta_hat0", "Omega_delta"),
    ("asmc_theta8", {"simulation.control_period": 0.0015}, "simulation.control_period", "whole number"),
    ("asmc_theta8", {"simulation.control_period": 0.0005}, "simulation.control_period", "whole number"),
    ("asmc_theta8", {"simulation.duration": 0.0005}, "simulation.duration", "control period"),
    ("asmc_theta8", {"metrics.windows": {"w": [5.0, 5.0]}}, "metrics.windows.w", "start < stop"),
    ("asmc_theta8", {"metrics.windows": {"late": [30.0, 10.0]}}, "metrics.windows.late", "start < stop"),
    ("fig1_alg2", {"controller.supervisor.dwell": 0.0005}, "controller.supervisor.dwell", "control period"),
    ("fig1_alg2", {"controller.supervisor.dwell": 0.001, "simulation.control_period": 0.002},
     "controller.supervisor.dwell", "control period"),
    # events
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [4.0]}]}, "events[0].theta", "2 values"),
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [4.0, 4.0]}, {"time": 30.0, "theta": [2.0, 2.0, 2.0]}]},
     "events[1].theta", "2 values"),
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [4.0, 4.0]}, {"time": 30.0, "theta": [2.0, -2.0]}]},
     "events[1].theta", "positive definite"),
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [0.0, 4.0]}]}, "events[0].theta", "positive definite"),
    ("fig3_alg2", {"events": [{"time": 12.0, "theta": [4.0, 4.0]}, {"time": 50.0, "theta": [2.0, 2.0]}]},
     "events[1].time", "after the end"),
    ("fig3_alg2", {"events": [{"time": -1.0, "theta": [4.0, 4.0]}]}, "events[0].time", "greater than or equal"),
    # candidate families
    ("fig1_alg2", {"controller.candidates.step": 0.3}, "controller.candidates.step", "whole multiple"),
    ("fig1_alg2", {"controller.candidates.kind": "grid", "controller.candidates.step": [0.5, 0.3]},
     "controller.candidates.step", "whole multiple"),
    ("fig1_alg2", {"controller.candidates.lower": 11.0}, "controller.candidates.lower", "lower <= upper"),
    ("fig1_alg2", {"controller.candidates.lower": -20.0}, "controller.candidates", "Omega_delta"),
    ("fig1_alg2", {"controller.candidates.upper": 11.0}, "controller.candidates", "Omega_delta"),
    ("fig1_alg2", {"controller.candidates.kind": "list", "controller.candidates.thetas": [[1.0, 1.0], [20.0, 20.0]]},
     "controller.candidates", "Omega_delta"),
    ("fig1_alg2", {"controller.upper": [5.0, 5.0]}, "controller.candidates", "Omega_delta"),
    ("fig1_alg2", {"controller.candidates.kind": "list"}, "controller.candidates.thetas", "at least one"),
]


def _case_id(case) -> str:
    name, changes, field, _ = case
    return f"{name}:{'+'.join(changes)}->{field}"


@pytest.mark.parametrize("name, changes, field, fragment", BAD, ids=[_case_id(c) for c in BAD])
def test_from_dict_rejects_with_field(name, changes, field, fragment):
    data = modified(name, changes)
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(data)
    err = info.value
    assert err.field == field, f"field {err.field!r}, message {err}"
    assert fragment.lower() in err.problem.lower()
    assert str(err) == f"{field}: {err.problem}"  # from_dict has no source file
    assert "\n" not in str(err)
    assert isinstance(err, ValueError)


def test_the_unmodified_bases_of_the_bad_cases_are_valid():
    # each bad case differs from a valid config only by its change
    for name in {c[0] for c in BAD}:
        assert isinstance(hsmc.Scenario.from_dict(bundled_dict(name)), hsmc.Scenario)


def test_from_dict_does_not_modify_its_input():
    data = bundled_dict("fig3_alg2")
    before = copy.deepcopy(data)
    sc = hsmc.Scenario.from_dict(data)
    assert data == before
    assert sc.config.controller.k == 125.0


@pytest.mark.parametrize("section, kind", [("reference", "triangle"), ("controller", "pid")])
def test_unknown_kind_is_rejected(section, kind):
    data = modified("asmc_theta8", {f"{section}.kind": kind})
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(data)
    assert info.value.field.startswith(section)
    assert kind in info.value.problem and "kind" in info.value.problem
    assert "\n" not in str(info.value)


def test_sampled_reference_needs_an_existing_file(tmp_path):
    data = modified("asmc_theta8", {"reference": {"kind": "sampled", "file": "nope.csv"}})
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    assert info.value.field == "reference.file"
    assert str(tmp_path / "nope.csv") in info.value.problem
    (tmp_path / "nope.csv").write_text("t,q1,q2\n0,0,0\n1,1,1\n2,0,0\n3,1,1\n")
    assert hsmc.Scenario.from_dict(data, base_dir=tmp_path).config.reference.kind == "sampled"


# Gaps found while these tests were written (non-finite numbers, lax coercion, field
# paths of unions and discriminators), fixed since: regression tests.
GAPS = [
    pytest.param({"controller.phi": float("nan")}, "controller.phi", id="phi-nan-accepted"),
    pytest.param({"controller.lower": [float("nan"), -10.0]}, "controller.lower[0]", id="omega-nan-accepted"),
    pytest.param({"simulation.duration": float("inf")}, "simulation.duration", id="duration-inf-accepted"),
    pytest.param({"simulation.duration": "5"}, "simulation.duration", id="duration-string-coerced"),
    pytest.param({"controller.phi": True}, "controller.phi", id="phi-bool-coerced"),
    pytest.param({"controller.phi": "abc"}, "controller.phi", id="union-field-path"),
    pytest.param({"reference.kind": "triangle"}, "reference.kind", id="unknown-reference-kind-field"),
    pytest.param({"controller.kind": "pid"}, "controller.kind", id="unknown-controller-kind-field"),
]


@pytest.mark.parametrize("changes, field", GAPS)
def test_validation_gaps(changes, field):
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(modified("asmc_theta8", changes))
    assert info.value.field == field


def test_wrong_type_is_named_by_its_key_even_inside_a_union():
    # the lenient form of the 'union-field-path' gap above: the key is at least named
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(modified("asmc_theta8", {"controller.phi": "abc"}))
    assert info.value.field.startswith("controller.phi")
    assert "'abc'" in info.value.problem


# ----------------------------------------------------------------------------- load_config on files

# (section, key, TOML literal or None = delete, expected field)
FILE_BAD = [
    ("controller", "phi", "0.0", "controller.phi"),
    ("simulation", "dt", '"x"', "simulation.dt"),
    ("controller", "lower", "[11.0, -10.0]", "controller.lower"),
    ("controller", "gain", "3.0", "controller.gain"),
    ("reference", "wn", '"fast"', "reference.wn"),
    ("simulation", "dt", "0.0", "simulation.dt"),
    ("simulation", "control_period", "0.0025", "simulation.control_period"),
    ("plant", "theta", "[0.0, 8.0]", "plant.theta"),
    ("plant", "q0", "[2.0]", "plant.q0"),
    ("metrics", "windows", "{ after_10s = [40.0, 10.0] }", "metrics.windows.after_10s"),
    ("", "version", "2", "version"),
]


@pytest.mark.parametrize("section, key, value, field", FILE_BAD, ids=[f"{s}.{k}={v}" for s, k, v, _ in FILE_BAD])
def test_load_config_rejects_with_field_and_source(tmp_path, section, key, value, field):
    path = tmp_path / "bad.toml"
    path.write_text(set_toml((CONFIG_DIR / "asmc_theta8.toml").read_text(), section, key, value))
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.load_config(path)
    err = info.value
    assert err.field == field
    assert err.source == str(path)
    assert str(err).startswith(f"{path}: {field}: ")
    # Scenario.from_toml goes through the same validation
    with pytest.raises(hsmc.ConfigError) as info2:
        hsmc.Scenario.from_toml(path)
    assert info2.value.field == field


def test_load_config_events_after_the_end_of_a_shortened_run(tmp_path):
    text = set_toml((CONFIG_DIR / "fig3_alg2.toml").read_text(), "simulation", "duration", "20.0")
    path = tmp_path / "short.toml"
    path.write_text(text)
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.load_config(path)
    assert info.value.field == "events[1].time"  # 30 s > 20 s; the 12 s event is fine
    assert "30" in info.value.problem and "20" in info.value.problem


def test_load_config_syntax_error(tmp_path):
    path = tmp_path / "syntax.toml"
    path.write_text((CONFIG_DIR / "asmc_theta8.toml").read_text().replace("[controller]", "[controller", 1))
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.load_config(path)
    assert info.value.field == "(syntax)"
    assert "not valid TOML" in info.value.problem and "line" in info.value.problem
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("what", ["missing", "directory"])
def test_load_config_missing_file(tmp_path, what):
    path = tmp_path / "nope.toml" if what == "missing" else tmp_path
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.load_config(path)
    assert info.value.field == "(file)"
    assert "no such config file" in info.value.problem and str(path) in info.value.problem


def test_load_config_binary_file(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"\xff\xfe not toml")
    with pytest.raises(hsmc.ConfigError):
        hsmc.load_config(path)


# ----------------------------------------------------------------------------- with_overrides

def test_with_overrides_returns_new_validated_scenario_and_keeps_the_original():
    sc = hsmc.Scenario.from_toml(CONFIG_DIR / "asmc_theta8.toml")
    before = sc.to_dict()
    new = sc.with_overrides({"plant.theta": [4, 4]})
    assert new is not sc and isinstance(new, hsmc.Scenario)
    assert new.config.plant.theta == [4.0, 4.0]
    np.testing.assert_array_equal(new.components().theta, [4.0, 4.0])
    # the original is untouched
    assert sc.config.plant.theta == [8.0, 8.0]
    np.testing.assert_array_equal(sc.components().theta, [8.0, 8.0])
    assert sc.to_dict() == before
    # everything else is carried over
    a, b = new.to_dict(), sc.to_dict()
    a["plant"].pop("theta"), b["plant"].pop("theta")
    assert a == b


def test_with_overrides_nested_keys_and_several_at_once():
    sc = hsmc.Scenario.from_toml(CONFIG_DIR / "fig1_alg2.toml")
    new = sc.with_overrides({"controller.supervisor.dwell": 0.05, "simulation.duration": 3.0,
                             "controller.candidates.step": 1.0})
    assert new.config.controller.supervisor.dwell == 0.05
    assert new.config.simulation.duration == 3.0
    comp = new.components()
    assert len(comp.controller.candidates) == 21
    assert comp.timing.n_samples == 3000
    assert sc.config.controller.supervisor.dwell == 0.03
    assert len(sc.components().controller.candidates) == 41


@pytest.mark.parametrize("overrides, field", [
    ({"plant.foo": 1.0}, "plant.foo"),          # unknown leaf in an existing table
    ({"nosuch.key": 1.0}, "nosuch.key"),        # unknown table
    ({"controller.supervisor.dwell": 0.05}, "controller.supervisor.dwell"),  # not a hybrid controller
    ({"bogus": 1}, "bogus"),                    # unknown top-level key
])
def test_with_overrides_unknown_key(overrides, field):
    sc = hsmc.Scenario.from_toml(CONFIG_DIR / "asmc_theta8.toml")
    before = sc.to_dict()
    with pytest.raises(hsmc.ConfigError) as info:
        sc.with_overrides(overrides)
    assert info.value.field == field
    assert sc.to_dict() == before


@pytest.mark.parametrize("overrides, field", [
    ({"plant.theta": [0.0, 4.0]}, "plant.theta"),
    ({"plant.theta": [4.0]}, "plant.theta"),
    ({"controller.phi": 0.0}, "controller.phi"),
    ({"simulation.dt": -1.0}, "simulation.dt"),
    ({"simulation.control_period": 0.0015}, "simulation.control_period"),
    ({"controller.lower": [11.0, 11.0]}, "controller.lower"),
])
def test_with_overrides_validates_the_result(overrides, field):
    sc = hsmc.Scenario.from_toml(CONFIG_DIR / "asmc_theta8.toml")
    with pytest.raises(hsmc.ConfigError) as info:
        sc.with_overrides(overrides)
    assert info.value.field == field
    assert sc.config.plant.theta == [8.0, 8.0] and sc.config.controller.phi == 0.7


# ----------------------------------------------------------------------------- the bundled configs

def test_the_bundled_configs_are_all_there():
    assert EXPECTED_BUNDLED <= set(BUNDLED)  # further files (e.g. aliases) are checked below
    # the repository-root configs/ is the same folder
    root = Path(__file__).resolve().parents[1] / "configs"
    if root.exists():
        assert sorted(p.stem for p in root.glob("*.toml")) == BUNDLED


@pytest.mark.parametrize("name", BUNDLED)
def test_every_bundled_file_loads_and_names_its_scenario(name):
    path = CONFIG_DIR / f"{name}.toml"
    cfg = hsmc.load_config(path)
    assert cfg.name == path.resolve().stem  # an alias (symlink) carries its target's name
    assert hsmc.Scenario.from_toml(path).config == cfg


@pytest.fixture(scope="module", params=sorted(EXPECTED_BUNDLED))
def bundled(request):
    name = request.param
    path = CONFIG_DIR / f"{name}.toml"
    return name, hsmc.load_config(path), hsmc.Scenario.from_toml(path)


def test_bundled_config_matches_the_paper(bundled):
    name, cfg, sc = bundled
    assert isinstance(cfg, hsmc.ScenarioConfig)
    assert cfg == sc.config
    assert cfg.name == name
    # plant and reference (Section II.A, IV)
    assert cfg.plant.robot == "two_link_planar"
    assert cfg.plant.theta == [8.0, 8.0]
    assert cfg.plant.q0 == [2.0, 2.0] and cfg.plant.dq0 == [0.0, 0.0]
    ref = cfg.reference
    assert (ref.kind, ref.amplitude, ref.period, ref.wn) == ("square_prefilter", 1.0, 8.0, 2.0)
    # gains: lambda 2, Kd 15, K 15 (125 for Fig. 3), phi 0.7
    c = cfg.controller
    assert c.lam == 2.0 and c.kd == 15.0 and c.phi == 0.7
    assert c.k == (125.0 if name.startswith("fig3") else 15.0)
    assert c.boundary == "sat"
    expected_kind = {"fig2_smc": "smc"}.get(name, "hybrid" if "alg" in name else "adaptive_smc")
    assert c.kind == expected_kind
    if c.kind == "smc":
        assert c.theta_hat == [0.0, 0.0]
    else:
        assert c.gamma == (100.0 if name == "fig2_asmc_gamma100" else 10.0)
        assert c.theta_hat0 == [0.0, 0.0]
        assert c.lower == [-10.0, -10.0] and c.upper == [10.0, 10.0]
    if c.kind == "hybrid":
        assert c.supervisor.dwell == 0.03
        assert c.supervisor.algorithm == ("alg1" if name == "fig1_alg1" else "alg2")
        assert (c.candidates.kind, c.candidates.lower, c.candidates.upper, c.candidates.step) == \
            ("diagonal", -10.0, 10.0, 0.5)
        assert c.candidates.k == c.k and c.candidates.phi == 0.7
        assert c.criterion.kind == ("oracle" if name.endswith("oracle") else "measured")
    # timing and events
    assert (cfg.simulation.duration, cfg.simulation.dt, cfg.simulation.control_period) == (40.0, 0.001, 0.001)
    if name.startswith("fig3"):
        assert [(e.time, e.theta) for e in cfg.events] == [(12.0, [4.0, 4.0]), (30.0, [2.0, 2.0])]
    else:
        assert cfg.events == []
    for start, stop in cfg.metrics.windows.values():
        assert 0 <= start < stop <= cfg.simulation.duration


def test_bundled_config_components(bundled):
    name, cfg, sc = bundled
    comp = sc.components()
    np.testing.assert_array_equal(comp.theta, [8.0, 8.0])
    np.testing.assert_array_equal(comp.q0, [2.0, 2.0])
    assert comp.timing.n_samples == 40000 and comp.timing.substeps == 1
    assert comp.state_bound == 1000.0
    ctrl = comp.controller
    k = 125.0 if name.startswith("fig3") else 15.0
    if cfg.controller.kind == "hybrid":
        assert isinstance(ctrl, HybridSMC)
        fam = ctrl.candidates
        assert isinstance(fam, CandidateFamily)
        assert len(fam) == 41
        np.testing.assert_array_equal(fam.theta(37), (8.0, 8.0))
        np.testing.assert_array_equal(fam.theta(1), (-10.0, -10.0))
        np.testing.assert_array_equal(fam.theta(41), (10.0, 10.0))
        assert fam.index_of((8.0, 8.0)) == 37
        np.testing.assert_array_equal(fam.k, np.full((41, 2), k))
        np.testing.assert_array_equal(fam.phi, np.full((41, 2), 0.7))
        sup = ctrl.supervisor
        assert isinstance(sup, PreRouted if name == "fig1_alg1" else Instantaneous)
        assert sup.dwell == 0.03 and sup.dwell_steps(comp.timing.control_period) == 30
        assert isinstance(ctrl.criterion, OracleCriterion if name.endswith("oracle") else MeasuredCriterion)
        base = ctrl.base
    else:
        assert isinstance(ctrl, AdaptiveSMC)
        base = ctrl
    np.testing.assert_array_equal(base.lam, [2.0, 2.0])
    np.testing.assert_array_equal(base.kd, [15.0, 15.0])
    np.testing.assert_array_equal(base.k, [k, k])
    np.testing.assert_array_equal(base.phi, [0.7, 0.7])
    gamma = {"fig2_smc": 0.0, "fig2_asmc_gamma100": 100.0}.get(name, 10.0)
    np.testing.assert_array_equal(base.gamma, [gamma, gamma])
    np.testing.assert_array_equal(base.theta_hat0, [0.0, 0.0])
    if name.startswith("fig3"):
        assert comp.events == (ParameterJump(12.0, (4.0, 4.0)), ParameterJump(30.0, (2.0, 2.0)))
    else:
        assert comp.events == ()


def test_bundled_config_round_trips_through_with_overrides(bundled):
    name, cfg, sc = bundled
    assert sc.with_overrides({}).config == cfg
    assert hsmc.Scenario.from_dict(sc.to_dict()).config == cfg


def test_fig2_classical_gamma_is_ten_times_the_hybrid_one():
    hybrid = hsmc.load_config(CONFIG_DIR / "fig2_alg2.toml").controller.gamma
    classical = hsmc.load_config(CONFIG_DIR / "fig2_asmc_gamma100.toml").controller.gamma
    assert classical == 10 * hybrid == 100.0


@pytest.mark.parametrize("content, problem", [
    ("t,q1\n0,0\n1,1\n2,0\n3,1\n", "missing q2"),
    ("t,q1,q2\n0,0,0\n1,1,1\n", ">= 4 times"),
    ("t,q1,q2\n0,0,0\n2,1,1\n1,0,0\n3,1,1\n", "strictly increasing"),
    ("t,q1,q2\n0,0,0\n1,x,1\n2,0,0\n3,1,1\n", "not a numeric CSV"),
])
def test_sampled_reference_file_contents_are_validated(tmp_path, content, problem):
    (tmp_path / "ref.csv").write_text(content)
    data = {"reference": {"kind": "sampled", "file": "ref.csv"}, "controller": {"kind": "adaptive_smc"}}
    with pytest.raises(hsmc.ConfigError) as info:
        hsmc.Scenario.from_dict(data, base_dir=tmp_path)
    assert info.value.field == "reference.file"
    assert problem in info.value.problem
