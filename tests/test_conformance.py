"""Conformance of every built-in controller to the contract of hsmc.control.controllers.

For each component: ``step`` is pure (same state and observation give the same output and
the same next state; neither the state nor the observation is modified), outputs have the
documented shapes, and components that do not declare ``requires_plant_truth`` run with
``theta_true = None``.  A replay from a saved state reproduces the run (branching).
"""

import dataclasses

import numpy as np
import pytest

from hsmc import Observation, Scenario

KINDS = {
    "computed_torque": {"kind": "computed_torque"},
    "smc": {"kind": "smc"},
    "adaptive_smc": {"kind": "adaptive_smc"},
    **{f"hybrid_{a}_{c}_{'adapt' if ad else 'fixed'}": {"kind": "hybrid", "adapt": ad, "supervisor": {"algorithm": a},
                                                       "criterion": {"kind": c}}
       for a in ("alg1", "alg2") for c in ("measured", "oracle") for ad in (True, False)},
}


def _flat(x):
    """Every array inside a (nested dataclass / tuple) state, for comparisons."""
    if x is None:
        return []
    if isinstance(x, np.ndarray):
        return [x]
    if dataclasses.is_dataclass(x):
        return [a for f in dataclasses.fields(x) for a in _flat(getattr(x, f.name))]
    if isinstance(x, tuple):
        return [a for v in x for a in _flat(v)]
    return [np.asarray(x)]


def _obs(k, rng, truth):
    q, dq = rng.normal(size=2), rng.normal(size=2)
    return Observation(k, k * 1e-3, q, dq, rng.normal(size=2), rng.normal(size=2), rng.normal(size=2),
                       np.array([8.0, 8.0]) if truth else None)


@pytest.mark.parametrize("name", list(KINDS))
def test_step_is_pure_and_well_shaped(name):
    ctrl = Scenario.from_dict({"controller": KINDS[name]}).components().controller
    truth = ctrl.requires_plant_truth
    assert truth == (name == "computed_torque" or "oracle" in name)
    rng = np.random.default_rng(0)
    state = ctrl.init(np.array([2.0, 2.0]), np.zeros(2), 1e-3)
    for k in range(120):  # past the dwell, so supervisors decide too
        obs = _obs(k, rng, truth)
        saved_state = [a.copy() for a in _flat(state)]
        saved_obs = [a.copy() for a in _flat(obs)]
        out1, next1 = ctrl.step(state, obs, 1e-3)
        out2, next2 = ctrl.step(state, obs, 1e-3)
        for a, b in zip(_flat(state), saved_state):
            np.testing.assert_array_equal(a, b)  # the input state is untouched
        for a, b in zip(_flat(obs), saved_obs):
            np.testing.assert_array_equal(a, b)  # so is the observation
        for a, b in zip(_flat(out1) + _flat(next1), _flat(out2) + _flat(next2)):
            np.testing.assert_array_equal(a, b)  # same inputs, same outputs
        assert out1.tau.shape == (2,) and out1.theta_hat.shape == (2,) and out1.e.shape == out1.s.shape == (2,)
        assert isinstance(out1.candidate, int) and out1.candidate >= 0
        assert np.all(np.isfinite(out1.tau))
        state = next1


@pytest.mark.parametrize("name", ["adaptive_smc", "hybrid_alg2_measured_adapt", "hybrid_alg1_oracle_adapt"])
def test_replay_from_a_saved_state_reproduces_the_run(name):
    """States are values: continuing from a state saved at sample 60 gives the same
    outputs as the uninterrupted run (a run can be replayed or branched)."""
    ctrl = Scenario.from_dict({"controller": KINDS[name]}).components().controller
    rng = np.random.default_rng(1)
    obs = [_obs(k, rng, ctrl.requires_plant_truth) for k in range(150)]
    state = ctrl.init(np.array([2.0, 2.0]), np.zeros(2), 1e-3)
    taus, saved = [], None
    for k, o in enumerate(obs):
        if k == 60:
            saved = state
        out, state = ctrl.step(state, o, 1e-3)
        taus.append(out.tau)
    state = saved
    for k in range(60, 150):
        out, state = ctrl.step(state, obs[k], 1e-3)
        np.testing.assert_array_equal(out.tau, taus[k])
