"""MuJoCo as an independent plant: the same closed loops, integrated by MuJoCo.

The MJCF arm (point masses at the link ends, no gravity) has eq. (4)'s dynamics; with
MuJoCo's own inertia matrix, forward dynamics and RK4 integration the closed loops agree
with hsmc's plant to rounding, which checks our model, integrator and hold timing
against an independent simulator.
"""

import numpy as np
import pytest

from hsmc import TwoLinkPlanar
from hsmc.paper.experiments import paper_scenario
from hsmc.models.mujoco_plant import MujocoTwoLink


def test_mujoco_arm_has_the_dynamics_of_eq_4():
    mj, ours = MujocoTwoLink(), TwoLinkPlanar()
    rng = np.random.default_rng(0)
    for _ in range(50):
        q, dq, tau = rng.uniform(-3, 3, 2), rng.normal(size=2), rng.normal(size=2) * 10
        theta = rng.uniform(0.5, 10, 2)
        np.testing.assert_allclose(mj.mass_matrix(q, theta), ours.mass_matrix(q, theta), atol=1e-10)
        np.testing.assert_allclose(mj.forward_dynamics(q, dq, tau, theta), ours.forward_dynamics(q, dq, tau, theta),
                                   rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("figure, run", [("fig3", "asmc"), ("fig3", "alg2"), ("fig1", "alg1")])
def test_closed_loop_on_mujoco_matches(figure, run):
    """20 s with a payload jump at 12 s: max |q difference| measured at ~1e-13."""
    sc = paper_scenario(figure, run).with_overrides({"simulation.duration": 20.0,
                                                     "events": [{"time": 12.0, "theta": [4.0, 4.0]}]})
    ours = sc.run()
    mj = sc.with_overrides({"plant.engine": "mujoco"}).run()
    assert mj.path == "general" and ours.path == "fast"
    assert np.abs(mj.q - ours.q).max() < 1e-9
    assert [(s.t, s.target) for s in mj.switches] == [(s.t, s.target) for s in ours.switches]
    assert len(ours.switches) > 0 or run == "asmc"
