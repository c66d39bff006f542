"""The gain design of Section II.A (``hsmc.study.design``, ``hsmc design``).

* the bound is a search: the local search improves on pure sampling, and doubling the samples
  hardly raises it; no dense grid of the closed-form Δβ of eq. (4) beats it;
* the worst state it reports attains the reported K_min, with Δβ = (M̂ − M) q̈r + (Ĉ − C) q̇r
  computed here from eq. (4) (not from the library's regressor);
* K_min(N) falls as 1/(N − 1), as Δβ linear in θ − θ_i and cells of half-width
  (upper − lower)/(2 (N − 1)) give, on the paper's arm and for the UR5's payload;
* the runs: each design at its K_min tracks, at K_min / 4 worse, except where the boundary
  layer's sampled-data loop gain exceeds 2 (classical SMC after Fig. 3's jumps), which a
  4x faster control loop undoes;
* bad input: one line naming the field (ConfigError, exit 2); a design that makes no
  sense for the scenario is refused with the reason.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hsmc
from hsmc.study import design as D
from hsmc.study.config import ConfigError

CONFIGS = Path(hsmc.__file__).parent / "configs"
PAPER = CONFIGS / "design" / "paper.toml"


def _paper(**settings) -> D.Design:
    """The paper's design (configs/design/paper.toml), with a small search for the tests and
    the scenario shortened to its first 16 s (theta = (8, 8); no jumps) unless ``scenario`` is given."""
    base = D.load_design(PAPER)
    sc = settings.pop("scenario", None) or base.scenario.with_overrides(
        {"simulation.duration": 16.0, "events": [], "metrics.windows": {}})
    s = dict(samples=500, starts=2, counts=[1, 5, 41], horizon=16.0)
    s.update(settings)
    return D.resolve(sc, base.settings.model_copy(update=s), "test")


@pytest.fixture(scope="module")
def paper():
    design = _paper()
    return design, D.compute(design)


# ----------------------------------------------------------------------------- eq. (4) written out here

def _mass(q2, th):
    c = np.cos(q2)
    return np.array([[th[0] + 2 * th[1] + 2 * th[1] * c, th[1] * (1 + c)], [th[1] * (1 + c), th[1]]])


def _coriolis(q2, dq, th):
    h = th[1] * np.sin(q2)  # the Christoffel form of docs/method.md §1
    return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])


def _delta_beta(state, theta, theta_hat):
    """Δβ = (M̂ − M) q̈r + (Ĉ − C) q̇r (Section II; ΔG = 0 in the horizontal plane)."""
    q2, dq = state["q"][1], np.asarray(state["dq"])
    dm = _mass(q2, theta_hat) - _mass(q2, theta)
    dc = _coriolis(q2, dq, theta_hat) - _coriolis(q2, dq, theta)
    return dm @ np.asarray(state["ddqr"]) + dc @ np.asarray(state["dqr"])


def _diagonal_rows(q2, dq1, dq2, v1, v2, a1, a2):
    """Y_j1 + Y_j2 of eq. (4), vectorised: Δβ_j = (Y_j1 + Y_j2)(v_hat - v) on the diagonal."""
    c, s = np.cos(q2), np.sin(q2)
    y1 = a1 + (2 + 2 * c) * a1 + (1 + c) * a2 - s * (dq2 * v1 + (dq1 + dq2) * v2)
    y2 = (1 + c) * a1 + a2 + s * dq1 * v1
    return np.abs(y1), np.abs(y2)


# ----------------------------------------------------------------------------- the bound

def test_the_worst_state_attains_k_min_with_the_closed_form_delta_beta(paper):
    design, res = paper
    for entry in [res["classical"], *res["hybrid"]]:
        w = entry["worst"]
        db = _delta_beta(w, np.asarray(w["theta"]), np.asarray(w["theta_hat"]))
        assert abs(db[w["joint"] - 1]) == pytest.approx(entry["k"], rel=1e-9)
        assert np.all(np.abs(w["e"]) <= np.asarray(res["assumptions"]["e_max"]) + 1e-12)
        # the worst theta lies in Omega, on its diagonal (the paper's family)
        assert w["theta"][0] == w["theta"][1] and -10 - 1e-12 <= w["theta"][0] <= 10 + 1e-12


def test_the_local_search_improves_on_sampling_and_more_samples_hardly_raise_it():
    found = {}
    for samples, starts in ((500, 0), (500, 2), (1000, 2)):
        design = _paper(samples=samples, starts=starts, counts=[1])
        smp = D.draw(design, D.Region.of(design, "reaching"), np.random.default_rng(0))
        found[samples, starts] = D.design_entry(design, smp, [D.classical_cell(design)], {"design": "classical"})
    pure, searched, doubled = found[500, 0], found[500, 2], found[1000, 2]
    assert pure["k_min"] == pure["sampled_k_min"]  # starts = 0: sampling alone
    assert searched["sampled_k_min"] == pure["sampled_k_min"]  # the same samples
    gain = np.array(searched["k_min"]) / np.array(pure["k_min"])
    assert np.all(gain >= 1) and gain.max() > 1.2, gain  # measured: joint 2 from 1034 to 1442 (+39 %)
    assert np.all(np.array(doubled["k_min"]) <= np.array(searched["k_min"]) * 1.01)


def test_no_dense_grid_of_the_closed_form_beats_the_design(paper):
    """The largest |Δβ_j| over the region's reference samples x a 5^4 grid of (e, S), Δβ from
    eq. (4) written out here: the design's K_min is at least that (measured: 2247.4 and 1441.8
    against the grid's 2247.4, a vertex of the grid, and 1417.1; sampling alone gives 2229.3)."""
    design, res = paper
    region = D.Region.of(design, "reaching")
    grid = np.array(np.meshgrid(*[np.linspace(-1, 1, 5)] * 4, indexing="ij")).reshape(4, -1).T
    best = np.zeros(2)
    for k0 in range(0, region.rows, 2000):
        k = np.arange(k0, min(k0 + 2000, region.rows))
        kk, gg = np.repeat(k, len(grid)), np.tile(grid, (len(k), 1))
        st = region.states(kk, gg)
        rows = _diagonal_rows(st["q"][:, 1], *st["dq"].T, *st["dqr"].T, *st["ddqr"].T)
        best = np.maximum(best, [r.max() for r in rows])
    dense = best * 10.0  # the classical design: theta_hat = 0, |v| <= 10 on the diagonal
    assert np.all(np.array(res["classical"]["k_min"]) >= dense * (1 - 1e-9)), (res["classical"]["k_min"], dense)


def test_k_min_falls_as_one_over_n_minus_one(paper):
    design, res = paper
    k1 = np.array(res["hybrid"][0]["k_min"])
    assert res["hybrid"][0]["counts"] == 1
    np.testing.assert_allclose(res["classical"]["k_min"], k1, rtol=1e-9)  # theta_hat0 = 0 is the centre
    previous = np.inf
    for entry in res["hybrid"]:
        n = entry["counts"]
        np.testing.assert_allclose(entry["k_min"], k1 / max(n - 1, 1), rtol=1e-6)
        assert entry["k"] <= previous
        previous = entry["k"]
        # the analytic value: half a step times |Y_j1 + Y_j2| at the worst state (eq. 4)
        w = entry["worst"]
        y = _diagonal_rows(w["q"][1], *w["dq"], *w["dqr"], *w["ddqr"])[w["joint"] - 1]
        assert entry["k"] == pytest.approx(10.0 / max(n - 1, 1) * y, rel=1e-9)
        assert sum(c["count"] for c in entry["cells"]) == n
    assert res["scaling"]["rows"][-1]["ratio_to_1_over_n_minus_1"] == pytest.approx(1.0, abs=1e-6)


def test_the_ur5_payload_design_over_the_mass_range():
    base = D.load_design(CONFIGS / "design" / "ur5.toml")
    design = D.resolve(base.scenario, base.settings.model_copy(update=dict(samples=200, starts=1, counts=[1, 5],
                                                                           horizon=2.0)), "test")
    res = D.compute(design)
    assert (res["n"], res["p"], res["assumptions"]["family"]) == (6, 1, "grid")
    k1 = np.array(res["hybrid"][0]["k_min"])
    # theta_hat0 = 0 kg at the edge of Omega = [0, 5] kg against the centre 2.5 kg: twice the mass error
    np.testing.assert_allclose(res["classical"]["k_min"], 2 * k1, rtol=1e-6)
    np.testing.assert_allclose(res["hybrid"][1]["k_min"], k1 / 4, rtol=1e-6)
    assert k1[1] > 1.0 and k1[5] < 1e-9 * k1[1]  # the shoulder lifts the payload; the last wrist joint's axis
    # goes through it (com = (0, 0, 0.05) in tool0)


# ----------------------------------------------------------------------------- the runs

def _run(design, res, which, factor):
    entry = res["classical"] if which == "classical" else next(e for e in res["hybrid"] if e["counts"] == which)
    sc = D.run_scenario(design, entry, factor)
    traj = sc.run(raise_on_divergence=False)
    k = factor * np.asarray(entry["k_min"])
    return D.rms(traj, 2.0), D.check_run(design, D.Region.of(design, "reaching"), traj, k, D._kd(sc)), traj


def test_each_design_tracks_at_its_k_min_and_worse_at_a_quarter(paper):
    """θ = (8, 8), 16 s: classical SMC and the hybrid design of the paper's 41 candidates
    (measured: RMS after 2 s 0.0067 against 0.019, and 0.0074 against 0.0093 rad)."""
    design, res = paper
    for which in ("classical", 41):
        full, check, traj = _run(design, res, which, 1.0)
        quarter, _, _ = _run(design, res, which, 0.25)
        assert traj.status == "ok" and check["inside_region"] == 1.0
        assert full < 0.01 and quarter > 1.2 * full, (which, full, quarter)
    assert check["bound_held"] < 1.0  # the hybrid's mismatch exceeds its small K until it identifies
    records = D.run_designs(design, {**res, "hybrid": res["hybrid"][:1]})
    assert [r["label"] for r in records] == ["classical_x1", "classical_x0.25", "hybrid_N1_x1", "hybrid_N1_x0.25"]
    assert all(r["tracks"] for r in records)


def test_classical_k_min_after_the_jumps_needs_a_faster_loop(paper):
    """Fig. 3's jumps to θ = (2, 2): at 1 ms the boundary layer's loop gain T λ_max(M⁻¹(Kd + K/φ))
    is about 6.5 at K_min, S chatters across the layer and K_min / 4 tracks better (measured:
    0.048 against 0.012 rad); with a 0.25 ms loop (gain about 1.6) K_min is better again."""
    _, res = paper  # the bound does not depend on the jumps (X does not depend on θ) nor on the loop's rate
    base = D.load_design(PAPER)
    out = {}
    for period in (0.001, 0.00025):
        sc = base.scenario.with_overrides({"simulation.dt": period, "simulation.control_period": period})
        design = D.resolve(sc, base.settings)
        out[period] = [_run(design, res, "classical", f)[:2] for f in (1.0, 0.25)]
    (slow_full, slow_check), (slow_quarter, _) = out[0.001]
    (fast_full, fast_check), (fast_quarter, _) = out[0.00025]
    assert slow_check["layer_loop_gain"] > 2 and slow_full > 2 * slow_quarter
    assert fast_check["layer_loop_gain"] < 2 and fast_full < slow_full / 2 and fast_full < fast_quarter


def test_the_run_scenarios_carry_the_design_gain_and_candidates():
    """An smc config with design.lower/upper: classical SMC at K with θ̂ fixed, and a hybrid
    controller built from its gains with the grid of N^2 candidates; the UR5's scaled gains are
    per unit of M_jj(q0; θ̂0), so the N m of the design come out."""
    sc = hsmc.Scenario.from_toml(CONFIGS / "fig2_smc.toml")
    design = D.resolve(sc, D.DesignConfig(lower=-10.0, upper=10.0))
    assert design.family == "grid"
    classical = D.run_scenario(design, {"design": "classical", "counts": None, "k_min": [300.0, 200.0]}, 0.5)
    c = classical.config.controller
    assert (c.kind, c.k, c.theta_hat) == ("smc", [150.0, 100.0], [0.0, 0.0])
    hybrid = D.run_scenario(design, {"design": "hybrid", "counts": 5, "k_min": [8.0, 4.0]}, 1.0)
    ctl = hybrid.components().controller
    assert hybrid.config.controller.kind == "hybrid" and len(ctl.candidates) == 25
    np.testing.assert_array_equal(ctl.candidates.k, np.tile([8.0, 4.0], (25, 1)))
    ur5 = D.load_design(CONFIGS / "design" / "ur5.toml")
    run = D.run_scenario(ur5, {"design": "hybrid", "counts": 3, "k_min": [1.0] * 6}, 1.0).components().controller
    np.testing.assert_allclose(run.candidates.k[0], np.ones(6), rtol=1e-12)
    np.testing.assert_allclose(run.candidates.thetas[:, 0], [0.0, 2.5, 5.0])


# ----------------------------------------------------------------------------- bad input, refusals, the CLI

def _write(tmp_path, text, name="d.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("table, field", [
    ("samples = 0", "design.samples"),
    ("counts = []", "design.counts"),
    ("counts = [5, 5]", "design.counts"),
    ("initial_error = -1.0", "design.initial_error"),
    ("initial_rate = [1.0, 2.0, 3.0]", "design.initial_rate"),
    ("region = \"somewhere\"", "design.region"),
    ("lower = 5.0\nupper = 1.0", "design.lower"),
    ("horizon = 0.001", "design.horizon"),
    ("gain_factors = [0.0]", "design.gain_factors[0]"),
    ("colour = 1", "design.colour"),
])
def test_bad_design_values_name_the_field(tmp_path, table, field):
    path = _write(tmp_path, f"scenario = \"{CONFIGS / 'fig3_alg2.toml'}\"\n[design]\n{table}\n")
    with pytest.raises(ConfigError) as info:
        D.load_design(path)
    assert info.value.field == field, str(info.value)


def test_designs_that_make_no_sense_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ConfigError, match="design.lower: the smc controller has no Omega"):
        D.load_design(_write(tmp_path, f"scenario = \"{CONFIGS / 'fig2_smc.toml'}\"\n"))
    with pytest.raises(ConfigError, match="'list' family has no number of candidates"):
        sc = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml").with_overrides(
            {"controller.candidates.kind": "list", "controller.candidates.thetas": [[8.0, 8.0]]})
        D.resolve(sc, D.DesignConfig())
    with pytest.raises(ConfigError, match="computed_torque uses the true theta"):
        D.resolve(hsmc.Scenario.from_dict({"controller": {"kind": "computed_torque"}}), D.DesignConfig())
    # a UR5 payload of mass and centre of mass (p = 4): 81^4 candidates
    data = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml").to_dict()
    data["plant"].update(payload={"frame": "tool0", "parameters": "mass_com"}, theta=[0.0] * 4)
    data["controller"].update(lower=[0.0, -0.5, -0.5, -0.5], upper=[5.0, 0.5, 0.5, 0.5], theta_hat0=[0.0] * 4,
                              candidates={"kind": "grid", "lower": [0.0, -0.5, -0.5, -0.5],
                                          "upper": [5.0, 0.5, 0.5, 0.5], "step": [5.0, 0.5, 0.5, 0.5]})
    data["events"] = []
    with pytest.raises(ConfigError, match=r"design.counts: 81 per parameter is 81\^4 = 4.3e\+07 candidates"):
        D.resolve(hsmc.Scenario.from_dict(data), D.DesignConfig())


def _cli(*args, cwd=None):
    import os

    from helpers import run_cli  # `hsmc ARGS` in this process, as a subprocess would report it
    env = dict(os.environ, COLUMNS="80", NO_COLOR="1")
    return run_cli(args, timeout=600, cwd=cwd, env=env)


def test_cli_design_writes_its_outputs(tmp_path):
    scenario = hsmc.Scenario.from_toml(CONFIGS / "fig2_alg2.toml").to_dict()  # 40 s, theta = (8, 8)
    path = _write(tmp_path, f"scenario = \"{CONFIGS / 'fig2_alg2.toml'}\"\n[design]\ninitial_error = 2.0\n"
                            "initial_rate = 2.0\nsamples = 200\nstarts = 1\ncounts = [1, 41]\nhorizon = 8.0\n")
    out = tmp_path / "out"
    proc = _cli("design", path, "--out", out)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "design.json").read_text())
    assert result["scenario"] == scenario["name"] and [e["counts"] for e in result["hybrid"]] == [1, 41]
    assert result["paper"]["k"] == 771.1321 and set(result["paper"]["ours"]) == {"initial", "reaching"}
    assert len(result["runs"]) == 3 and (out / "runs" / "hybrid_N41_x1" / "metrics.json").is_file()
    header, *rows = (out / "design.csv").read_text().splitlines()
    assert header.startswith("design,counts,candidates,k_min,sampled_k_min,k_min1,k_min2") and len(rows) == 3
    assert (out / "design.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "K_min" in proc.stdout and "771.132" in proc.stdout


def test_cli_design_bad_input_is_one_line_exit_2(tmp_path):
    path = _write(tmp_path, f"scenario = \"{CONFIGS / 'fig3_alg2.toml'}\"\n[design]\nstarts = -1\n")
    proc = _cli("design", path, "--out", tmp_path / "out")
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1 and "design.starts" in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()
