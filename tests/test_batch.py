"""Batches: same numbers as single runs, in input order, whatever the thread count."""

import json

import numpy as np
import pytest

from hsmc import Scenario, run_batch
from hsmc.paper.experiments import paper_scenario


def _sweep(n=6, seed=3):
    base = paper_scenario("fig3", "alg2").with_overrides({"simulation.duration": 8.0, "events": [
        {"time": 4.0, "theta": [3.0, 3.0]}]})
    rng = np.random.default_rng(seed)
    return [base.with_overrides({"plant.theta": rng.uniform(0.5, 10.0, 2).tolist()}) for _ in range(n)]


def test_batch_equals_single_runs_in_order():
    scs = _sweep()
    res = run_batch(scs, workers=2, keep_trajectories=True)
    assert len(res) == len(scs)
    for sc, m, tr in zip(scs, res.metrics, res.trajectories):
        single = sc.run()
        np.testing.assert_array_equal(tr.table(), single.table())
        assert m["rms_error"] == sc.metrics(single)["rms_error"]
    assert res.paths == ["fast"] * len(scs)
    assert len(set(res.column("rms_error"))) == len(scs)  # the runs really differ


def test_batch_deterministic_across_worker_counts():
    scs = _sweep(4, seed=7)
    a = run_batch(scs, workers=1).column("iae")
    b = run_batch(scs, workers=2).column("iae")
    assert a == b


def test_metrics_only_logging_gives_the_same_metrics():
    """Without trajectories the fast loop logs only what the metrics read: same numbers."""
    scs = _sweep(3, seed=11)
    light = run_batch(scs).metrics
    full = run_batch(scs, keep_trajectories=True).metrics
    assert json.dumps(light) == json.dumps(full)  # (NaN of empty windows compare equal as text)


def test_batch_reports_divergence_without_losing_the_others():
    good = paper_scenario("fig2", "asmc").with_overrides({"simulation.duration": 3.0})
    bad = Scenario.from_dict({"controller": {"kind": "smc", "boundary": "sign", "k": 1e6, "phi": 1e-6},
                              "simulation": {"duration": 3.0, "state_bound": 50.0}})
    res = run_batch([good, bad, good])
    assert [m["diverged"] for m in res.metrics] == [False, True, False]
    assert "diverged at t =" in res.metrics[1]["message"]
    assert res.metrics[0]["rms_error"] == res.metrics[2]["rms_error"]


def test_checkpoint_resumes_without_rerunning(tmp_path):
    """Finished runs are read back from the checkpoint, even after a torn last line."""
    scs = _sweep(4, seed=5)
    ck = tmp_path / "sweep.jsonl"
    full = run_batch(scs, checkpoint=ck)
    assert full.resumed == 0 and len(ck.read_text().splitlines()) == 4
    again = run_batch(scs, checkpoint=ck)
    assert again.resumed == 4
    assert json.dumps(again.metrics) == json.dumps(full.metrics)
    # a crash after two runs, in the middle of writing the third line
    lines = ck.read_text().splitlines()
    ck.write_text("\n".join(lines[:2]) + "\n" + lines[2][:40])
    with pytest.warns(RuntimeWarning, match="torn last line"):
        resumed = run_batch(scs, checkpoint=ck)
    assert resumed.resumed == 2
    assert json.dumps(resumed.metrics) == json.dumps(full.metrics)


def test_checkpoint_entry_of_a_changed_scenario_is_not_reused(tmp_path):
    scs = _sweep(2, seed=9)
    ck = tmp_path / "sweep.jsonl"
    run_batch(scs, checkpoint=ck)
    changed = [scs[0], scs[1].with_overrides({"plant.theta": [1.0, 1.0]})]
    res = run_batch(changed, checkpoint=ck)
    assert res.resumed == 1
    assert res.metrics[1]["rms_error"] == changed[1].metrics(changed[1].run())["rms_error"]


def test_dask_client_gives_the_same_metrics():
    import distributed  # installed by the test extras (hsmc[cluster])

    scs = _sweep(3, seed=13)
    local = run_batch(scs)
    with distributed.Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        remote = run_batch(scs, client=client)
    assert json.dumps(remote.metrics) == json.dumps(local.metrics)
