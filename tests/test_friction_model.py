"""Friction in the model (models.friction_model, control._step contracts 1b and 2b).

The paper's arm carries the mechanism tests (its loop is warm in CI); the UR5 target of
issue 16 (residual friction, 500 Hz, a delay, 2^18 encoders, a filtered difference) is in
test_ur5_with_friction_in_the_model (slow).
"""

import numpy as np
import pytest

from hsmc import ConfigError, JointFrictionModel, TwoLinkPlanar
from hsmc.paper.experiments import paper_scenario
from hsmc.units import parameter_units

RNG = np.random.default_rng(3)


class _PythonArm(TwoLinkPlanar):
    """The paper's arm without a compiled form: the general path's Python robot."""

    def compiled(self):
        return None


def _theta(m, tail):
    return m.pad(np.array([8.0, 8.0]), tail)


def test_regressor_is_the_dynamics_with_friction():
    """Y(q, q̇, q̇, q̈) theta = M q̈ + C q̇ + g + F_v q̇ + F_c tanh(q̇/eps); M, C, g are the
    rigid body's; forward dynamics inverts it; the filter regressors split it the same way."""
    m = JointFrictionModel(TwoLinkPlanar(), epsilon=0.05)
    assert (m.n, m.p, m.friction_layout) == (2, 6, (2, True, True, 0.05))
    th = _theta(m, [1.5, 0.4, 0.8, 0.3])
    q, dq, ddq = RNG.normal(size=(3, 2))
    base = TwoLinkPlanar()
    fric = np.array([1.5, 0.4]) * dq + np.array([0.8, 0.3]) * np.tanh(dq / 0.05)
    tau = base.inverse_dynamics(q, dq, ddq, th[:2]) + fric
    np.testing.assert_allclose(m.regressor(q, dq, dq, ddq) @ th, tau, rtol=1e-12)
    np.testing.assert_allclose(m.inverse_dynamics(q, dq, ddq, th), tau, rtol=1e-12)
    np.testing.assert_allclose(m.forward_dynamics(q, dq, tau, th), ddq, rtol=1e-10)
    np.testing.assert_array_equal(m.mass_matrix(q, th), base.mass_matrix(q, th[:2]))
    np.testing.assert_array_equal(m.coriolis_matrix(q, dq, th), base.coriolis_matrix(q, dq, th[:2]))
    w1, w2 = m.filter_regressors(q, dq)
    np.testing.assert_array_equal(w1[:, 2:], 0.0)  # friction is no momentum
    np.testing.assert_allclose(w2 @ th - base.filter_regressors(q, dq)[1] @ th[:2], fric, rtol=1e-12)
    assert m.param_names[2:] == ["joint1_Fv", "joint2_Fv", "joint1_Fc", "joint2_Fc"]
    assert parameter_units(m) == ["kg·m²"] * 2 + ["N·m·s/rad"] * 2 + ["N·m"] * 2
    with pytest.raises(ValueError, match="friction coefficients must be finite and >= 0"):
        m.validate_theta(_theta(m, [-1.0, 0, 0, 0]))


def _fig3_friction(modelled=True, criterion="measured", algorithm="alg2", **model):
    """Fig. 3 with Coulomb and viscous friction in the plant and, if ``modelled``, in the model."""
    over = {"simulation.duration": 8.0, "events": [{"time": 4.0, "theta": [4.0, 4.0]}],
            "plant.friction": {"viscous": [2.0, 1.0], "coulomb": [3.0, 1.5], "epsilon": 0.05}}
    if modelled:
        over["controller.friction"] = {"epsilon": 0.05, "viscous_max": 5.0, "coulomb_max": 5.0, **model}
    if criterion == "oracle":
        over["controller.criterion"] = {"kind": "oracle"}
    if algorithm == "alg1":
        over["controller.supervisor"] = {"algorithm": "alg1", "dwell": 0.03}
    return paper_scenario("fig3", "alg2").with_overrides(over)


def test_compiled_friction_columns_are_the_models_python_ones():
    """The compiled control sample's friction columns (_step.model_friction) give the same run
    as the general path with a Python robot, whose columns come from JointFrictionModel's
    methods: to 1e-9 with resets, adaptation and the measured criterion."""
    sc = _fig3_friction()
    comp = sc.components()
    assert comp.robot is comp.controller.model and comp.robot.p == 6
    fast = sc.run(path="fast")
    py_model = JointFrictionModel(_PythonArm(), epsilon=0.05)
    ctrl = comp.controller
    py_ctrl = type(ctrl)(type(ctrl.base)(py_model, **{f: getattr(ctrl.base, f) for f in (
        "lam", "kd", "k", "phi", "boundary", "tau_max", "gamma", "theta_hat0", "lower", "upper", "delta")}),
        ctrl.candidates, ctrl.supervisor, ctrl.criterion, adapt=ctrl.adapt)
    slow = sc.with_components(robot=py_model, controller=py_ctrl).run(path="general")
    assert slow.path == "general" and len(fast.switches) > 0
    np.testing.assert_allclose(slow.q, fast.q, atol=1e-9)
    np.testing.assert_allclose(slow.theta_hat, fast.theta_hat, atol=1e-9)
    assert [s.target for s in slow.switches] == [s.target for s in fast.switches]


@pytest.mark.parametrize("criterion, algorithm", [("oracle", "alg2"), ("measured", "alg1")])
def test_without_ranking_by_data_a_reset_keeps_the_friction_estimate(criterion, algorithm):
    """Contract 2b with the oracle or Algorithm 1 (no candidate ranked by the monitor's data):
    at every switch the payload entries jump to the candidate's, the friction entries move only
    by one period's adaptation (a full reset would put them back at their initial 0)."""
    sc = _fig3_friction(criterion=criterion, algorithm=algorithm)
    tr = sc.run()
    thetas = sc.components().controller.thetas
    assert len(tr.switches) >= 1
    kept = 0.0
    for sw in tr.switches:
        k = int(round(sw.t / tr.period))
        before, after = tr.theta_hat[k - 1], tr.theta_hat[k]
        np.testing.assert_allclose(after[:2], thetas[sw.target][:2], atol=1e-12)  # the candidate's payload
        assert np.abs(after[2:] - before[2:]).max() < 0.05, (sw, before, after)
        kept = max(kept, np.abs(after[2:]).max())
    assert kept > 0.1, kept  # the friction estimate had moved away from its initial 0 and was kept


def test_a_candidate_is_its_payload_with_the_friction_its_data_prefer():
    """_laws.candidate_into: f* minimises J(a_i, f) + mu |f - f_hat|^2 (then clipped to Omega);
    with keep = p the candidate as it is."""
    from hsmc.control import _laws as L
    p, keep, mu = 5, 2, 0.01
    a = RNG.normal(size=(8, p))
    rmat, bvec = a.T @ a, a.T @ RNG.normal(size=8)
    thetas = RNG.normal(size=(3, p))
    th_hat = RNG.normal(size=p)
    lo, hi = np.full(p, -1e9), np.full(p, 1e9)
    scratch = np.zeros((p, p)), np.zeros((p, p)), np.zeros(p)
    out = np.zeros(p)
    L.candidate_into(thetas, 1, th_hat, keep, rmat, bvec, mu, lo, hi, *scratch, out)
    np.testing.assert_array_equal(out[:keep], thetas[1, :keep])
    grad = 2 * (rmat @ out - bvec)[keep:] + 2 * mu * (out[keep:] - th_hat[keep:])
    np.testing.assert_allclose(grad, 0.0, atol=1e-10)
    hi2 = hi.copy()
    hi2[keep:] = out[keep:].min() - 0.1
    L.candidate_into(thetas, 1, th_hat, keep, rmat, bvec, mu, lo, hi2, *scratch, out)
    np.testing.assert_array_equal(out[keep:], hi2[keep:])  # clipped to Omega
    L.candidate_into(thetas, 2, th_hat, p, rmat, bvec, mu, lo, hi, *scratch, out)
    np.testing.assert_array_equal(out, thetas[2])


def test_friction_in_the_model_removes_the_payload_bias():
    """With friction in the plant, a model without it explains friction as payload; with it the
    payload and the friction are identified before the jump (3-4 s, plant (8, 8), F_v = (2, 1),
    F_c = (3, 1.5)), and after the jump (7-8 s, plant (4, 4)) the payload's bias is under half
    as large.  Measured: (8.003, 7.997) and (2.01, 0.99, 2.99, 1.52) against (7.83, 7.44)
    without; after the jump (3.94, 3.57) against (4.26, 2.95)."""
    est = {}
    for name, sc in (("without", _fig3_friction(modelled=False)), ("with", _fig3_friction())):
        tr = sc.run()
        est[name] = [tr.theta_hat[(tr.t > a) & (tr.t < a + 1.0)].mean(axis=0) for a in (3.0, 7.0)]
    (w0, w1), (f0, f1) = est["without"], est["with"]
    assert np.abs(f0[:2] - 8.0).max() < 0.05, f0
    np.testing.assert_allclose(f0[2:], [2.0, 1.0, 3.0, 1.5], rtol=0.05)
    assert np.abs(w0 - 8.0).max() > 0.3, w0
    assert np.abs(f1[:2] - 4.0).max() < 0.5 * np.abs(w1 - 4.0).max(), (f1, w1)


def test_warnings_and_the_robot_interfaces_take_the_payloads_entries():
    """The gain warnings design for the rigid body (a list Omega of the payload's length), the
    nominal theta has the friction entries (deploy's gravity compensation), the design and the
    rehearsal refuse friction in the model in one line."""
    sc = _fig3_friction()
    assert isinstance(sc.warnings(), list)
    m = sc.components().controller.model
    np.testing.assert_array_equal(JointFrictionModel(TwoLinkPlanar()).nominal_theta(), np.zeros(6))
    assert m.p == 6
    from hsmc.deploy.rehearsal import prepare
    with pytest.raises(ValueError, match="^controller.friction: not rehearsed"):
        prepare(sc)
    from hsmc.study.design import resolve, DesignConfig
    with pytest.raises(ConfigError, match="controller.friction"):
        resolve(sc, DesignConfig())


@pytest.mark.parametrize("key, value, field", [
    ("gamma", [1.0, 2.0, 3.0], "controller.gamma"),
    ("terms", "viscous", "controller.friction.coulomb_max"),
    ("viscous_max", 0.0, "controller.friction.viscous_max"),
    ("coulomb0", 9.0, "controller.friction.coulomb0"),
    ("epsilon", 0.0, "controller.friction.epsilon"),
    ("gamma_coulomb", [1.0, -1.0], "controller.friction.gamma_coulomb"),
    ("viscous_max", [1.0, 2.0, 3.0], "controller.friction.viscous_max"),
    ("terms", "stiction", "controller.friction.terms"),
])
def test_bad_friction_model_names_the_field(key, value, field):
    with pytest.raises(ConfigError) as err:
        if key == "gamma":  # a controller field of the payload's length
            paper_scenario("fig3", "alg2").with_overrides({"controller.gamma": value, "controller.friction": {}})
        elif key == "terms" and value == "viscous":  # a field of a term the model does not have
            _fig3_friction(terms="viscous", coulomb_max=2.0).components()
        else:
            _fig3_friction(**{key: value}).components()
    assert str(err.value).startswith(field), str(err.value)


def test_compiled_path_refuses_a_plant_with_friction_entries():
    """The compiled plant has no friction of its own (contract 4): nonzero friction entries in
    the plant's theta run on the general path, with the model's own forward dynamics."""
    from hsmc.sim.compiled import unsupported_reason
    sc = _fig3_friction()
    comp = sc.components()
    assert unsupported_reason(comp) is None
    import dataclasses
    hot = dataclasses.replace(comp, theta=comp.robot.pad([8.0, 8.0], [0.0, 0.0, 1.0, 0.0]))
    assert "friction entries other than 0" in unsupported_reason(hot)


def test_ur5_target_with_friction_in_the_model():
    """Issue 16's UR5 target (residual friction, 500 Hz, a one-period delay, 2^18 encoders, the
    50 Hz filtered difference), measured: without friction in the model the estimate is 3.51 /
    1.19 kg for 3 / 1 kg and both controllers track to 0.1 rad; with it 3.03 / 1.01 kg, the
    hybrid 1.27e-3 / 7.2e-4 rad against adaptive SMC's 2.82e-3 / 2.53e-3 with the same
    parameterisation (2.2x / 3.5x: the issue's 5x is not met), re-identifying in 0.65 s / 0.21 s."""
    from hsmc import Scenario
    target = ["simulation.control_period=0.002", "simulation.dt=0.0005", "plant.timing.delay=1",
              "plant.sensors.encoder_counts=262144", "plant.sensors.velocity=difference",
              "plant.sensors.velocity_cutoff=50.0", "plant.friction.preset=ur_residual"]
    out = {}
    for name, extra in (("without", []), ("with", ["controller.friction.epsilon=0.05"])):
        sc = Scenario.from_toml("src/hsmc/configs/ur5_payload.toml", settings=target + extra)
        for ctrl, s in (("hybrid", sc), ("asmc", sc.baseline())):
            tr = s.run()
            w = s.metrics(tr)["windows"]
            est = [tr.theta_hat[int(round(t / tr.period)) - 1, 0] for t in (12.0, 20.0)]
            out[name, ctrl] = (w["after_pickup"]["rms_error"], w["after_drop"]["rms_error"], est)
    assert out["without", "hybrid"][2][0] > 3.3 and out["without", "hybrid"][0] > 0.05
    h, a = out["with", "hybrid"], out["with", "asmc"]
    np.testing.assert_allclose(h[2], [3.0, 1.0], atol=0.05)
    assert h[0] < 0.003 and h[1] < 0.002, h
    assert a[0] / h[0] > 1.8 and a[1] / h[1] > 2.5, (h, a)


@pytest.mark.parametrize("arm,shipped_slow", [("ur5", 0), ("panda", 1)])
def test_the_realarm_configs_re_identify_within_half_a_second(arm, shipped_slow):
    """configs/{ur5,panda}_payload_realarm.toml: issue 16's target conditions in the plant, friction
    in the model, the criterion's memory at the auto-tune's choice rho = 20 /s and its moments
    fitted with instruments (docs/nonidealities.md).  The hybrid is within one candidate within
    0.5 s of each change (measured: UR5 0.12 s / 0.08 s, Panda 0.12 s / 0.11 s).  By least
    squares it is too at rho = 20 /s (UR5 0.29 s / 0.08 s, Panda 0.12 s / 0.07 s) but not with
    the shipped memory, 5 /s (UR5 0.65 s after the pick-up, Panda 0.74 s after the drop); with
    instruments that memory does it as well (UR5 0.19 s / 0.14 s, Panda 0.15 s / 0.09 s).  The
    ratio to adaptive SMC with the same parameterisation stays under the issue's 5x (UR5 3.6x /
    3.4x, Panda 2.5x / 2.9x)."""
    from hsmc import Scenario
    from hsmc.study.compare import reidentification
    seconds, ratio = {}, {}
    for rho, inst in ((20.0, "reference"), (20.0, "none"), (5.0, "none"), (5.0, "reference")):
        shipped = rho == 20.0 and inst == "reference"
        sc = Scenario.from_toml(f"src/hsmc/configs/{arm}_payload_realarm.toml", settings=[] if shipped else [
            f"controller.criterion.forgetting={rho}", f"controller.criterion.instruments={inst}"])
        if shipped:
            c = sc.config
            assert c.controller.criterion.forgetting == 20.0 and c.controller.criterion.instruments == "reference"
            assert sc.components().nonideal.friction is not None
        tr = sc.run()
        seconds[rho, inst] = [r["seconds"] for r in reidentification(sc, tr)]
        if shipped:
            a = sc.baseline()
            w, wa = sc.metrics(tr)["windows"], a.metrics(a.run())["windows"]
            ratio = [wa[k]["rms_error"] / w[k]["rms_error"] for k in ("after_pickup", "after_drop")]
    for key in ((20.0, "reference"), (20.0, "none"), (5.0, "reference")):
        assert all(s is not None and s < 0.5 for s in seconds[key]), seconds
    assert seconds[5.0, "none"][shipped_slow] > 0.5, seconds  # by least squares the 0.2 s memory misses it
    assert 2.0 < min(ratio) and max(ratio) < 5.0, ratio


def _target_bound():
    """benchmarks/target_bound.py, the script of docs/comparison.md's "What bounds the ratio"."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "target_bound.py"
    spec = importlib.util.spec_from_file_location("target_bound", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_what_bounds_the_ratio_the_oracle_criterion(arm):
    """docs/comparison.md, "What bounds the ratio": on issue 16's targets the hybrid controller
    with the oracle criterion (reset to the plant's payload at each change: the best
    identification there is) against adaptive SMC with the same parameterisation.  From 1 s
    after each change it is under the issue's 5x on both arms (UR5 1.7x / 2.0x, Panda 2.6x /
    3.1x); in the first second it is far over it (UR5 11x / 9x, Panda 16x / 14x: that is the
    mechanism, and without the oracle's resets it fails); over the whole interval after each
    change the UR5's drop stays under 5x (5.1x / 4.3x; Panda 12x / 9.1x)."""
    tb = _target_bound()
    rows = {label.split(",")[0] if label.startswith("adaptive") else label: sc for label, sc, _ in tb.scenarios(arm)}
    keys = ("after_pickup", "after_drop", "pickup_1s", "drop_1s", "pickup_all", "drop_all")
    rms = {}
    for label in ("adaptive SMC", "hybrid, oracle criterion"):
        sc = rows[label].with_overrides({"metrics.windows": tb.WINDOWS})
        w = sc.metrics(sc.run())["windows"]
        rms[label] = np.array([w[k]["rms_error"] for k in keys])
    ratio = rms["adaptive SMC"] / rms["hybrid, oracle criterion"]
    assert max(ratio[:2]) < 5.0 and min(ratio[2:4]) > 5.0, ratio
    if arm == "ur5":
        assert ratio[5] < 5.0, ratio
    else:
        assert min(ratio[4:]) > 5.0, ratio


def test_sensor_noise_biases_the_measured_criterion_and_ends_the_re_identification():
    """docs/nonidealities.md, "Sensor noise on top of the target": the realarm configs by least
    squares (instruments = "none") with white noise on the measured q (sigma) and q-dot (10 sigma).  On the UR5, sigma = 1e-5 rad
    (under half an encoder count) keeps both re-identifications within 0.5 s; on the Panda,
    sigma = 1e-4 rad (the compare grids' noise) biases the criterion's estimate toward zero
    (1.89 / 0.36 kg for 3 / 1 kg), no change is re-identified, and the hybrid's error is
    several times adaptive SMC's (ratio 0.14x / 0.18x), whose estimate stays within 10 %.  A
    slower filter of the criterion's regressors removes the bias, at the price of speed."""
    from hsmc import Scenario
    from hsmc.study.compare import reidentification

    def run(arm, sigma, extra=()):
        sc = Scenario.from_toml(f"src/hsmc/configs/{arm}_payload_realarm.toml", settings=[
            f"simulation.noise.q={sigma}", f"simulation.noise.dq={10 * sigma}", "simulation.noise.seed=0",
            "controller.criterion.instruments=none", *extra])
        tr, a = sc.run(), sc.baseline()
        ta = a.run()
        w, wa = sc.metrics(tr)["windows"], a.metrics(ta)["windows"]
        est = [[x.theta_hat[int(round(t / x.period)) - 1, 0] for t in (12.0, 20.0)] for x in (tr, ta)]
        ratio = [wa[k]["rms_error"] / w[k]["rms_error"] for k in ("after_pickup", "after_drop")]
        return [r["seconds"] for r in reidentification(sc, tr)], ratio, est

    seconds, ratio, _ = run("ur5", 1e-5)
    assert all(s is not None and s < 0.5 for s in seconds) and min(ratio) > 3.0, (seconds, ratio)
    seconds, ratio, (hybrid, asmc) = run("panda", 1e-4)
    assert seconds == [None, None] and max(ratio) < 0.3, (seconds, ratio)
    assert hybrid[0] < 2.3 and hybrid[1] < 0.6, hybrid  # biased toward zero
    np.testing.assert_allclose(asmc, [3.0, 1.0], rtol=0.1)
    # the criterion's regressors filtered at 5 Hz instead of 20 Hz (and a 0.8 s memory): the
    # UR5 at 1e-4 rad estimates 3.02 / 1.00 kg and re-identifies in 0.87 s / 0.45 s, 2.3x / 2.8x
    seconds, ratio, (hybrid, _) = run("ur5", 1e-4, ["controller.criterion.filter_bandwidth=5.0",
                                                    "controller.criterion.forgetting=1.25"])
    np.testing.assert_allclose(hybrid, [3.0, 1.0], rtol=0.03)
    assert all(s is not None and s < 1.0 for s in seconds) and min(ratio) > 2.0, (seconds, ratio)
