"""Studies at scale, the small failures of issue #10: a sampled reference parsed once per
sweep (resumes too); overflowing references as bad input (exit 2, the field named, no
numpy warning); header-only and UTF-8-BOM CSVs; with_overrides indexing into lists and
taking numpy values; empty and reversed metric windows alike in rms and iae;
run(path="bogus")."""

import warnings

import numpy as np
import pytest

import hsmc
from hsmc import ConfigError, Scenario
from hsmc.paper.experiments import config_path
from hsmc.sim.references import SampledTrajectory
from hsmc.study import build as config_mod  # the sampled-reference cache lives in the builders
from hsmc.study.batch import run_batch
from hsmc.study.sweep import Axis, Sweep

from helpers import run_cli  # `hsmc ...` in this process, as a subprocess would report it


# ----------------------------------------------------------------------------- a sampled reference, parsed once

def _csv(path, rows=4001, period=4.0, bom=False, scale=1.0):
    t = np.linspace(0.0, period, rows)
    q = scale * np.column_stack([np.sin(t), 0.5 * np.cos(t)])
    text = "t,q1,q2\n" + "\n".join(f"{a:.9g},{b:.9g},{c:.9g}" for a, b, c in zip(t, q[:, 0], q[:, 1])) + "\n"
    path.write_text(text, encoding="utf-8-sig" if bom else "utf-8")
    return path


def _sampled_config(tmp_path, duration=2.0):
    """Fig. 2's adaptive SMC (no events) on a sampled reference file beside the config."""
    _csv(tmp_path / "ref.csv")
    text = config_path("fig2", "asmc").read_text().replace("duration = 40.0", f"duration = {duration}")
    start = text.index("[reference]")
    stop = text.index("[", start + 1)
    text = text[:start] + '[reference]\nkind = "sampled"\nfile = "ref.csv"\n\n' + text[stop:]
    cfg = tmp_path / "sampled.toml"
    cfg.write_text(text)
    return cfg


@pytest.fixture
def counted(monkeypatch):
    """Counts of CSV parses and of spline samplings, from a cold cache (a new process)."""
    counts = {"parse": 0, "sample": 0}
    parse, sample = config_mod._parse_sampled_csv, SampledTrajectory.sample

    def counting_parse(*a, **kw):
        counts["parse"] += 1
        return parse(*a, **kw)

    def counting_sample(self, t):
        counts["sample"] += 1
        return sample(self, t)

    monkeypatch.setattr(config_mod, "_parse_sampled_csv", counting_parse)
    monkeypatch.setattr(SampledTrajectory, "sample", counting_sample)
    config_mod._SAMPLED_CACHE.clear()
    yield counts
    config_mod._SAMPLED_CACHE.clear()


def test_a_sampled_reference_is_parsed_once_per_sweep_and_not_again_on_resume(tmp_path, counted):
    cfg = _sampled_config(tmp_path)
    sw = Sweep(Scenario.from_toml(cfg), [Axis("plant.theta", dist="uniform", params=(2.0, 9.0))], runs=8, seed=3)
    ck = tmp_path / "sweep.jsonl"
    res = run_batch(sw.points(), total=sw.total, checkpoint=ck, workers=2)
    assert res.statuses == ["ok"] * 8 and len({m["rms_error"] for m in res.metrics}) == 8
    # the base, the sweep's validation of 8 scenarios and their 8 runs: one parse, one sampling
    assert counted == {"parse": 1, "sample": 1}

    config_mod._SAMPLED_CACHE.clear()  # a new process resumes the finished sweep
    counted.update(parse=0, sample=0)
    sw2 = Sweep(Scenario.from_toml(cfg), sw.axes, runs=8, seed=3)
    again = run_batch(sw2.points(), total=sw2.total, checkpoint=ck, workers=2)
    assert again.resumed == 8 and again.metrics == res.metrics
    assert counted == {"parse": 1, "sample": 0}


def test_a_sampled_reference_file_that_changes_is_read_again(tmp_path, counted):
    cfg = _sampled_config(tmp_path)
    a = Scenario.from_toml(cfg).components().reference
    assert Scenario.from_toml(cfg).components().reference is a and counted["parse"] == 1
    _csv(tmp_path / "ref.csv", rows=3001, scale=0.5)  # another size, another modification time
    b = Scenario.from_toml(cfg).components().reference
    assert counted["parse"] == 2 and b is not a and b.t.size == 3001
    np.testing.assert_allclose(b.q, 0.5 * np.column_stack([np.sin(b.t), 0.5 * np.cos(b.t)]), atol=1e-8)
    with pytest.raises(ValueError):  # shared between scenarios: read-only
        b.q[0, 0] = 1.0


def test_a_header_only_csv_is_a_clear_error_without_a_numpy_warning(tmp_path):
    cfg = _sampled_config(tmp_path)
    (tmp_path / "ref.csv").write_text("t,q1,q2\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError) as info:
            Scenario.from_toml(cfg)
    assert info.value.field == "reference.file" and "no data rows" in info.value.problem
    proc = run_cli(["validate", cfg])
    assert proc.returncode == 2 and "Warning" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and "reference.file" in proc.stderr


def test_a_utf8_bom_csv_loads_like_the_same_file_without_it(tmp_path):
    cfg = _sampled_config(tmp_path)
    plain = Scenario.from_toml(cfg).run()
    _csv(tmp_path / "ref.csv", bom=True)
    assert (tmp_path / "ref.csv").read_bytes().startswith(b"\xef\xbb\xbft,q1,q2")
    config_mod._SAMPLED_CACHE.clear()
    bom = Scenario.from_toml(cfg).run()
    np.testing.assert_array_equal(bom.q_des, plain.q_des)
    np.testing.assert_array_equal(bom.q, plain.q)


# ----------------------------------------------------------------------------- overflowing inputs are bad input

OVERFLOWS = [
    ("wn", {"reference.wn": 1e300}, "reference.wn"),
    ("wn-1e160", {"reference.wn": 1e160}, "reference.wn"),
    ("amplitude", {"reference.amplitude": 1e300}, "reference.amplitude"),
    ("period", {"reference.period": 1e-310}, "reference.period"),
    ("initial", {"reference.initial": 1e300}, "reference.initial"),
    ("omega", {"reference": {"kind": "sinusoid", "omega": 1e300}}, "reference.omega"),
    ("omega-fast", {"reference": {"kind": "sinusoid", "omega": 1e100}}, "reference.omega"),
    ("q0", {"plant.q0": [1e300, 0.0]}, "plant.q0"),
    ("noise", {"simulation.noise.dq": 1e300}, "simulation.noise.dq"),
]


@pytest.mark.parametrize("override, field", [o[1:] for o in OVERFLOWS], ids=[o[0] for o in OVERFLOWS])
def test_overflowing_values_are_a_config_error_naming_the_field(override, field):
    base = Scenario.from_toml(config_path("fig3", "alg2"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning on the way
        with pytest.raises(ConfigError) as info:
            base.with_overrides(override)
    assert info.value.field == field, info.value


def test_sane_neighbours_of_those_values_still_run():
    base = Scenario.from_toml(config_path("fig2", "asmc")).with_overrides({"simulation.duration": 2.0})
    for override in ({"reference.wn": 1e3}, {"reference": {"kind": "sinusoid", "omega": 50.0}},
                     {"reference.amplitude": 3.0}, {"simulation.noise.q": 1e-3}):
        assert not base.with_overrides(override).run().diverged


def test_cli_run_with_a_reference_bandwidth_of_1e300_exits_2_naming_the_field(tmp_path):
    text = config_path("fig3", "alg2").read_text().replace("wn = 2.0", "wn = 1e300")
    cfg = tmp_path / "wn.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    proc = run_cli(["run", cfg, "--out", out])
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "reference.wn" in lines[0] and "overflows" in lines[0]
    assert "Warning" not in proc.stderr and "diverged" not in proc.stderr and not out.exists()


# ----------------------------------------------------------------------------- with_overrides

@pytest.fixture(scope="module")
def fig3():
    return Scenario.from_toml(config_path("fig3", "alg2"))


def test_overrides_index_into_lists(fig3):
    sc = fig3.with_overrides({"plant.theta.0": 1, "events.1.time": 20.0, "events.0.theta.1": 5.0})
    assert sc.config.plant.theta == [1.0, 8.0]
    assert sc.config.events[1].time == 20.0 and sc.config.events[0].theta == [4.0, 5.0]
    assert sc.with_overrides({"plant.theta.1": 3.0}).config.plant.theta == [1.0, 3.0]


@pytest.mark.parametrize("key, part", [("plant.theta.2", "out of range"), ("plant.theta.x", "index it with a number"),
                                       ("plant.robot.0", "not a table or a list"), ("plant.mass", "no such key"),
                                       ("events.5.time", "out of range"), ("plant..theta", "dotted config path")])
def test_bad_override_keys_are_config_errors_naming_the_key(fig3, key, part):
    with pytest.raises(ConfigError) as info:
        fig3.with_overrides({key: 1.0})
    assert info.value.field == key and part in info.value.problem


def test_numpy_values_tuples_and_numpy_scalars_are_accepted(fig3):
    q = 2.0 ** -10  # exact in float32 too
    want = fig3.with_overrides({"plant.theta": [4.0, 5.0], "simulation.noise.seed": 3, "simulation.noise.q": q,
                                "controller.candidates": {"kind": "list", "thetas": [[1.0, 2.0], [3.0, 4.0]]}})
    for theta, seed, noise, thetas in (
            (np.array([4.0, 5.0]), np.int64(3), np.float64(q), np.array([[1.0, 2.0], [3.0, 4.0]])),
            ((4.0, 5.0), np.int32(3), np.float32(q), ((1.0, 2.0), (3.0, 4.0))),
            ([np.float64(4.0), np.int64(5)], np.uint8(3), np.array(q), [np.array([1.0, 2.0]), (3, 4)])):
        got = fig3.with_overrides({"plant.theta": theta, "simulation.noise.seed": seed, "simulation.noise.q": noise,
                                   "controller.candidates": {"kind": "list", "thetas": thetas}})
        assert got.to_dict() == want.to_dict()
    assert fig3.with_overrides({"plant.theta.0": np.float64(2.5)}).config.plant.theta == [2.5, 8.0]


def test_a_bool_is_still_not_a_number(fig3):
    with pytest.raises(ConfigError) as info:
        fig3.with_overrides({"plant.theta": np.array([True, False])})
    assert info.value.field.startswith("plant.theta")


# ----------------------------------------------------------------------------- metric windows

@pytest.fixture(scope="module")
def short_run():
    return Scenario.from_toml(config_path("fig2", "asmc")).with_overrides({"simulation.duration": 2.0}).run()


@pytest.mark.parametrize("start, stop", [(3.0, 4.0), (2.0, 5.0), (1.0, 1.0), (50.0, np.inf)])
def test_an_empty_window_is_nan_in_rms_and_iae_alike(short_run, start, stop):
    assert np.isnan(hsmc.rms(short_run, start, stop)) and np.isnan(hsmc.iae(short_run, start, stop))
    w = hsmc.compute_metrics(short_run, windows={"w": (start, stop)})["windows"]["w"]
    assert np.isnan(w["rms_error"]) and np.isnan(w["iae"]) and np.isnan(w["peak_error"])


@pytest.mark.parametrize("start, stop", [(1.5, 0.5), (np.inf, 1.0), (np.nan, 1.0)])
def test_a_reversed_window_is_a_value_error_in_rms_and_iae_alike(short_run, start, stop):
    for fn in (hsmc.rms, hsmc.iae):
        with pytest.raises(ValueError, match="start <= stop"):
            fn(short_run, start, stop)


def test_a_window_inside_the_run_is_measured(short_run):
    assert hsmc.rms(short_run, 0.5, 1.5) > 0 and hsmc.iae(short_run, 0.5, 1.5) > 0
    assert hsmc.iae(short_run, 0.0, np.inf) == pytest.approx(np.abs(short_run.e).sum() * short_run.period)


def test_run_with_a_bogus_path_is_a_clear_error(fig3):
    with pytest.raises(ValueError, match="unknown simulation path 'bogus'; expected one of auto, fast, general"):
        fig3.run(path="bogus")
