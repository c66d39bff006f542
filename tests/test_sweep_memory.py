"""A long sweep's memory does not grow with its runs: ``run_batch(hold=False)`` keeps each
run's outcome, not its metrics, and ``hsmc sweep`` streams results.parquet and
summary.json from sweep.jsonl, giving the tables the in-memory batch gives."""

import gc
import json
import tracemalloc

import pyarrow.parquet as pq
import pytest

from hsmc import Scenario
from hsmc.paper.experiments import config_path
from hsmc.study.batch import checkpoint_records, run_batch, write_checkpoint_parquet
from hsmc.study.sweep import Axis, Sweep, summarize


def _sweep(runs, grid=True, low=-5.0):
    base = Scenario.from_toml(config_path("fig3", "alg2")).with_overrides(
        {"simulation.duration": 0.6, "events.0.time": 0.2, "events.1.time": 0.4,
         "metrics.windows": {"first": [0.0, 0.3], "late": [0.3, 0.6], "after": [1.0, 2.0]}})
    axes = [Axis("plant.theta", dist="uniform", params=(low, 10.0)),  # theta < 0: a config error
            Axis("events.*.theta", dist="uniform", params=(0.5, 10.0))]
    if grid:
        axes.append(Axis("controller.candidates", grid=({"kind": "diagonal"},
                                                        {"kind": "list", "thetas": [[1.0, 1.0], [8.0, 8.0]]})))
    return Sweep(base, axes, runs, seed=4)


def test_streamed_tables_are_the_in_memory_ones(tmp_path):
    sw = _sweep(6)
    held = run_batch(sw.points(), total=sw.total, workers=2, checkpoint=tmp_path / "held.jsonl")
    ck = tmp_path / "slim.jsonl"
    # a record of another sweep version at index 0 (another id) comes first: it must not be used
    rec = json.loads((tmp_path / "held.jsonl").read_text().splitlines()[0])
    rec.update(index=0, id="0" * 16, metrics={**rec["metrics"], "rms_error": 123.0})
    ck.write_text(json.dumps(rec) + "\n")
    half = run_batch(list(sw.points())[:5], total=5, workers=1, checkpoint=ck, hold=False)  # then resumed
    slim = run_batch(sw.points(), total=sw.total, workers=2, checkpoint=ck, hold=False)
    assert slim.resumed == 5 and half.done == 5
    statuses = held.statuses
    assert statuses.count("error") >= 1 and statuses.count("ok") >= 6 and slim.statuses == statuses
    assert slim.errors == held.errors and slim.ids == held.ids
    # what the slim result keeps: the outcome, not the metrics or the drawn values
    assert all(set(m) <= {"status", "diverged", "error"} for m in slim.metrics) and slim.drawn == [{}] * 12

    n = write_checkpoint_parquet(ck, tmp_path / "r.parquet", slim.ids, rows_per_group=5)
    streamed = pq.read_table(tmp_path / "r.parquet")
    want = held.to_arrow()
    assert n == 12 and streamed.schema.equals(want.schema, check_metadata=False)
    assert streamed.to_pylist() == want.to_pylist()
    assert "x.controller.candidates" in streamed.column_names and 123.0 not in streamed.column("m.rms_error")
    assert summarize(r["metrics"] for r in checkpoint_records(ck, slim.ids)) == summarize(held.metrics)
    assert [r["index"] for r in checkpoint_records(ck, slim.ids)] == list(range(12))


def test_an_empty_table_is_written_with_its_fixed_columns(tmp_path):
    ck = tmp_path / "c.jsonl"
    ck.write_text("")
    assert write_checkpoint_parquet(ck, tmp_path / "r.parquet", []) == 0
    assert pq.read_table(tmp_path / "r.parquet").column_names == ["run_id", "status", "error"]


def _retained(runs, hold, tmp_path):
    """Bytes still allocated after a batch of ``runs`` runs, its result kept."""
    sw = _sweep(runs, grid=False, low=0.5)
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    res = run_batch(sw.points(), total=sw.total, workers=2, checkpoint=tmp_path / f"{runs}{hold}.jsonl", hold=hold)
    gc.collect()
    after = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert res.done == runs
    return after - before


@pytest.mark.slow
def test_a_sweep_without_held_metrics_keeps_a_few_hundred_bytes_per_run(tmp_path):
    run_batch(_sweep(4, grid=False).points(), total=4, checkpoint=tmp_path / "warm.jsonl")
    per_run_slim = (_retained(300, False, tmp_path) - _retained(100, False, tmp_path)) / 200
    per_run_held = (_retained(300, True, tmp_path) - _retained(100, True, tmp_path)) / 200
    # slim: the run's id and list slots, and what each call of the compiled loop leaves
    # allocated (measured 90-300 B, outside the batch); held: every metric, ~4 kB
    assert per_run_slim < 800, per_run_slim
    assert per_run_held > 4 * per_run_slim, (per_run_held, per_run_slim)


def test_hold_false_needs_a_checkpoint():
    with pytest.raises(ValueError, match="needs a checkpoint"):
        run_batch([], hold=False)
