"""Any URDF manipulator through Pinocchio: UR5 (example-robot-data, shipped offline).

The Slotine-Li regressor built by polarisation from Pinocchio's joint-torque regressor is
checked against Pinocchio's own CRBA, Coriolis matrix and gravity; dM/dt - 2C is
skew-symmetric; and the paper's adaptive SMC closes the loop on the 6-joint arm on the
general path, with a plant heavier than the model (a payload on the last body).
"""

import numpy as np
import pinocchio as pin
import pytest

import example_robot_data as erd
import hsmc
from hsmc.models.pinocchio_robot import PinocchioRobot


@pytest.fixture(scope="module")
def ur5():
    return PinocchioRobot(erd.load("ur5").model, name="ur5")


def test_regressor_matches_pinocchio_dynamics(ur5):
    model, data = ur5.model, ur5.model.createData()
    theta = ur5.nominal_theta()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = pin.randomConfiguration(model)
        dq, v, a = rng.normal(size=(3, ur5.n))
        m = pin.crba(model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        c = pin.computeCoriolisMatrix(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        expected = m @ a + c @ v + g
        np.testing.assert_allclose(ur5.regressor(q, dq, v, a) @ theta, expected, atol=1e-10 * np.abs(expected).max())
        np.testing.assert_allclose(ur5.mass_matrix(q, theta), m, atol=1e-10)
        np.testing.assert_allclose(ur5.coriolis_matrix(q, dq, theta), c, atol=1e-10)
        acc = ur5.forward_dynamics(q, dq, expected - c @ v + c @ dq, theta)
        np.testing.assert_allclose(acc, a, atol=1e-8)


def test_mdot_minus_2c_is_skew(ur5):
    theta = ur5.nominal_theta()
    rng = np.random.default_rng(1)
    q, dq = pin.randomConfiguration(ur5.model), rng.normal(size=ur5.n)
    eps = 1e-6
    mdot = (ur5.mass_matrix(q + eps * dq, theta) - ur5.mass_matrix(q - eps * dq, theta)) / (2 * eps)
    s = mdot - 2 * ur5.coriolis_matrix(q, dq, theta)
    assert np.abs(s + s.T).max() < 1e-6


def test_adaptive_smc_tracks_on_ur5_with_a_payload(ur5):
    """ASMC (Gamma = 2 on all 60 parameters, theta_hat0 = the URDF's) on a plant whose
    last body carries +1 kg: over the last second of a 3 s run its tracking error is
    small and at least 10x below the classical SMC's with the same (wrong) fixed model."""
    nominal = ur5.nominal_theta()
    plant_theta = nominal.copy()
    plant_theta[-10] += 1.0  # +1 kg on the last body, at its joint origin
    ref = hsmc.Sinusoid(amplitude=(0.3,) * 6, omega=(1.0,) * 6, phase=(0.0,) * 6, offset=(0.0, -1.0, 1.0, 0.0, 1.0, 0.0))
    timing = hsmc.Timing(duration=3.0, dt=0.001, control_period=0.001)
    span = np.abs(nominal) + 1.0
    q0 = np.array([0.0, -1.0, 1.0, 0.0, 1.0, 0.0])
    # gains scaled by each joint's inertia: the wrist inertias are ~100x the shoulder's smaller
    m_diag = np.diag(ur5.mass_matrix(q0, nominal))
    common = dict(lam=5.0, kd=40.0 * m_diag, k=2.0 * m_diag, phi=0.05)
    asmc = hsmc.AdaptiveSMC(ur5, gamma=2.0, theta_hat0=nominal, lower=nominal - span, upper=nominal + span,
                            delta=0.1, **common)
    smc = hsmc.ClassicalSMC(ur5, theta_hat=nominal, **common)
    runs = {name: hsmc.simulate(ur5, plant_theta, q0 + 0.05, np.zeros(6), ref, c, timing)
            for name, c in (("asmc", asmc), ("smc", smc))}
    assert runs["asmc"].path == "general"
    # measured: 1.3e-4 rad (adaptive) vs 4.8e-3 rad (fixed, wrong model)
    assert hsmc.rms(runs["asmc"], 2.0, 3.0) < 1e-3
    assert hsmc.rms(runs["smc"], 2.0, 3.0) > 10 * hsmc.rms(runs["asmc"], 2.0, 3.0)
