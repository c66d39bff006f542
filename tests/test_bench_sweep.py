"""The 10,000-run sweep of ``make bench`` (hsmc.bench.sweep_bench), in a quick version so
that it cannot rot: the run count, the records, the drawn values (the initial theta and
every event's theta, in [0.5, 10]) and the statuses, not its speed (timings are the
benchmark's, never a unit test's)."""

import numpy as np
import pyarrow.parquet as pq

from hsmc import bench


def test_the_sweep_benchmark_runs_every_run_and_draws_every_theta(tmp_path):
    r = bench.sweep_bench(24, workers=2, out=tmp_path / "sweep", marks=(8,))
    assert (r["runs"], r["done"], r["records"], r["ok"], r["diverged"], r["errors"]) == (24, 24, 24, 24, 0, 0)
    assert 0 < r["cpu_s"] and 0 < r["wall_s"]
    assert r["table"] == "results.parquet" and set(r["rss_mb"]) == {8, 24, "tables"}
    assert all(v > 0 for v in r["rss_mb"].values()) and r["peak_rss_mb"] >= max(r["rss_mb"].values())
    keys = ["x.plant.theta.0", "x.plant.theta.1", "x.events.0.theta.0", "x.events.0.theta.1",
            "x.events.1.theta.0", "x.events.1.theta.1"]
    assert r["drawn_keys"] == keys
    table = pq.read_table(tmp_path / "sweep" / "results.parquet").to_pydict()
    drawn = np.array([table[k] for k in keys])
    assert drawn.shape == (6, 24) and np.all((drawn >= 0.5) & (drawn <= 10.0))
    assert len({tuple(col) for col in drawn.T}) == 24  # every run its own schedule
    # the events' theta are drawn, not scaled copies of the initial one
    assert np.abs(np.corrcoef(drawn[0], drawn[2])[0, 1]) < 0.9
    assert set(table["status"]) == {"ok"} and len(set(table["m.rms_error"])) == 24


def test_the_sweep_section_reports_its_rows(monkeypatch):
    monkeypatch.setattr(bench, "QUICK_SWEEP_RUNS", 30)
    rows = []
    bench._fig3_sweep(rows, lambda msg: None, True, 1)
    assert [r["unit"] for r in rows] == ["s", "MB"]
    assert rows[0]["name"].startswith("sweep: 30 fig3_alg2 runs") and rows[0]["value"] > 0
    assert "30 ok, 0 diverged, 0 errors; 30 records" in rows[0]["note"] and "CPU time" in rows[0]["note"]
    assert rows[0]["target"] == 60.0 * 30 / bench.SWEEP_RUNS and rows[0]["meets"] in (True, False)
    assert "after 3 runs" in rows[1]["note"] and "after 30" in rows[1]["note"]
