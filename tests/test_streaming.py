"""Long runs on disk: a trajectory is written in chunks (CSV or Parquet) with the memory of
one chunk whatever its length (tracemalloc, two lengths compared), the CSV byte for byte
the one written whole; ``hsmc run`` warns in one line, before simulating, when the file
would exceed ``--max-output``; a long run is plotted from its min/max envelope.

What is not flat yet: the compiled loop (sim/_loop.py) logs the whole run in memory, and
cannot continue a run from its state (see docs/performance.md, "Long runs").
"""

import subprocess
import sys
import tracemalloc

import numpy as np
import pyarrow.parquet as pq
import pytest

import hsmc
from hsmc import Scenario, Trajectory
from hsmc import cli as cli_mod
from hsmc.paper.experiments import config_path
from hsmc.sim.results import CHUNK_ROWS, TrajectoryWriter, output_size

CLI = [sys.executable, "-m", "hsmc.cli"]


def synthetic(rows, n=2, p=2, seed=0):
    """A trajectory of ``rows`` samples with random signals (no simulation needed)."""
    rng = np.random.default_rng(seed)
    f = lambda *shape: rng.standard_normal((rows,) + shape)  # noqa: E731
    return Trajectory(t=np.arange(rows) * 1e-3, q=f(n), dq=f(n), q_des=f(n), dq_des=f(n), ddq_des=f(n), e=f(n),
                      s=f(n), tau=f(n), theta_hat=f(p), theta=f(p), candidate=rng.integers(0, 41, rows),
                      V=np.abs(f()), period=1e-3)


def write_peak(traj, path, fmt):
    """Peak bytes allocated (tracemalloc: numpy reports its buffers) while writing ``traj``."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    before = tracemalloc.get_traced_memory()[0]
    traj.write(path, fmt)
    peak = tracemalloc.get_traced_memory()[1] - before
    tracemalloc.stop()
    return peak


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_writing_needs_one_chunks_memory_whatever_the_length(tmp_path, fmt):
    short, long = synthetic(40_000), synthetic(160_000)
    whole = long.table().nbytes  # what a writer holding the whole table needs: 28 MB
    write_peak(synthetic(CHUNK_ROWS + 5), tmp_path / f"warm.{fmt}", fmt)  # imports, first-call caches
    p_short = write_peak(short, tmp_path / f"short.{fmt}", fmt)
    p_long = write_peak(long, tmp_path / f"long.{fmt}", fmt)
    # about 4 MB for both (one chunk of rows, its text or Arrow arrays): 4x the rows, not more memory
    assert p_long < whole / 4, (p_short, p_long, whole)
    assert p_long < 1.1 * p_short + 2**18, (p_short, p_long)


def test_the_chunked_csv_is_the_csv_written_whole(tmp_path):
    traj = synthetic(5000)
    one, many = tmp_path / "one.csv", tmp_path / "many.csv"
    traj.write_csv(one, chunk_rows=10**9)
    traj.write_csv(many, chunk_rows=333)
    cols = traj.columns()
    fmt = ["%.10g"] * len(cols)
    fmt[cols.index("candidate")] = "%d"
    legacy = tmp_path / "legacy.csv"
    np.savetxt(legacy, traj.table(), delimiter=",", header=",".join(cols), comments="", fmt=fmt)
    assert one.read_bytes() == many.read_bytes() == legacy.read_bytes()


def test_parquet_holds_the_csvs_columns_exactly(tmp_path):
    traj = synthetic(40_000)
    traj.write_parquet(tmp_path / "t.parquet", chunk_rows=7000)
    pf = pq.ParquetFile(tmp_path / "t.parquet")
    assert pf.metadata.num_row_groups == 6 and pf.schema_arrow.names == traj.columns()
    table = pf.read()
    assert str(table.schema.field("candidate").type) == "int64" and str(table.schema.field("V").type) == "double"
    np.testing.assert_array_equal(table.to_pandas().to_numpy(dtype=float), traj.table())


def test_a_writer_takes_a_run_in_segments_and_an_error_leaves_no_file(tmp_path):
    traj = synthetic(3000)
    parts = [Trajectory(**{k: getattr(traj, k)[a:b] for k in ("t", "q", "dq", "q_des", "dq_des", "ddq_des", "e",
                                                               "s", "tau", "theta_hat", "theta", "candidate", "V")},
                        period=traj.period) for a, b in ((0, 1000), (1000, 1001), (1001, 3000))]
    with TrajectoryWriter(tmp_path / "seg.csv", traj.columns(), chunk_rows=256) as w:
        for part in parts:
            w.write(part)
    traj.write_csv(tmp_path / "whole.csv")
    assert w.rows == 3000 and (tmp_path / "seg.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    with pytest.raises(RuntimeError):
        with TrajectoryWriter(tmp_path / "broken.csv", traj.columns()) as w:
            w.write(parts[0])
            raise RuntimeError("interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seg.csv", "whole.csv"]


def test_the_envelope_of_a_long_run_keeps_every_extreme():
    traj = synthetic(100_003)
    env = traj.decimated(1000)
    assert env.t.size <= 1000 and env.t[0] == 0.0 and np.all(np.diff(env.t) >= 0)
    for name in ("e", "tau", "theta_hat", "V", "candidate"):
        a, b = getattr(traj, name), getattr(env, name)
        np.testing.assert_array_equal(a.max(axis=0), b.max(axis=0))
        np.testing.assert_array_equal(a.min(axis=0), b.min(axis=0))
    assert traj.decimated(200_000) is traj


def test_the_size_estimate_is_within_a_third_of_the_files(tmp_path):
    sc = Scenario.from_toml(config_path("fig3", "alg2")).with_overrides({"simulation.duration": 2.0, "events": []})
    traj = sc.run()
    for fmt in ("csv", "parquet"):
        traj.write(tmp_path / f"t.{fmt}", fmt)
        size = (tmp_path / f"t.{fmt}").stat().st_size
        est = output_size(2, 2, traj.t.size, fmt)
        assert size / 1.5 < est < size * 1.5 if fmt == "csv" else size <= est * 1.05, (fmt, size, est)


def test_run_warns_before_simulating_when_the_file_would_be_large(tmp_path, monkeypatch):
    sc = Scenario.from_toml(config_path("fig3", "alg2")).with_overrides({"simulation.duration": 2.0, "events": []})
    lines = []
    monkeypatch.setattr(cli_mod.err_console, "print", lambda text, **kw: lines.append(text))
    simulated = []
    run = Scenario.run

    def watched(self, *a, **kw):
        simulated.append(list(lines))  # what had been said when the simulation started
        return run(self, *a, **kw)

    monkeypatch.setattr(Scenario, "run", watched)
    cli_mod._run_scenario(sc, tmp_path / "out", None, "csv", cli_mod.parse_size("100kB"))
    assert len(simulated) == 1 and len(simulated[0]) == 1
    warning = simulated[0][0]
    assert warning.startswith("warning: trajectory.csv will be about 644 kB (2,000 samples x 23 columns)")
    assert "more than --max-output 100 kB" in warning and "\n" not in warning
    lines.clear()
    cli_mod._run_scenario(sc, tmp_path / "out2", None, "csv", cli_mod.parse_size("100MB"))
    assert lines == []


def test_cli_max_output_and_format(tmp_path):
    text = config_path("fig3", "alg2").read_text().replace("duration = 40.0", "duration = 14.0")
    cfg = tmp_path / "f.toml"
    cfg.write_text(text.replace("time = 30.0", "time = 13.0").replace("after_second_jump = [34.0, 40.0]",
                                                                      "after_second_jump = [13.0, 14.0]"))
    proc = subprocess.run(CLI + ["run", str(cfg), "--out", str(tmp_path / "pq"), "--format", "parquet",
                                 "--max-output", "1MB"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "warning: trajectory.parquet will be about 2.58 MB (14,000 samples x 23 columns), more than --max-output 1 MB"]
    table = pq.read_table(tmp_path / "pq" / "trajectory.parquet")
    assert table.num_rows == 14_000 and "theta_hat1" in table.column_names
    bad = subprocess.run(CLI + ["run", str(cfg), "--out", str(tmp_path / "bad"), "--max-output", "lots"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error: --max-output: expected a size")
    assert "Traceback" not in bad.stderr and not (tmp_path / "bad").exists()


@pytest.mark.parametrize("text, size", [("100MB", 10**8), ("1.5 GB", 1.5e9), ("512MiB", 2**29), ("0", 0),
                                        ("2e3kB", 2e6), ("7", 7)])
def test_sizes(text, size):
    assert cli_mod.parse_size(text) == size


REFERENCES = {
    "square": lambda: hsmc.PrefilteredSquareWave(),
    "square-per-joint": lambda: hsmc.PrefilteredSquareWave(n=3, amplitude=(1.0, 0.5, 1.0), wn=(2.0, 5.0, 2.0),
                                                          initial=(0.2, 0.0, 0.2)),
    "sinusoid": lambda: hsmc.Sinusoid(),
    "point-to-point": lambda: hsmc.PointToPoint([[0.0, 0.0], [1.0, 2.0], [0.0, 1.0]], [0.0, 3.0, 9.0]),
    "sampled": lambda: hsmc.SampledTrajectory(np.linspace(0.0, 10.0, 50),
                                              np.sin(np.linspace(0.0, 10.0, 50))[:, None] * [1.0, 2.0]),
}


@pytest.mark.parametrize("name", list(REFERENCES))
def test_a_reference_in_segments_is_the_whole_grids_bit_for_bit(name):
    ref = REFERENCES[name]()
    period, n_samples = 1e-3, 12_345
    whole = ref.sample(np.arange(n_samples) * period)
    for segment in (7, 1000, n_samples, n_samples + 5):
        parts = list(ref.sample_segments(period, n_samples, segment))
        assert [k0 for k0, _ in parts] == list(range(0, n_samples, segment))
        assert max(p[0].shape[0] for _, p in parts) == min(segment, n_samples)
        for i in range(3):
            np.testing.assert_array_equal(np.concatenate([p[i] for _, p in parts]), whole[i])
