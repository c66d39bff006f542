"""Closed-loop behaviour of the controllers (eq. 2 / eq. 5 with the outer Sat[.]).

Runs go through ``hsmc.Scenario.from_dict``; the config defaults are the paper's settings
(plant theta = (8, 8), q(0) = (2, 2), square wave of period 8 s through the wn = 2
prefilter, lambda = 2, Kd = 15, K = 15, phi = 0.7, Gamma = 10, 1 ms control and RK4 step).
"""

from __future__ import annotations

import numpy as np
import pytest

import hsmc

LIMIT = [100.0, 50.0]  # N m per joint; the unlimited runs below peak at about 360 / 160-200


def run(controller, path=None, **sections):
    """Simulate a scenario built from the defaults plus ``controller`` and other sections."""
    data = {"controller": controller, **sections}
    return hsmc.Scenario.from_dict(data).run(path=path)


def max_abs_error(traj, start, stop):
    return float(np.abs(traj.e[traj.window(start, stop)]).max())


# ----------------------------------------------------------------------------------------
# Torque limit Sat[.] of eq. (5)
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["fast", "general"])
@pytest.mark.parametrize("kind", ["adaptive_smc", "computed_torque", "hybrid"])
def test_torque_limit_is_never_exceeded(kind, path):
    """With controller.tau_max set, |tau_j| <= tau_max_j at every sample of a 5 s run
    (and the limit is active: the same run without it exceeds it on both joints)."""
    sim = {"duration": 5.0}
    free = run({"kind": kind}, path=path, simulation=sim)
    limited = run({"kind": kind, "tau_max": LIMIT}, path=path, simulation=sim)
    assert free.status == limited.status == "ok"
    peak_free = np.abs(free.tau).max(axis=0)
    peak_limited = np.abs(limited.tau).max(axis=0)
    assert np.all(peak_free > np.array(LIMIT) * 1.5), peak_free
    assert np.all(peak_limited <= np.array(LIMIT)), peak_limited
    # the limit binds for a good part of the transient (torque exactly at the limit)
    at_limit = np.mean(np.abs(limited.tau) == np.array(LIMIT), axis=0)
    assert np.all(at_limit > 0.05), at_limit


def test_torque_limit_scalar():
    """A scalar tau_max applies to every joint."""
    tr = run({"kind": "adaptive_smc", "tau_max": 40.0}, simulation={"duration": 3.0})
    assert np.abs(tr.tau).max() <= 40.0
    assert np.abs(tr.tau).max() == 40.0


# ----------------------------------------------------------------------------------------
# Tracking: classical vs adaptive SMC vs computed torque (paper's Section II and IV)
# ----------------------------------------------------------------------------------------


def test_classical_smc_with_zero_estimate_tracks_poorly():
    """Classical SMC (eq. 2) with theta_hat fixed at 0 and K = 15 on theta = (8, 8),
    paper's square wave: RMS error over [0, 40) above 0.5 rad (measured: 0.744)."""
    tr = run({"kind": "smc", "theta_hat": 0.0, "k": 15.0})
    assert tr.status == "ok"
    assert np.array_equal(tr.theta_hat, np.zeros_like(tr.theta_hat))  # never adapts
    assert hsmc.rms(tr, 0.0, 40.0) > 0.5


def test_adaptive_smc_tracks_well_after_learning():
    """Adaptive SMC, Gamma = 10: RMS error over [10, 40) below 0.01 rad (measured: 0.0052);
    the estimate stays inside Omega_delta = [-10.5, 10.5]."""
    tr = run({"kind": "adaptive_smc", "gamma": 10.0})
    assert tr.status == "ok"
    assert hsmc.rms(tr, 10.0, 40.0) < 0.01
    assert np.all(np.abs(tr.theta_hat) <= 10.5)
    # it had something to learn: the error at the start is the full initial error
    assert hsmc.rms(tr, 0.0, 2.0) > 0.5


CONSTANT = {"kind": "sinusoid", "amplitude": 0.0, "offset": [0.5, -0.3]}
E0_PLANT = {"q0": [2.5, 1.7], "dq0": [0.0, 0.0]}  # e(0) = (2, 2) from the constant reference


def test_computed_torque_regulation_decays_at_the_slowest_mode():
    """Computed torque with known theta on a constant reference from e(0) = 2: in
    continuous time M dS/dt + C S = -(Kd + K/phi) S, so V = S^T M S / 2 decays at the rate
    2 (Kd + K/phi) / lambda_max(M) ~= 1.59 /s near q_d (slowest mode), and |e| with half
    that rate, reaching < 1e-6 only after ~18 s with the paper's gains.

    (With the paper's gains max |e| over [10, 12) is ~6.7e-4, not < 1e-6: that needs a
    stiffer loop, next test.)"""
    sim = {"duration": 22.0}
    tr = run({"kind": "computed_torque"}, reference=CONSTANT, plant=E0_PLANT, simulation=sim)
    np.testing.assert_allclose(tr.e[0], [2.0, 2.0], rtol=1e-12)
    k_lin = 15.0 + 15.0 / 0.7
    lam_max = np.linalg.eigvalsh(hsmc.TwoLinkPlanar().mass_matrix(np.array([0.5, -0.3]), np.array([8.0, 8.0]))).max()
    i, j = 5000, 15000
    rate = np.log(tr.V[i] / tr.V[j]) / ((j - i) * 1e-3)
    assert rate == pytest.approx(2 * k_lin / lam_max, rel=0.01)
    assert 1e-4 < max_abs_error(tr, 10.0, 12.0) < 1e-3
    assert max_abs_error(tr, 20.0, 22.0) < 1e-6


def test_computed_torque_stiff_loop_converges_within_10s():
    """Computed torque with known theta and a stiffer linear gain (Kd = 100, so
    2 (Kd + K/phi)/lambda_max ~= 5.3 /s): from e(0) = 2 on a constant reference,
    max |e| over [10, 12) < 1e-6 (measured 1.1e-8)."""
    tr = run({"kind": "computed_torque", "kd": 100.0}, reference=CONSTANT, plant=E0_PLANT,
             simulation={"duration": 12.0})
    assert max_abs_error(tr, 0.0, 0.1) == pytest.approx(2.0)
    assert max_abs_error(tr, 10.0, 12.0) < 1e-6


def test_computed_torque_square_wave_floor_is_zero_order_hold():
    """On the square-wave reference computed torque does not converge to zero: the torque
    held over each 1 ms period leaves a periodic error floor that is first order in the
    control period T.  Measured (paper's gains, steady state over [16, 24)): peak
    max |e| = 1.22e-3, about 1.18 s after each edge (8e-5 at the edge sample itself), RMS
    5.6e-4; at T = 0.5 ms both halve (peak 6.1e-4), at T = 0.1 ms peak 1.2e-4.
    In continuous time the error dynamics with known theta are autonomous (the floor
    would be 0), so the floor is the ZOH's."""
    tr1 = run({"kind": "computed_torque"}, simulation={"duration": 24.0})
    tr2 = run({"kind": "computed_torque"}, simulation={"duration": 24.0, "dt": 5e-4, "control_period": 5e-4})
    peak1, peak2 = max_abs_error(tr1, 16.0, 24.0), max_abs_error(tr2, 16.0, 24.0)
    assert 1.0e-3 < peak1 < 1.5e-3
    assert 1.9 < peak1 / peak2 < 2.1
    assert 4e-4 < hsmc.rms(tr1, 16.0, 24.0) < 7e-4


# ----------------------------------------------------------------------------------------
# Determinism
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("path,duration", [("fast", 40.0), ("general", 4.0)])
def test_same_scenario_twice_is_bit_identical(path, duration):
    """Running the same hybrid scenario (measured criterion, Algorithm 2, a jump of the
    plant) twice gives bit-identical trajectories and switch logs."""
    data = {"controller": {"kind": "hybrid"}, "simulation": {"duration": duration},
            "events": [{"time": duration / 2, "theta": [4.0, 4.0]}]}
    sc = hsmc.Scenario.from_dict(data)
    a, b = sc.run(path=path), sc.run(path=path)
    assert a.path == b.path == path
    ta, tb = a.table(), b.table()
    assert ta.shape == tb.shape and ta.shape[0] == int(round(duration / 1e-3))
    assert ta.tobytes() == tb.tobytes()
    assert a.switch_table() == b.switch_table()
    assert len(a.switches) > 0  # the supervisor did something in these runs
