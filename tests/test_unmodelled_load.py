"""The unmodelled load (``[plant.load]``, issue 16 item 1): the plant carries an extended body
of the mass theta while the model (and every candidate) takes it for the point mass of
``[plant.payload]``.  Runs on the general path (the compiled loop runs one robot)."""

import numpy as np
import pytest

from hsmc import ConfigError, Scenario
from hsmc.models.serial_chain import SerialChain, example_model

UR5 = "src/hsmc/configs/ur5_payload.toml"


def test_an_extended_load_is_the_same_body_as_its_ten_parameters():
    """with_payload(mass, com, gyration) at theta = m is the load whose 10 inertial parameters
    are (m, m c, I about the frame origin = m diag(k^2) + m (|c|^2 I - c c^T)): the same M(q) and
    bias as the 'inertia' parameterisation of that body."""
    model = example_model("ur5")
    com, k, m = np.array([0.05, -0.02, 0.08]), np.array([0.07, 0.08, 0.1]), 2.5
    ext = SerialChain.with_payload(model, frame="tool0", com=com, gyration=k)
    full = SerialChain.with_payload(model, frame="tool0", parameters="inertia")
    ic = m * np.diag(k ** 2) + m * (com @ com * np.eye(3) - np.outer(com, com))
    pi = np.array([m, *(m * com), ic[0, 0], ic[0, 1], ic[1, 1], ic[0, 2], ic[1, 2], ic[2, 2]])
    rng = np.random.default_rng(5)
    for q, dq in rng.normal(size=(3, 2, 6)):
        np.testing.assert_allclose(ext.mass_matrix(q, [m]), full.mass_matrix(q, pi), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ext.inverse_dynamics(q, dq, dq, [m]), full.inverse_dynamics(q, dq, dq, pi),
                                   rtol=1e-12, atol=1e-12)
    point = SerialChain.with_payload(model, frame="tool0", com=com)
    q = rng.normal(size=6)
    diff = ext.mass_matrix(q, [m]) - point.mass_matrix(q, [m])
    assert np.abs(diff).max() > 1e-3  # the body's own inertia is what the point mass lacks


def test_the_plant_carries_the_load_the_model_does_not():
    """A run with [plant.load] takes the general path (auto; 'fast' is refused naming why), its
    plant is the extended body and the controller's model the point mass; a 10 cm radius of
    gyration costs the hybrid controller accuracy but not the identification of the mass
    (measured: RMS 4.3e-4 against 9.1e-5 rad after the pick-up, estimate 2.997 kg for 3)."""
    settings = ["simulation.duration=8.0", "events=[{time = 2.0, theta = [3.0]}]",
                "metrics.windows={after = [3.0, 8.0]}"]
    point = Scenario.from_toml(UR5, settings=settings)
    sc = Scenario.from_toml(UR5, settings=settings + ["plant.load.gyration=[0.1, 0.1, 0.1]"])
    comp = sc.components()
    assert comp.robot is not comp.controller.model and comp.robot.payload["gyration"] == [0.1, 0.1, 0.1]
    tr, ref = sc.run(), point.run()
    assert tr.path == "general" and ref.path == "fast"
    rms, rms0 = (s.metrics(t)["windows"]["after"]["rms_error"] for s, t in ((sc, tr), (point, ref)))
    assert rms > 2.0 * rms0, (rms, rms0)
    assert abs(tr.theta_hat[-1, 0] - 3.0) < 0.05, tr.theta_hat[-1]
    with pytest.raises(ValueError, match="different robots"):
        sc.run(path="fast")


@pytest.mark.parametrize("settings, field", [
    (["plant.load.gyration=[-0.1, 0.0, 0.0]"], "plant.load.gyration"),
    (["plant.load.gyration=[0.1, 0.0]"], "plant.load.gyration"),
    (["plant.load.gyration=[0.3, 0.1, 0.1]"], "plant.load.gyration"),  # no body: 0.09 > 0.01 + 0.01
    (["plant.load.gyration=[0.1, 0.1, 0.1]", "simulation.path=fast"], "simulation.path"),
    (["plant.load.com=[0.0, 0.0, 0.05]", "plant.payload.parameters=mass_com", "plant.theta=[0, 0, 0, 0]",
      "events=[]", "controller.candidates.kind=list", "controller.candidates.thetas=[[0, 0, 0, 0]]"], "plant.load"),
    (["plant.load.gyration=[0.1, 0.1, 0.1]", "plant.engine=mujoco"], "plant.load"),
])
def test_bad_load_names_the_field(settings, field):
    with pytest.raises(ConfigError) as err:
        Scenario.from_toml(UR5, settings=settings)
    assert str(err.value).split(": ", 1)[1].startswith(field), str(err.value)


def test_the_paper_arm_has_no_load():
    from hsmc.paper.experiments import paper_scenario
    with pytest.raises(ConfigError, match="plant.load: is for URDF arms"):
        paper_scenario("fig3", "alg2").with_overrides({"plant.load": {"gyration": [0.1, 0.1, 0.1]}})
