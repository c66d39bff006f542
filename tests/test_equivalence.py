"""The compiled fast path and the general Python path give the same trajectory.

Both call the same compiled control sample (hsmc.control._step), so the trajectories agree
to rounding; the test demands 1e-9 on every logged signal and the same switch log, over
a matrix of every built-in combination, switching runs and parameter jumps included.
The general path hands the true theta only to components that declare
requires_plant_truth, so equality also shows the fast path's measured runs use none.
"""

import itertools
from pathlib import Path

import numpy as np
import pytest

import numba

from hsmc import Robot, Scenario, TwoLinkPlanar
from hsmc.sim import _loop
from hsmc.sim import compiled as fastpath

BASE = {
    "plant": {"theta": [8.0, 8.0], "q0": [2.0, 2.0], "dq0": [0.0, 0.0]},
    "simulation": {"duration": 6.0},
    "events": [{"time": 2.5, "theta": [4.0, 4.0]}, {"time": 4.5, "theta": [2.0, 2.0]}],
}

CONTROLLERS = {
    "computed_torque": {"kind": "computed_torque"},
    "smc_sat": {"kind": "smc", "theta_hat": [1.0, 2.0]},
    "smc_sign": {"kind": "smc", "boundary": "sign", "k": 5.0},
    "asmc": {"kind": "adaptive_smc", "gamma": [10.0, 20.0]},
    "asmc_limited": {"kind": "adaptive_smc", "tau_max": [60.0, 30.0], "k": 125.0},
}
HYBRID = [
    dict(algorithm=a, criterion=c, judge=j, adapt=ad)
    for a, c, j, ad in itertools.product(("alg1", "alg2"), ("measured", "oracle"), (None, "estimate", "candidate"),
                                         (True, False))
    if not (j is not None and ad is False)
]


def _hybrid(algorithm, criterion, judge, adapt):
    sup = {"algorithm": algorithm}
    if judge:
        sup["judge"] = judge
    return {"kind": "hybrid", "adapt": adapt, "supervisor": sup, "criterion": {"kind": criterion}}


CASES = list(CONTROLLERS.items()) + [
    (f"hybrid_{h['algorithm']}_{h['criterion']}_{h['judge']}_{'adapt' if h['adapt'] else 'fixed'}", _hybrid(**h))
    for h in HYBRID
]
CASES.append(("hybrid_alg1_max_passes", {"kind": "hybrid", "supervisor": {"algorithm": "alg1", "max_passes": 1,
              "dwell": 0.01}, "candidates": {"kind": "list", "thetas": [[1.0, 1.0], [2.0, 2.0], [3.0, 5.0]]}}))
CASES.append(("hybrid_measured_noisy", {"kind": "hybrid", "supervisor": {"algorithm": "alg2"}}))
# the measured criterion with instruments at the reference (control._step contract 2d), with noise and the re-evaluation
CASES.append(("hybrid_instruments_noisy", {"kind": "hybrid", "supervisor": {"algorithm": "alg2", "reevaluate": True},
              "criterion": {"kind": "measured", "instruments": "reference", "forgetting": 5.0}}))
CASES.append(("hybrid_instruments_order2_noisy", {"kind": "hybrid", "supervisor": {"algorithm": "alg2"},
              "criterion": {"kind": "measured", "instruments": "reference", "filter_order": 2}}))
CASES.append(("hybrid_grid_sigma", {"kind": "hybrid", "candidates": {"kind": "grid", "lower": [0.5, 0.5],
              "upper": [10.5, 10.5], "step": [1.0, 0.5], "k": [20.0, 10.0]},
              "supervisor": {"algorithm": "alg2", "sigma": 0.2, "dead_zone": 0.0, "dwell": 0.05}}))


@pytest.mark.parametrize("name, controller", CASES, ids=[c[0] for c in CASES])
def test_fast_equals_general(name, controller):
    sc = Scenario.from_dict({**BASE, "controller": controller})
    if name.endswith("noisy"):
        sc = sc.with_overrides({"simulation.noise": {"q": 1e-3, "dq": 1e-2, "seed": 4}})
    fast = sc.run(path="fast")
    general = sc.run(path="general")
    assert fast.path == "fast" and general.path == "general"
    assert fast.table().shape == general.table().shape
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    assert [(s.t, s.source, s.target) for s in fast.switches] == [(s.t, s.source, s.target) for s in general.switches]
    for a, b in zip(fast.switches, general.switches):
        np.testing.assert_allclose([a.vdot, a.v, a.score_from, a.score_to], [b.vdot, b.v, b.score_from, b.score_to],
                                   rtol=1e-9, equal_nan=True)


def test_matrix_exercises_switching():
    """The matrix is not vacuous: hybrid runs do switch, and across the jumps."""
    sc = Scenario.from_dict({**BASE, "controller": _hybrid("alg2", "measured", None, True)})
    tr = sc.run(path="fast")
    assert len(tr.switches) >= 2
    assert any(s.t > 2.5 for s in tr.switches)


def test_divergence_same_on_both_paths():
    """A run that blows up stops at the same sample on both paths, marked diverged."""
    sc = Scenario.from_dict({**BASE, "controller": {"kind": "smc", "boundary": "sign", "k": 1e6, "phi": 1e-6},
                             "simulation": {"duration": 2.0, "state_bound": 50.0}, "events": []})
    fast = sc.run(path="fast", raise_on_divergence=False)
    general = sc.run(path="general", raise_on_divergence=False)
    assert fast.diverged and general.diverged
    assert fast.t.size == general.t.size < 2000
    np.testing.assert_allclose(fast.table(), general.table(), rtol=0, atol=1e-9)
    assert "diverged at t =" in fast.message and fast.message == general.message


def test_auto_path_choice():
    sc = Scenario.from_dict({**BASE, "controller": {"kind": "adaptive_smc"}})
    assert sc.run().path == "fast"
    assert Scenario.from_dict({**BASE, "controller": {"kind": "adaptive_smc"},
                               "simulation": {"duration": 6.0, "path": "general"}}).run().path == "general"


class _RegressorOnlyRobot(Robot):
    """A user's robot: only the regressor (the paper's arm), everything else derived."""

    n, p = 2, 2

    def regressor(self, q, dq, v, a):
        return TwoLinkPlanar().regressor(q, dq, v, a)


def test_user_components_fall_back_to_the_general_path():
    """A scenario with a user's own robot or controller still runs (general path), and
    agrees with the built-in fast path on the same physics."""
    sc = Scenario.from_dict({**BASE, "controller": {"kind": "adaptive_smc"}, "simulation": {"duration": 3.0},
                             "events": []})
    fast = sc.run()
    mine = sc.with_components(robot=_RegressorOnlyRobot())
    assert fastpath.unsupported_reason(mine.components()) is not None
    tr = mine.run()
    assert tr.path == "general"
    np.testing.assert_allclose(tr.table(), fast.table(), rtol=0, atol=1e-8)
    with pytest.raises(ValueError, match="fast path cannot run"):
        mine.run(path="fast")


def test_compiled_code_is_cached_on_disk():
    """numba's cache files for the loop exist in hsmc's cache folder, keyed on a hash of
    every compiled source (hsmc._jit), and a new process loads the loop from them instead
    of compiling it (numba's own counters: a cache hit, no miss).  numba checks a cache
    entry against a hash of the source's content, not its time stamp."""
    import json
    import subprocess
    import sys
    Scenario.from_dict({**BASE, "controller": {"kind": "adaptive_smc"}}).run()  # cached by now
    root = Path(numba.config.CACHE_DIR)
    assert root.name.startswith("hsmc-")
    assert list(root.rglob("_loop.run-*.nbi")), "no numba cache index for the compiled loop"
    assert list(root.rglob("_loop.run-*.nbc"))
    code = ("import json, numba; from hsmc import Scenario; from hsmc.sim import _loop; "
            f"Scenario.from_dict({{**{BASE!r}, 'controller': {{'kind': 'adaptive_smc'}}}}).run(); "
            "s = _loop.run.stats; print(json.dumps([sum(s.cache_hits.values()), sum(s.cache_misses.values()), "
            "numba.config.CACHE_DIR]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    hits, misses, cache_dir = json.loads(proc.stdout.strip().splitlines()[-1])
    assert (hits, misses, cache_dir) == (1, 0, str(root))
