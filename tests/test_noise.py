"""Measurement noise: seeded, deterministic, and the measured criterion's robustness to it."""

import numpy as np
import pytest

from hsmc import ConfigError, rms
from hsmc.paper.experiments import paper_scenario


def _fig3(noise, run="alg2"):
    return paper_scenario("fig3", run).with_overrides({"simulation.noise": noise})


def test_same_seed_same_numbers_other_seed_other_numbers():
    a = _fig3({"q": 1e-3, "dq": 1e-2, "seed": 7}).run()
    b = _fig3({"q": 1e-3, "dq": 1e-2, "seed": 7}).run()
    c = _fig3({"q": 1e-3, "dq": 1e-2, "seed": 8}).run()
    np.testing.assert_array_equal(a.table(), b.table())
    assert np.abs(a.table() - c.table()).max() > 1e-6


def test_zero_noise_is_exactly_the_noise_free_run():
    quiet = paper_scenario("fig3", "alg2").run()
    zero = _fig3({"q": 0.0, "dq": 0.0, "seed": 3}).run()
    np.testing.assert_array_equal(quiet.table(), zero.table())


def test_logged_error_is_the_true_error_not_the_measured_one():
    tr = _fig3({"q": 1e-2, "dq": 0.0, "seed": 1}).run()
    np.testing.assert_array_equal(tr.e, tr.q - tr.q_des)


def test_measured_criterion_keeps_fig3_claims_under_small_noise():
    """sigma_q = 1e-4 rad, sigma_dq = 1e-3 rad/s (a good encoder and a filtered velocity):
    the Fig. 3 claims still hold with the measured criterion (measured: 17x and 35x)."""
    noise = {"q": 1e-4, "dq": 1e-3, "seed": 1}
    h, a = _fig3(noise).run(), _fig3(noise, "asmc").run()
    assert rms(a, 16, 30) >= 10 * rms(h, 16, 30)
    assert rms(a, 34, 40) >= 10 * rms(h, 34, 40)
    assert h.candidate[-1] == 25


def test_noise_std_validated():
    with pytest.raises(ConfigError) as info:
        _fig3({"q": -1e-3})
    assert info.value.field == "simulation.noise.q"
    with pytest.raises(ConfigError) as info:
        _fig3({"dq": [1e-3, 1e-3, 1e-3]})
    assert info.value.field == "simulation.noise.dq"
