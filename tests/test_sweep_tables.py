"""Results as tables: BatchResult.to_dataframe(), results.parquet with a fixed column
schema, drawn values in every record, window metrics in summary.json, rich output
without emoji or markup."""

import json

import pyarrow.parquet as pq

from helpers import cli_args, run_cli
from test_sweep_records import CLI, records, short_config, sweep

from hsmc import Scenario, run_batch
from hsmc.study.sweep import Axis, Sweep


def test_results_parquet_schema(tmp_path):
    cfg = short_config(tmp_path)
    out = tmp_path / "out"
    res = sweep(cfg, out, runs=5)
    assert res.returncode == 0, res.stderr
    table = pq.read_table(out / "results.parquet")
    schema = {f.name: str(f.type) for f in table.schema}
    assert list(schema)[:3] == ["run_id", "status", "error"]
    assert schema["run_id"] == schema["status"] == schema["error"] == "string"
    assert schema["x.plant.theta.0"] == schema["x.plant.theta.1"] == "double"
    assert schema["m.rms_error"] == schema["m.iae"] == "double"
    assert schema["m.final_candidate"] == schema["m.resets"] == schema["m.switches"] == "int64"
    for w in ("first", "last"):
        for k in ("rms_error", "iae", "peak_error"):
            assert schema[f"m.windows.{w}.{k}"] == "double"
    assert all(k in ("run_id", "status", "error") or k.startswith(("x.", "m.")) for k in schema)
    rows = table.to_pylist()
    recs = records(out)
    assert len(rows) == 5
    for i, row in enumerate(rows):  # rows in run order, the same values as the records
        assert row["run_id"] == recs[i]["id"] and row["status"] == "ok" and row["error"] is None
        assert row["x.plant.theta.0"] == recs[i]["x"]["plant.theta.0"]
        assert row["m.rms_error"] == recs[i]["metrics"]["rms_error"]
        assert row["m.windows.last.iae"] == recs[i]["metrics"]["windows"]["last"]["iae"]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["windows"]) == {"first", "last"}
    assert summary["windows"]["last"]["rms_error"]["median"] > 0


def test_to_dataframe_with_an_error_run(tmp_path):
    base = Scenario.from_toml(short_config(tmp_path))
    sw = Sweep(base, [Axis.from_dict({"key": "plant.theta", "grid": [[2.0, 2.0], [1.0, 1.0, 1.0]]})])
    res = run_batch(sw.points(), total=sw.total, checkpoint=tmp_path / "c.jsonl")
    df = res.to_dataframe()
    assert list(df["status"]) == ["ok", "error"]
    assert df["error"][0] is None and "plant.theta" in df["error"][1]
    assert df["x.plant.theta.2"].isna()[0] and df["x.plant.theta.2"][1] == 1.0
    assert df["m.rms_error"].notna()[0] and df["m.rms_error"].isna()[1]
    assert str(df["m.final_candidate"].dtype) == "Int64"
    res.to_parquet(tmp_path / "r.parquet")
    assert pq.read_table(tmp_path / "r.parquet").column("status").to_pylist() == ["ok", "error"]
    again = run_batch(sw.points(), total=sw.total, checkpoint=tmp_path / "c.jsonl")
    assert again.resumed == 2  # the error run is recorded too, not retried forever


def test_no_emoji_or_markup_in_messages(tmp_path):
    cfg = short_config(tmp_path)
    text = cfg.read_text().replace('name = "fig3_alg2"', 'name = "x:a:y [bold]z[/bold]"')
    cfg.write_text(text)
    bad = run_cli(cli_args(CLI + [str(cfg), "--out", str(tmp_path / "o"), "--vary", "plant.theta=uniform:a:b"]))
    assert bad.returncode == 2 and "'uniform:a:b'" in bad.stderr and "\U0001f170" not in bad.stderr
    ok = sweep(cfg, tmp_path / "o2", runs=2)
    assert ok.returncode == 0, ok.stderr
    assert "x:a:y [bold]z[/bold]" in ok.stdout and "\U0001f170" not in ok.stdout
    assert "last.rms_error" in ok.stdout  # the window metrics are in the summary table
