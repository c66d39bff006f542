"""The baseline controllers (issue 16 item 3; docs/method.md "Baselines"): each one's defining
property on the paper's two-link arm and on the UR5, each test failing if the mechanism
it credits is removed; their configs (``hsmc validate`` / ``run``, one-line errors) and
the path they run on.

* PD + gravity: holds a pose exactly with the true model; with a wrong payload it settles
  at the offset Kp e = g(q; theta_hat) - g(q; theta) (UR5); gravity-free arm: the nominal
  model does not enter at all.
* computed torque with the nominal model: the computed_torque law with theta_hat in place
  of the plant's theta (bit-identical with theta_hat = theta).
* super-twisting: a continuous torque (max |Δtau| per sample a small fraction of the
  discontinuous SMC's with the same K).
* switching and tuning: hysteresis prevents chattering between models (switch counts with
  and without it) while the adaptive model still identifies the plant.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from hsmc.study.config import ConfigError, parse_config
from hsmc.study.scenario import Scenario

Q0 = [0.0, -1.2, 1.2, -1.57, -1.57, 0.0]
UR5_SINE = {"kind": "sinusoid", "amplitude": [0.5, 0.4, 0.4, 0.5, 0.5, 0.5], "omega": [1.0, 0.8, 1.2, 1.5, 1.1, 0.9],
            "phase": 0.0, "offset": Q0}
SQUARE = {"kind": "square_prefilter", "amplitude": 1.0, "period": 8.0, "wn": 2.0}


def paper(ctrl, dur=3.0, ref=None, q0=(2.0, 2.0), events=(), noise=None) -> dict:
    d = {"name": "paper", "plant": {"robot": "two_link_planar", "theta": [8.0, 8.0], "q0": list(q0)},
         "reference": ref or SQUARE, "controller": ctrl, "simulation": {"duration": dur}, "events": list(events)}
    if noise:
        d["simulation"]["noise"] = noise
    return d


def ur5(ctrl, dur=2.0, theta=3.0, ref=None, events=(), noise=None) -> dict:
    d = {"name": "ur5", "plant": {"robot": "ur5", "payload": {"frame": "tool0", "parameters": "mass",
                                                             "com": [0.0, 0.0, 0.05]}, "theta": [theta], "q0": Q0},
         "reference": ref or UR5_SINE, "controller": {"gains": "scaled", "lam": 5.0, "kd": 20.0, **ctrl},
         "simulation": {"duration": dur}, "events": list(events)}
    if noise:
        d["simulation"]["noise"] = noise
    return d


def run(data, path=None):
    sc = Scenario(parse_config(data))
    return sc, sc.run(path=path)


def max_step(tau, after: int) -> float:
    """max |tau_{k+1} - tau_k| over joints and samples k >= after."""
    return float(np.abs(np.diff(tau[after:], axis=0)).max())


# ----------------------------------------------------------------------------- PD + gravity

def test_pd_gravity_ur5_exact_hold_with_true_model_and_predicted_offset_with_wrong_payload():
    hold = {"kind": "sinusoid", "amplitude": 0.0, "omega": 1.0, "phase": 0.0, "offset": Q0}
    sc, tr = run(ur5({"kind": "pd_gravity", "theta_hat": [3.0]}, ref=hold, dur=1.0))
    assert tr.path == "fast"
    # the true model's gravity balances the plant at rest: the pose is held to rounding
    assert np.abs(tr.e).max() < 1e-12
    sc, tr = run(ur5({"kind": "pd_gravity", "theta_hat": [0.0]}, ref=hold, dur=4.0))
    robot, ctrl = sc.components().robot, sc.components().controller
    np.testing.assert_allclose(ctrl.kp, ctrl.lam * ctrl.kd)
    # the equilibrium of the closed loop: Kp e = g(q; 0) - g(q; 3 kg), q = q_d + e (fixed point)
    qd, e = np.array(Q0), np.zeros(6)
    for _ in range(50):
        e = (robot.gravity(qd + e, [0.0]) - robot.gravity(qd + e, [3.0])) / ctrl.kp
    assert abs(e[2]) > 0.3  # the elbow sags by 0.33 rad: the payload is not compensated
    np.testing.assert_allclose(tr.e[-1], e, rtol=0.02, atol=2e-4)
    assert np.abs(tr.e[-200:] - tr.e[-1]).max() < 1e-3  # settled


def test_pd_gravity_paper_arm_regulates_whatever_the_nominal_model():
    # the paper's arm moves in the horizontal plane: g = 0, so PD + gravity is PD and the
    # nominal model does not enter (Takegaki & Arimoto: e -> 0 for a constant q_d)
    hold = {"kind": "sinusoid", "amplitude": 0.0, "omega": 1.0, "phase": 0.0, "offset": [0.5, -0.5]}
    runs = [run(paper({"kind": "pd_gravity", "theta_hat": th, "lam": 2.0, "kd": 200.0}, dur=3.0, ref=hold,
                      q0=(0.7, -0.3)))[1] for th in ([8.0, 8.0], [0.0, 0.0])]
    np.testing.assert_array_equal(runs[0].tau, runs[1].tau)
    assert np.abs(runs[0].e[0]).max() == pytest.approx(0.2)
    assert np.abs(runs[0].e[-1]).max() < 2e-3


# ----------------------------------------------------------------------------- computed torque, nominal

def test_computed_torque_nominal_is_computed_torque_with_the_nominal_model():
    ct = run(paper({"kind": "computed_torque"}, dur=1.0))[1]
    same = run(paper({"kind": "computed_torque_nominal", "theta_hat": [8.0, 8.0]}, dur=1.0))[1]
    wrong = run(paper({"kind": "computed_torque_nominal", "theta_hat": [4.0, 4.0]}, dur=1.0))[1]
    np.testing.assert_array_equal(same.tau, ct.tau)  # the plant's theta as the nominal model: the reference
    assert not np.allclose(wrong.tau, ct.tau)
    assert np.allclose(wrong.theta_hat, 4.0)  # no adaptation
    sc, tr = run(ur5({"kind": "computed_torque_nominal", "theta_hat": [0.0], "k": 5.0, "phi": 0.05}, dur=0.5))
    ref = run(ur5({"kind": "computed_torque", "k": 5.0, "phi": 0.05}, dur=0.5))[1]
    assert np.sqrt(np.mean(tr.e ** 2)) > 1.5 * np.sqrt(np.mean(ref.e ** 2))  # the 3 kg it does not know


# ----------------------------------------------------------------------------- super-twisting

@pytest.mark.parametrize("arm", ["paper", "ur5"])
def test_super_twisting_torque_is_continuous(arm):
    if arm == "paper":  # Fig. 3's K = 125, phi = 0.7, a wrong nominal model (4, 4) for the plant (8, 8)
        make, gains, dur = paper, {"theta_hat": [4.0, 4.0], "k": 125.0, "phi": 0.7}, 3.0
    else:  # ur5_payload.toml's K, phi; nominal payload 0 for the plant's 3 kg
        make, gains, dur = ur5, {"theta_hat": [0.0], "k": 5.0, "phi": 0.05}, 2.0
    sta = run(make({"kind": "super_twisting", **gains}, dur=dur))[1]
    smc = run(make({"kind": "smc", "boundary": "sign", **gains}, dur=dur))[1]
    k = np.asarray(Scenario(parse_config(make({"kind": "smc", "boundary": "sign", **gains}))).components()
                   .controller.k)
    after = 500  # past the reaching phase
    jump_sta, jump_smc = max_step(sta.tau, after), max_step(smc.tau, after)
    assert jump_smc > 1.5 * k.max()  # sgn(S) flips: |Δtau| near 2 K
    assert jump_sta < 0.06 * jump_smc  # measured: 8.75 vs 251 N m (paper), 0.81 vs 16.8 N m (UR5)
    rms = lambda tr: float(np.sqrt(np.mean(tr.e[after:] ** 2)))  # noqa: E731
    assert rms(sta) < rms(smc)  # and it tracks at least as well


# ----------------------------------------------------------------------------- switching and tuning

def _switches(data):
    sc, tr = run(data)
    return tr, len(tr.switches)


@pytest.mark.parametrize("arm", ["paper", "ur5"])
def test_switching_tuning_hysteresis_prevents_chattering_between_models(arm):
    counts, final = {}, {}
    for h in (0.1, 0.0):
        if arm == "paper":  # the hybrid's 41 diagonal candidates; the plant jumps to (5.2, 5.2), between two
            data = paper({"kind": "switching_tuning", "k": 125.0, "hysteresis": h, "dwell": 0.001}, dur=5.0,
                         events=[{"time": 3.0, "theta": [5.2, 5.2]}], noise={"q": 1e-4, "dq": 1e-2, "seed": 1})
        else:  # ur5_payload.toml's 21 mass candidates; the plant picks up 3.1 kg, between two
            data = ur5({"kind": "switching_tuning", "k": 5.0, "phi": 0.05, "gamma": 2.0, "lower": 0.0, "upper": 5.0,
                        "delta": 0.25, "forgetting": 5.0, "hysteresis": h, "dwell": 0.002,
                        "candidates": {"kind": "grid", "lower": 0.0, "upper": 5.0, "step": 0.25}},
                       dur=3.0, theta=0.0, events=[{"time": 1.0, "theta": [3.1]}], noise={"dq": 1e-3, "seed": 1})
        tr, counts[h] = _switches(data)
        final[h] = tr
    # measured: 11 vs 149 switches (paper), 8 vs 74 (UR5)
    assert counts[0.0] > 6 * counts[0.1], counts
    assert counts[0.1] <= 15, counts
    tr = final[0.1]
    truth = tr.theta[-1]
    assert tr.candidate[-1] == 0  # the adaptive model is in the loop at the end ...
    assert np.abs(tr.theta_hat[-1] - truth).max() < 0.1 * np.abs(truth).max() + 0.05  # ... near the plant
    sw = tr.switches[-1]
    assert np.isnan(sw.vdot) and sw.score_to * 1.1 < sw.score_from  # a switch passed the hysteresis test


def test_switching_tuning_reinitialises_the_adaptive_model_from_the_winner():
    from hsmc.control.controllers import Observation
    sc = Scenario(parse_config(paper({"kind": "switching_tuning", "k": 125.0, "gamma": 0.0, "free_running": True,
                                      "theta_hat0": [1.0, 1.0]}, dur=0.3)))
    tr = sc.run()
    ctrl, T = sc.components().controller, tr.period
    # the adaptive model, the 41 candidates of the hybrid's table, the free-running adaptive model
    assert ctrl.thetas.shape == (43, 2)
    # replay the run through the controller's pure step and look at its state at the first switch
    state, seen = ctrl.init(tr.q[0], tr.dq[0], T), 0
    for k in range(len(tr.t)):
        obs = Observation(k, float(tr.t[k]), tr.q[k], tr.dq[k], tr.q_des[k], tr.dq_des[k], tr.ddq_des[k])
        again, _ = ctrl.step(state, obs, T)  # pure: the same state gives the same sample
        out, state = ctrl.step(state, obs, T)
        np.testing.assert_array_equal(out.tau, again.tau)
        np.testing.assert_array_equal(out.tau, tr.tau[k])
        if out.switch is not None and out.switch.target >= 1:
            # Gamma = 0: the adaptive model moves only by re-initialisation, to the winner's theta
            np.testing.assert_array_equal(state.theta_a, ctrl.thetas[out.switch.target])
            assert state.integral[0] == state.integral[out.switch.target]
            seen += 1
        np.testing.assert_array_equal(state.theta_f, [1.0, 1.0])  # never re-initialised (and Gamma = 0)
    assert seen >= 1


# ----------------------------------------------------------------------------- composite adaptation

def prediction_errors(sc, tr, bandwidth=20.0) -> np.ndarray:
    """|tau_f - Yf theta_hat - yf0| per sample, replayed from the logged run with the measured
    criterion's filters (NaN at sample 0)."""
    from hsmc.control._baseline import filter_coefficients, filter_start, filter_update
    model, c = sc.components().controller.model, filter_coefficients(bandwidth, tr.period)
    fs, out = filter_start(model, tr.q[0], tr.dq[0]), [np.nan]
    for k in range(1, len(tr.t)):
        fs, yf, yf0, tauf = filter_update(model, fs, tr.q[k], tr.dq[k], tr.tau[k - 1], c)
        out.append(np.linalg.norm(tauf - yf @ tr.theta_hat[k] - yf0))
    return np.array(out)


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


@pytest.mark.parametrize("arm", ["paper", "ur5"])
def test_composite_adaptation_prediction_error_converges(arm):
    runs = {}
    for w in (1.0, 0.0):  # w = 0: tracking-error adaptation only (adaptive SMC, to the bit)
        if arm == "paper":  # a sinusoid excites both parameters; theta_hat0 = 0 for the plant (8, 8)
            ref = {"kind": "sinusoid", "amplitude": [1.0, 1.0], "omega": [1.0, 1.7], "phase": 0.0, "offset": 0.0}
            data = paper({"kind": "composite_adaptive", "prediction_weight": w}, dur=3.0, ref=ref, q0=(1.0, 1.0))
        else:  # ur5_payload.toml's gains, 3 kg unknown
            data = ur5({"kind": "composite_adaptive", "prediction_weight": w, "k": 5.0, "phi": 0.05, "gamma": 2.0,
                        "lower": 0.0, "upper": 5.0, "delta": 0.25}, dur=2.0)
        sc, tr = run(data)
        runs[w] = (tr, prediction_errors(sc, tr))
    (tr, pe), (tr0, pe0) = runs[1.0], runs[0.0]
    first, last = slice(100, 300), slice(len(pe) - 500, None)
    # measured: 6.0 -> 0.12 N m against 2.8 (paper, last 0.5 s); 2.9 -> 0.066 against 0.20 (UR5)
    assert _rms(pe[last]) < 0.05 * _rms(pe[first])
    assert _rms(pe[last]) < 0.4 * _rms(pe0[last])
    truth = tr.theta[-1]
    assert np.abs(tr.theta_hat[-1] - truth).max() < np.abs(tr0.theta_hat[-1] - truth).max()
    # without the prediction term (and P at its start) the law is adaptive SMC's
    data["controller"] = {k: v for k, v in data["controller"].items() if k != "prediction_weight"}
    data["controller"]["kind"] = "adaptive_smc"
    np.testing.assert_allclose(run(data)[1].tau, tr0.tau, rtol=1e-9, atol=1e-9)


def test_composite_gain_stays_bounded_without_excitation():
    # after a short excitation the arm rests at its pose: with a constant forgetting rate P^-1 would decay to
    # 0 and P blow up; bounded-gain forgetting keeps |P| <= k0 = max(gamma) (Slotine & Li 1989)
    from hsmc.control.controllers import Observation
    hold = {"kind": "sinusoid", "amplitude": 0.0, "omega": 1.0, "phase": 0.0, "offset": [0.5, -0.5]}
    sc = Scenario(parse_config(paper({"kind": "composite_adaptive", "forgetting": 5.0, "theta_hat0": [7.0, 7.0]},
                                     dur=2.0, ref=hold, q0=(1.5, 0.5))))
    tr = sc.run()
    ctrl, T = sc.components().controller, tr.period
    state, norms, smallest = ctrl.init(tr.q[0], tr.dq[0], T), [], np.inf
    for k in range(len(tr.t)):
        obs = Observation(k, float(tr.t[k]), tr.q[k], tr.dq[k], tr.q_des[k], tr.dq_des[k], tr.ddq_des[k])
        out, state = ctrl.step(state, obs, T)
        norms.append(np.linalg.eigvalsh(np.linalg.inv(state.p_inv))[[0, -1]])
    low, norms = np.array(norms).T
    assert ctrl.gain_bound == 10.0
    assert low.min() < 0.1 * ctrl.gain_bound  # the excitation at the start shrank P ...
    assert norms.max() <= ctrl.gain_bound * (1 + 1e-9)  # ... and without excitation it recovers, bounded
    assert norms[-1] > 0.9 * ctrl.gain_bound


# ----------------------------------------------------------------------------- concurrent learning

def _cl_case(arm, kind, **extra):
    """A rest-to-rest motion, then rest, where the instantaneous regressor is rank-deficient: the paper's arm moves
    joint 1, then joint 2, then rests (Y = 0 at rest: no gravity); the UR5 carries a payload of unknown mass and
    centre of mass (p = 4) through two poses, then rests (Y = the gravity regressor, rank 3 < 4)."""
    if arm == "paper":
        ref = {"kind": "point_to_point", "points": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], "times": [0.0, 1.0, 2.0]}
        return paper({"kind": kind, **extra}, dur=3.5, ref=ref, q0=(0.0, 0.0))
    q0 = np.array(Q0)
    pts = [q0, q0 + [0.5, 0.3, -0.3, 0.5, 0.5, 0.8], q0 + [-0.3, -0.2, 0.3, -0.5, 0.3, -0.8]]
    ref = {"kind": "point_to_point", "points": [list(map(float, x)) for x in pts], "times": [0.0, 1.0, 2.0]}
    data = ur5({"kind": kind, "k": 5.0, "phi": 0.05, "gamma": 2.0, "lower": [0.0, -0.5, -0.5, -0.5],
                "upper": [5.0, 0.5, 0.5, 0.5], "delta": 0.1, **extra}, dur=3.0, ref=ref)
    data["plant"]["payload"]["parameters"] = "mass_com"
    data["plant"]["theta"] = [2.0, 0.0, 0.1, 0.2]  # 2 kg at (0, 5, 10) cm from the flange: m c = (0, 0.1, 0.2) kg m
    return data


@pytest.mark.parametrize("arm", ["paper", "ur5"])
def test_concurrent_learning_converges_with_a_rank_deficient_instantaneous_regressor(arm):
    sc, cl = run(_cl_case(arm, "concurrent_learning"))
    asmc = run(_cl_case(arm, "adaptive_smc"))[1]  # the same law without the history stack (cl_gain = 0)
    truth = cl.theta[-1]
    model = sc.components().controller.model
    k = len(cl.t) - 1  # at rest at the end
    y = model.affine_regressor(cl.q[k], cl.dq[k], cl.dq_des[k], cl.ddq_des[k])[0]
    assert np.linalg.matrix_rank(y, tol=1e-8) < model.p  # 0 of 2 (paper), 3 of 4 (UR5)
    err = lambda tr, k=-1: float(np.abs(tr.theta_hat[k] - truth).max())  # noqa: E731
    # measured: 8.0, 8.0 (CL) against 7.21, 9.06 (paper); 2.0, 0.0, 0.1, 0.2 against 1.93, 0.008, 0.073, 0.19 (UR5);
    # along the null direction below: 1.64 (from 1.66 at 2.5 s) against 4e-5, 0.0223 (0.0223) against 2e-7
    assert err(cl) < 1e-3 * np.abs(truth).max()
    assert err(asmc) > 0.02 * np.abs(truth).max()
    # the direction the regressor at rest does not see (its null space; the paper's arm: any, here asmc's error):
    # adaptive SMC cannot learn along it once the arm rests, concurrent learning has learnt it from its stack
    null = np.linalg.svd(y)[2][-1] if np.any(y) else (asmc.theta_hat[-1] - truth) / err(asmc)
    along = lambda tr, k=-1: abs(float(null @ (tr.theta_hat[k] - truth)))  # noqa: E731
    rest = int(round(2.5 / cl.period))
    assert along(asmc) > 0.9 * along(asmc, rest) and along(asmc) > 0.01 * np.abs(truth).max()
    assert along(cl) < 1e-3 * np.abs(truth).max()


def test_concurrent_learning_without_its_stack_is_adaptive_smc():
    ref = {"kind": "point_to_point", "points": [[0.0, 0.0], [1.0, 0.0]], "times": [0.0, 1.0]}
    cl = run(paper({"kind": "concurrent_learning", "cl_gain": 0.0}, dur=1.0, ref=ref, q0=(0.0, 0.0)))[1]
    asmc = run(paper({"kind": "adaptive_smc"}, dur=1.0, ref=ref, q0=(0.0, 0.0)))[1]
    np.testing.assert_allclose(cl.tau, asmc.tau, rtol=1e-9, atol=1e-9)


def test_concurrent_learning_stack_rule():
    from hsmc.control.concurrent_learning import ConcurrentLearning
    from hsmc.models.robot import TwoLinkPlanar
    ctrl = ConcurrentLearning(TwoLinkPlanar(), stack_size=2, novelty=0.1)
    sy, su, n = np.zeros((2, 2, 2)), np.zeros((2, 2)), 0
    a, b = np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 1.0]])
    sy, su, n = ctrl.record(sy, su, n, a, np.ones(2))
    assert n == 1
    assert ctrl.record(sy, su, n, 1.01 * a, np.ones(2))[2] == 1  # not new enough
    assert ctrl.record(sy, su, n, np.zeros((2, 2)), np.ones(2))[2] == 1  # no information
    sy, su, n = ctrl.record(sy, su, n, 0.5 * b, np.ones(2))
    assert n == 2 and np.linalg.eigvalsh(np.einsum("jni,jnl->il", sy, sy))[0] == pytest.approx(0.25)
    # full: a pair replaces the one whose replacement raises lambda_min most, else it is dropped
    sy2 = ctrl.record(sy, su, n, 2.0 * b, np.ones(2))[0]
    np.testing.assert_array_equal(sy2[1], 2.0 * b)
    assert ctrl.record(sy, su, n, 0.1 * b, np.ones(2))[0] is sy


# ----------------------------------------------------------------------------- configs, paths, errors

KINDS = {"pd_gravity": {"kind": "pd_gravity"},
         "computed_torque_nominal": {"kind": "computed_torque_nominal", "theta_hat": [4.0, 4.0]},
         "super_twisting": {"kind": "super_twisting", "theta_hat": [4.0, 4.0]},
         "switching_tuning": {"kind": "switching_tuning"},
         "composite_adaptive": {"kind": "composite_adaptive"},
         "concurrent_learning": {"kind": "concurrent_learning"}}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_baseline_paths(kind):
    """Every baseline runs compiled ("auto" picks the fast path; control._baselines) and the
    numpy law on the general path gives the same trajectory: the paper's arm through a
    parameter jump (switching and tuning switches), to 1e-9."""
    sc = Scenario(parse_config(paper(KINDS[kind], dur=2.5, events=[{"time": 1.0, "theta": [4.0, 4.0]}])))
    fast = sc.run()
    assert fast.path == "fast"
    general = sc.run(path="general")
    assert general.path == "general"
    _same(fast, general)
    if kind == "switching_tuning":
        assert len(fast.switches) >= 1  # the comparison covers a switch and the re-initialisation
        assert [(w.source, w.target) for w in fast.switches] == [(w.source, w.target) for w in general.switches]


def _same(a, b, tol=1e-9):
    """The states to ``tol``; torques and estimates to ``tol`` of their largest value (composite adaptation
    with p = 13 inverts an ill-conditioned P^-1 each sample: numpy's and numba's LAPACK calls then differ
    by 2e-10 to 4e-10 of the largest torque and estimate, bounded over the run)."""
    assert a.status == b.status == "ok"
    for name in ("q", "dq", "e"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=tol, err_msg=name)
    for name in ("tau", "theta_hat"):
        ref = getattr(b, name)
        np.testing.assert_allclose(getattr(a, name), ref, rtol=0, atol=tol * max(1.0, float(np.abs(ref).max())),
                                   err_msg=name)
    np.testing.assert_array_equal(a.candidate, b.candidate)


UR5_BASELINES = {"pd_gravity": {"kind": "pd_gravity"},
                 "super_twisting": {"kind": "super_twisting"},
                 "switching_tuning": {"kind": "switching_tuning", "k": 5.0, "phi": 0.05, "gamma": 2.0,
                                      "theta_hat0": [0.0], "lower": [0.0], "upper": [5.0], "delta": [0.25],
                                      "candidates": {"kind": "diagonal", "lower": 0.0, "upper": 5.0, "step": 0.25}},
                 "composite_adaptive": {"kind": "composite_adaptive", "k": 5.0, "phi": 0.05, "gamma": 2.0,
                                        "lower": [0.0], "upper": [5.0], "delta": [0.25]},
                 "concurrent_learning": {"kind": "concurrent_learning", "k": 5.0, "phi": 0.05, "gamma": 2.0,
                                         "lower": [0.0], "upper": [5.0], "delta": [0.25], "window": 0.05}}

#: the UR5's real-arm non-idealities at once (docs/nonidealities.md): friction, the URDF's limits with a lag, a
#: 500 Hz period with a delay and drops, noisy applied torque and measurements (no encoders: a rounding
#: difference between the two forms can flip a count, which a discontinuous quantizer then amplifies)
UR5_REAL = {"plant": {"friction": {"preset": "ur_residual"}, "actuator": {"torque_limit": "urdf", "lag_ms": 2.0},
                      "timing": {"delay": 1, "drop_rate": 0.02}}}


@pytest.mark.parametrize("kind", sorted(UR5_BASELINES) + ["composite_adaptive+friction", "concurrent_learning+friction"])
def test_baseline_compiled_matches_numpy_law_on_the_ur5_with_non_idealities(kind):
    """The compiled sample and the numpy law agree to 1e-9 on the UR5 through a payload pick-up, with
    friction, actuator limits and lag, delay, drops and noise all on (and so does the model with
    friction in it for the adaptive ones)."""
    ctrl = dict(UR5_BASELINES[kind.removesuffix("+friction")])
    if kind.endswith("+friction"):  # p = 13: the payload and each joint's viscous and Coulomb friction
        ctrl.update({"friction": {"terms": "viscous+coulomb"}, "lower": 0.0, "upper": 30.0, "delta": 0.25})
    data = ur5(ctrl, dur=1.2, theta=0.0, events=[{"time": 0.4, "theta": [3.0]}],
               noise={"q": 1e-5, "dq": 1e-4, "seed": 3})
    data["plant"].update(UR5_REAL["plant"])
    data["simulation"].update({"control_period": 0.002, "dt": 0.0005})
    sc = Scenario(parse_config(data))
    fast, general = sc.run(), sc.run(path="general")
    assert fast.path == "fast"
    _same(fast, general)
    assert fast.theta_hat.shape[1] == (13 if kind.endswith("+friction") else 1)
    assert np.ptp(fast.theta_hat) > 0 or kind in ("pd_gravity", "super_twisting")  # the estimate moved


def test_a_subclass_of_a_baseline_runs_its_own_law_on_the_general_path():
    """The compiled sample is the built-in law's: a subclass, which may change it, is not compiled."""
    from hsmc.control.super_twisting import SuperTwisting
    from hsmc.sim.compiled import unsupported_reason

    class Mine(SuperTwisting):
        pass

    comp = Scenario(parse_config(paper(KINDS["super_twisting"], dur=0.05))).components()
    assert unsupported_reason(comp) is None
    mine = dataclasses.replace(comp, controller=Mine(comp.controller.model))
    assert "Mine is not built in" in unsupported_reason(mine)


@pytest.mark.parametrize("change, field, words", [
    ({"kind": "super_twisting", "k1": -1.0}, "controller.k1", ">= 0"),
    ({"kind": "super_twisting", "k2": [1.0, 2.0, 3.0]}, "controller.k2", "2 values"),
    ({"kind": "pd_gravity", "kd": -1.0}, "controller.kd", ">= 0"),
    ({"kind": "pd_gravity", "k": 5.0}, "controller.kind", "does not take k"),
    ({"kind": "switching_tuning", "hysteresis": -0.1}, "controller.hysteresis", "greater than or equal"),
    ({"kind": "switching_tuning", "alpha": 0.0, "beta": 0.0}, "controller.beta", "both be 0"),
    ({"kind": "switching_tuning", "candidates": {"kind": "list", "thetas": [[1.0]]}},
     "controller.candidates.thetas[0]", "2 values"),
    ({"kind": "switching_tuning", "candidates": {"kind": "diagonal", "lower": -20.0, "upper": 10.0, "step": 0.5}},
     "controller.candidates", "Omega_delta"),
    ({"kind": "switching_tuning", "theta_hat0": 20.0}, "controller.theta_hat0", "Omega_delta"),
    ({"kind": "composite_adaptive", "gain_bound": 5.0}, "controller.gain_bound", ">= |P(0)|"),
    ({"kind": "composite_adaptive", "prediction_weight": -1.0}, "controller.prediction_weight", "greater than"),
    ({"kind": "composite_adaptive", "gamma": 0.0}, "controller.gamma", "> 0"),
    ({"kind": "concurrent_learning", "window": 0.0105}, "controller.window", "whole number"),
    ({"kind": "concurrent_learning", "stack_size": 0}, "controller.stack_size", "greater than or equal"),
    ({"kind": "concurrent_learning", "cl_gain": -1.0}, "controller.cl_gain", "greater than"),
])
def test_bad_baseline_config_names_the_field(change, field, words):
    with pytest.raises(ConfigError) as info:
        parse_config(paper(change))
    assert info.value.field == field, str(info.value)
    assert words in str(info.value)


def _toml(kind: str) -> str:
    extra = {"super_twisting": 'theta_hat = [4.0, 4.0]\n', "switching_tuning": 'k = 125.0\n'}.get(kind, "")
    return ('name = "b"\n[plant]\nrobot = "two_link_planar"\ntheta = [8.0, 8.0]\nq0 = [2.0, 2.0]\n'
            f'[controller]\nkind = "{kind}"\n{extra}[simulation]\nduration = 0.2\n')


def _cli(*args):
    from helpers import run_cli  # `hsmc ARGS` in this process, as a subprocess would report it
    env = dict(os.environ, COLUMNS="80", NO_COLOR="1")
    return run_cli(args, timeout=300, env=env)


def test_cli_runs_a_baseline_and_rejects_a_bad_one_in_one_line(tmp_path):
    good = tmp_path / "sta.toml"
    good.write_text(_toml("super_twisting"))
    proc = _cli("run", good, "--out", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "trajectory.csv").is_file()
    bad = tmp_path / "bad.toml"
    bad.write_text(_toml("switching_tuning").replace("k = 125.0", "k = 125.0\nhysteresis = -1.0"))
    proc = _cli("validate", bad)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "controller.hysteresis" in lines[0] and "Traceback" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_baseline_toml_validates(tmp_path, kind):
    from hsmc.study.config import load_config
    f = tmp_path / f"{kind}.toml"
    f.write_text(_toml(kind))
    assert load_config(f).controller.kind == kind


def test_compare_reports_the_baselines_gains():
    from hsmc.study.compare import gains_of
    sc = Scenario(parse_config(paper({"kind": "super_twisting", "k": 125.0}, dur=0.05)))
    g = gains_of(sc)
    assert g["kind"] == "super_twisting"
    np.testing.assert_allclose(g["applied"]["k1"], 125.0 / np.sqrt(0.7))
    np.testing.assert_allclose(g["applied"]["k2"], 2.0 * 125.0)
    g = gains_of(Scenario(parse_config(paper({"kind": "pd_gravity"}, dur=0.05))))
    np.testing.assert_allclose(g["applied"]["kp"], 30.0)
    assert "k" not in g["applied"]



@pytest.mark.parametrize("arm", ["paper", "ur5"])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_baselines_conform_to_the_controller_contract(kind, arm):
    from hsmc.testing import check_controller
    ctrl = dict(KINDS[kind])
    if arm == "ur5":
        ctrl.pop("theta_hat", None)
        data = ur5(ctrl, dur=0.1)
        if kind in ("switching_tuning", "composite_adaptive", "concurrent_learning"):
            data["controller"].update(lower=0.0, upper=5.0, delta=0.25)
            if kind == "switching_tuning":
                data["controller"]["candidates"] = {"kind": "grid", "lower": 0.0, "upper": 5.0, "step": 0.25}
    else:
        data = paper(ctrl, dur=0.1)
    report = check_controller(Scenario(parse_config(data)).components().controller, n_steps=120)
    assert report.passed
    assert {"step_pure", "state_untouched", "observation_untouched", "replay", "truth_unused"} <= set(report.checks_run)
