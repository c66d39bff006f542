"""Cross-check against independent implementations of the same closed loop.

hsmc.paper.peers writes the adaptive-SMC loop in plain numpy as a continuous-time system for
scipy's solve_ivp and python-control's nlsys.  Our loop is sampled (zero-order hold at
T = 1 ms), so the two must agree to O(T): the gap must be small and halve with T.
"""

import numpy as np
import pytest

from hsmc import rms
from hsmc.paper.experiments import paper_scenario
from hsmc.paper.peers import python_control_asmc, solve_ivp_asmc


@pytest.fixture(scope="module")
def scenario():
    # Fig. 3's adaptive SMC (K = 125, jumps at 12 s), cut to 20 s to keep the test short
    return paper_scenario("fig3", "asmc").with_overrides({"simulation.duration": 20.0, "events": [
        {"time": 12.0, "theta": [4.0, 4.0]}]})


@pytest.fixture(scope="module")
def peer(scenario):
    return solve_ivp_asmc(scenario, rtol=1e-8, atol=1e-10)


def _gap(scenario, peer, period):
    ours = scenario.with_overrides({"simulation.dt": period, "simulation.control_period": period}).run()
    t, x = peer
    q_peer = np.array([np.interp(ours.t, t, x[:, j]) for j in range(2)]).T
    return ours, float(np.abs(ours.q - q_peer).max())


def test_sampled_loop_matches_continuous_peer(scenario, peer):
    ours, gap = _gap(scenario, peer, 1e-3)
    assert gap < 2e-3
    t, x = peer
    e_peer = x[:, 0:2] - x[:, 6:8]
    m = (t >= 14) & (t < 20)
    rms_peer = float(np.sqrt(np.mean(e_peer[m] ** 2)))
    assert abs(rms(ours, 14, 20) - rms_peer) < 0.05 * rms_peer
    np.testing.assert_allclose(ours.q_des, x[:, 6:8], atol=1e-7)  # the same reference (to the peer's rtol)


def test_gap_is_first_order_in_the_control_period(scenario, peer):
    _, gap1 = _gap(scenario, peer, 1e-3)
    _, gap2 = _gap(scenario, peer, 5e-4)
    assert 0.3 < gap2 / gap1 < 0.7


def test_python_control_peer_equals_solve_ivp_peer(scenario):
    short = scenario.with_overrides({"simulation.duration": 5.0, "events": []})
    t1, x1 = solve_ivp_asmc(short)
    t2, x2 = python_control_asmc(short)
    np.testing.assert_allclose(t1, t2)
    np.testing.assert_allclose(x1, x2, atol=1e-6)
