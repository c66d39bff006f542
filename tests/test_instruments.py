"""The measured criterion with instruments (``controller.criterion.instruments = "reference"``;
``control._step`` contract 2d, docs/method.md §7): its moments are those of the two-stage
least-squares cost, whose minimiser is the instrumental-variable estimate, unbiased by noise
in the measured regressor that least squares is biased by."""

from __future__ import annotations

import numpy as np
import pytest

from hsmc.control import _laws as L


def _moments(zf_seq, yf_seq, r_seq, beta, period):
    """The kernels' moments after a sequence of samples (``iv_moments_update``, least squares
    by ``_moments_update``), with the filtered torque minus its known part r."""
    n, p = yf_seq[0].shape
    ivr, ivb, cval = np.zeros((2, p, p)), np.zeros(p), np.zeros(4)
    rmat, bvec, cls = np.zeros((p, p)), np.zeros(p), np.zeros(4)
    mn = np.zeros((1, n))
    zero = np.zeros(n)
    for zf, yf, r in zip(zf_seq, yf_seq, r_seq):
        mn[0] = r
        L.iv_moments_update.py_func(zf, yf, zero, mn, 0, beta, period, ivr, ivb, cval)
        L._moments_update.py_func(yf, zero, mn, 0, beta, period, rmat, bvec, cls)
    return ivr, ivb, cval, rmat, bvec, cls


def _derived(ivr, ivb, cval, mu):
    p = ivb.shape[0]
    r, b, c = np.zeros((p, p)), np.zeros(p), cval.copy()
    L.iv_moments_into.py_func(ivr, ivb, mu, np.zeros((p, p)), np.zeros((p, p)), r, b, c)
    return r, b, c


def test_the_moments_are_the_two_stage_least_squares_cost():
    """R, b, c of ``iv_moments_into`` against the closed form with numpy: J(theta) =
    |b_z - R_zy theta|^2 over (R_zz + mu I)^-1, for any theta; the weight w is kept."""
    rng = np.random.default_rng(3)
    n, p, beta, T, mu = 4, 3, np.exp(-20 * 0.002), 0.002, 1e-2
    ys = [rng.normal(size=(n, p)) for _ in range(200)]
    zs = [y + 0.3 * rng.normal(size=(n, p)) for y in ys]
    rs = [rng.normal(size=n) for _ in range(200)]
    ivr, ivb, cval, *_ = _moments(zs, ys, rs, beta, T)
    r, b, c = _derived(ivr, ivb, cval, mu)
    a_inv = np.linalg.inv(ivr[0] + mu * np.eye(p))
    np.testing.assert_allclose(r, ivr[1].T @ a_inv @ ivr[1], rtol=1e-12)
    np.testing.assert_allclose(b, ivr[1].T @ a_inv @ ivb, rtol=1e-12)
    np.testing.assert_allclose(c[0], ivb @ a_inv @ ivb, rtol=1e-12)
    assert c[1] == cval[1] > 0
    for theta in rng.normal(size=(5, p)):
        d = ivb - ivr[1] @ theta
        np.testing.assert_allclose(theta @ r @ theta - 2 * theta @ b + c[0], d @ a_inv @ d, rtol=1e-10)
    # its unregularised minimiser is the instrumental-variable estimate R_zy^-1 b_z
    np.testing.assert_allclose(np.linalg.solve(r, b), np.linalg.solve(ivr[1], ivb), rtol=1e-9)


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_noise_in_the_regressor_biases_least_squares_not_the_instruments(noise):
    """Errors in variables: tau_f = Yf theta exactly, the monitor sees Yf + noise.  Least
    squares shrinks the estimate toward zero by about 1 / (1 + noise^2 / var(Yf)); the
    instruments (a noise-free, differently perturbed copy of Yf) do not.  Without noise both
    recover theta."""
    rng = np.random.default_rng(7)
    n, p, steps, T, mu = 6, 2, 20000, 0.002, 1e-6
    theta = np.array([3.0, -1.5])
    beta = np.exp(-0.05 * T)  # a long memory: the bias, not the variance, is under test
    ys = [rng.normal(size=(n, p)) for _ in range(steps)]
    meas = [y + noise * rng.normal(size=(n, p)) for y in ys]
    inst = [y + 0.2 * np.sin(0.01 * k) for k, y in enumerate(ys)]
    rs = [y @ theta for y in ys]
    ivr, ivb, cval, rmat, bvec, _ = _moments(inst, meas, rs, beta, T)
    r, b, _c = _derived(ivr, ivb, cval, mu)
    ls = np.linalg.solve(rmat + mu * np.eye(p), bvec)
    iv = np.linalg.solve(r + mu * np.eye(p), b)
    np.testing.assert_allclose(iv, theta, rtol=0.02)
    if noise:
        np.testing.assert_allclose(ls, theta / (1 + noise ** 2), rtol=0.03)  # attenuated, as theory says
        assert np.all(np.abs(ls) < 0.85 * np.abs(theta))
    else:
        np.testing.assert_allclose(ls, theta, rtol=1e-7)  # mu = 1e-6 is the only difference


def test_a_switch_discounts_the_instrumental_moments_too():
    """Why the re-evaluation's discount (``control._step._discount``) may scale the raw
    instrumental moments: the derived R, b and c scale by the same factor, as least squares'
    moments do."""
    rng = np.random.default_rng(1)
    n, p = 3, 2
    ivr, ivb, cval, *_ = _moments([rng.normal(size=(n, p)) for _ in range(50)],
                                  [rng.normal(size=(n, p)) for _ in range(50)],
                                  [rng.normal(size=n) for _ in range(50)], 0.99, 0.002)
    r1, b1, c1 = _derived(ivr, ivb, cval, 0.0)
    r2, b2, c2 = _derived(0.1 * ivr, 0.1 * ivb, cval, 0.0)
    np.testing.assert_allclose(r2, 0.1 * r1, rtol=1e-12)
    np.testing.assert_allclose(b2, 0.1 * b1, rtol=1e-12)
    np.testing.assert_allclose(c2[0], 0.1 * c1[0], rtol=1e-12)


def test_a_python_robot_supplies_the_instruments_from_its_methods():
    """The general path with a robot without a compiled form fills the instruments from its
    own regressors at the reference (``controllers._Compiled.step``); it agrees with the
    compiled robot's instruments (``control._step.instruments``) to 1e-9, with noise and
    switching."""
    from hsmc import Robot, Scenario, TwoLinkPlanar

    class Mine(Robot):
        n, p = 2, 2

        def regressor(self, q, dq, v, a):
            return TwoLinkPlanar().regressor(q, dq, v, a)

    sc = Scenario.from_dict({
        "plant": {"theta": [8.0, 8.0], "q0": [2.0, 2.0], "dq0": [0.0, 0.0]},
        "simulation": {"duration": 5.0, "noise": {"q": 1e-3, "dq": 1e-2, "seed": 2}},
        "events": [{"time": 2.5, "theta": [4.0, 4.0]}],
        "controller": {"kind": "hybrid", "supervisor": {"algorithm": "alg2", "reevaluate": True},
                       "criterion": {"kind": "measured", "instruments": "reference", "forgetting": 5.0}}})
    fast = sc.run()
    mine = sc.with_components(robot=Mine())
    tr = mine.run()
    assert tr.path == "general" and fast.path == "fast"
    assert len(fast.switches) >= 2
    np.testing.assert_allclose(tr.table(), fast.table(), rtol=0, atol=1e-8)
    assert [(s.t, s.target) for s in tr.switches] == [(s.t, s.target) for s in fast.switches]


@pytest.mark.parametrize("text, words", [
    ('instruments = "measured"', "controller.criterion.instruments"),
    ('instruments = 1', "controller.criterion.instruments"),
    ('instruments = "reference"\n[controller.supervisor]\nreevaluate = true\ndetect_forgetting = 5.0',
     "controller.criterion.instruments"),
])
def test_validate_refuses_bad_instruments_naming_the_field(tmp_path, text, words):
    """One line naming the field, exit 2, nothing run: an unknown fit, and instruments with
    change detection (which compares least-squares residuals)."""
    from helpers import run_cli
    from hsmc.paper.experiments import config_path
    base = open(config_path("fig3", "alg2")).read()
    assert "[controller.criterion]" in base and "[controller.supervisor]" in base
    cfg = tmp_path / "bad.toml"
    lines, table = [], None
    for ln in base.splitlines():  # drop the file's own supervisor and criterion tables
        if ln.startswith("["):
            table = ln.strip()
        if table not in ("[controller.criterion]", "[controller.supervisor]"):
            lines.append(ln)
    cfg.write_text("\n".join(lines) + '\n[controller.criterion]\nkind = "measured"\n' + text + "\n")
    for command in (["validate", cfg], ["run", cfg, "--out", tmp_path / "out"]):
        out = run_cli(command)
        err = [ln for ln in out.stderr.splitlines() if ln.strip()]
        assert out.returncode == 2 and len(err) == 1 and words in err[0] and "Traceback" not in out.stderr, out.stderr
    assert not (tmp_path / "out").exists()


def test_least_squares_dumps_as_before_instruments_existed():
    """``instruments = "none"`` is not in the resolved config (run ids and sweep identities of
    every earlier result are unchanged); "reference" is, and gives another run id.  The realarm
    configs ship "reference"."""
    from hsmc import Scenario
    from hsmc.study.batch import run_id
    assert "instruments" not in Scenario.from_toml("src/hsmc/configs/ur5_payload.toml").to_dict()["controller"][
        "criterion"]
    sc = Scenario.from_toml("src/hsmc/configs/ur5_payload_realarm.toml", settings=["controller.criterion.instruments=none"])
    assert "instruments" not in sc.to_dict()["controller"]["criterion"]
    iv = sc.with_overrides({"controller.criterion.instruments": "reference"})
    assert iv.to_dict()["controller"]["criterion"]["instruments"] == "reference"
    assert run_id(iv) != run_id(sc)
    assert run_id(iv) == run_id(Scenario.from_toml("src/hsmc/configs/ur5_payload_realarm.toml"))
    assert Scenario.from_dict(iv.to_dict()).to_dict() == iv.to_dict()


def test_instruments_remove_the_noise_bias_in_closed_loop_on_both_arms():
    """docs/nonidealities.md, "Instruments": the realarm configs with the compare grids' noise
    (1e-4 rad on q, 1e-3 rad/s on q-dot, seed 0).  Least squares: the Panda's estimate falls to
    1.89 / 0.36 kg for 3 / 1 kg and nothing is re-identified; with instruments it is 3.02 /
    1.00 kg, both changes re-identified within 0.15 s, and the hybrid beats adaptive SMC
    (1.6x / 1.7x).  On the UR5 the pick-up is re-identified in 0.11 s (least squares: 6.6 s);
    its drop is not within 0.5 s (1.6 s) without a hysteresis floor; with 1 N m it is (0.24 s),
    and the pick-up then takes 0.50 s."""
    from hsmc import Scenario
    from hsmc.study.compare import reidentification

    def run(arm, inst, extra=()):
        sc = Scenario.from_toml(f"src/hsmc/configs/{arm}_payload_realarm.toml", settings=[
            "simulation.noise.q=1e-4", "simulation.noise.dq=1e-3", "simulation.noise.seed=0",
            f"controller.criterion.instruments={inst}", *extra])
        tr = sc.run()
        est = [tr.theta_hat[int(round(t / tr.period)) - 1, 0] for t in (12.0, 20.0)]
        w = sc.metrics(tr)["windows"]
        return [r["seconds"] for r in reidentification(sc, tr)], est, [w[k]["rms_error"] for k in
                                                                        ("after_pickup", "after_drop")], sc

    seconds, est, _, _ = run("panda", "none")
    assert seconds == [None, None] and est[0] < 2.3 and est[1] < 0.6, (seconds, est)
    seconds, est, rms, sc = run("panda", "reference")
    np.testing.assert_allclose(est, [3.0, 1.0], rtol=0.03)
    assert all(s is not None and s < 0.2 for s in seconds), seconds
    asmc = sc.baseline()
    wa = asmc.metrics(asmc.run())["windows"]
    ratio = [wa[k]["rms_error"] / r for k, r in zip(("after_pickup", "after_drop"), rms)]
    assert min(ratio) > 1.3, ratio
    seconds, est, _, _ = run("ur5", "none")
    assert seconds[0] > 5.0, seconds
    seconds, est, _, _ = run("ur5", "reference")
    np.testing.assert_allclose(est, [3.0, 1.0], rtol=0.03)
    assert seconds[0] < 0.2 and seconds[1] > 1.0, seconds  # the drop: what a floor mends
    seconds, _, _, _ = run("ur5", "reference", ["controller.supervisor.hysteresis_floor=1.0"])
    assert seconds[1] < 0.3 and 0.3 < seconds[0] < 0.6, seconds  # mends the drop, slows the pick-up (0.50 s)


@pytest.mark.parametrize("arm", ["ur5", "panda"])
def test_the_documented_instrument_grids_are_what_the_files_give(arm):
    """docs/results/compare_<arm>_instruments/ (docs/nonidealities.md, "Instruments"): the shipped
    file gives every documented run (the same run ids), and seed 0 of every controller under
    the four-count noise reruns to the documented metrics, bit for bit."""
    from pathlib import Path

    import pyarrow.parquet as pq

    from hsmc.study.batch import run_id
    from hsmc.study.compare import load_grid
    root = Path(__file__).resolve().parents[1]
    grid = load_grid(root / "src" / "hsmc" / "configs" / "compare" / f"{arm}_instruments.toml")
    rows = {r["run_id"]: r for r in pq.read_table(root / "docs" / "results" / f"compare_{arm}_instruments"
                                                 / "results.parquet").to_pylist()}
    points = list(grid.points())
    assert sorted({run_id(sc) for sc, _ in points}) == sorted(rows) and len(points) == grid.total
    keys = ("m.windows.pickup_1s.rms_error", "m.windows.after_pickup.rms_error", "m.windows.drop_1s.rms_error",
            "m.windows.after_drop.rms_error", "m.resets")
    ran = 0
    for sc, x in points:
        if x["seed"] == 0 and x["condition"] == "noise_4counts":
            m = sc.metrics(sc.run(raise_on_divergence=False))
            flat = {"m.resets": m["resets"], **{f"m.windows.{w}.rms_error": v["rms_error"]
                                                for w, v in m["windows"].items()}}
            assert [flat[k] for k in keys] == [rows[run_id(sc)][k] for k in keys], x
            ran += 1
    assert ran == len(grid.controllers)
