"""Long runs on disk: a trajectory is written in chunks (CSV or Parquet) with the memory of
one chunk whatever its length (tracemalloc, two lengths compared), the CSV byte for byte
the one written whole; ``hsmc run`` warns in one line, before simulating, when the file
would exceed ``--max-output``; a long run is plotted from its min/max envelope.

A run is computed in segments (both paths; the compiled loop continues from the state
the last call left): the pieces are the whole run's rows bit for bit (events, switches,
noise, divergence, the serial chain), the metrics accumulated piece by piece are the
whole run's, and ``Scenario.stream`` (what ``hsmc run`` does) needs the same memory for
a run four times as long.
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

from helpers import cli_args, run_cli

CLI = [sys.executable, "-m", "hsmc.cli"]  # a new process: the Ctrl-C tests


def synthetic(rows, n=2, p=2, seed=0):
    """A trajectory of ``rows`` samples with random signals (no simulation needed)."""
    rng = np.random.default_rng(seed)
    f = lambda *shape: rng.standard_normal((rows,) + shape)  # noqa: E731
    return Trajectory(t=np.arange(rows) * 1e-3, q=f(n), dq=f(n), q_des=f(n), dq_des=f(n), ddq_des=f(n), e=f(n),
                      s=f(n), tau=f(n), theta_hat=f(p), theta=f(p), candidate=rng.integers(0, 41, rows),
                      V=np.abs(f()), period=1e-3)


def write_peak(traj, path, fmt, chunk_rows=CHUNK_ROWS):
    """Peak bytes allocated (tracemalloc: numpy reports its buffers) while writing ``traj``."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    before = tracemalloc.get_traced_memory()[0]
    traj.write(path, fmt, chunk_rows)
    peak = tracemalloc.get_traced_memory()[1] - before
    tracemalloc.stop()
    return peak


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_writing_needs_one_chunks_memory_whatever_the_length(tmp_path, fmt):
    # a quarter of the shipped chunk (CHUNK_ROWS = 16384) and half the lengths (a third of the
    # time under tracemalloc)
    chunk = CHUNK_ROWS // 4
    short, long = synthetic(20_000), synthetic(80_000)
    whole = long.table().nbytes  # what a writer holding the whole table needs: 15 MB
    write_peak(synthetic(chunk + 5), tmp_path / f"warm.{fmt}", fmt, chunk)  # imports, first-call caches
    p_short = write_peak(short, tmp_path / f"short.{fmt}", fmt, chunk)
    p_long = write_peak(long, tmp_path / f"long.{fmt}", fmt, chunk)
    # about 2 MB for both (one chunk of rows, its text or Arrow arrays): 4x the rows, not more memory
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
    run = Scenario.run_segments

    def watched(self, *a, **kw):
        simulated.append(list(lines))  # what had been said when the simulation started
        return run(self, *a, **kw)

    monkeypatch.setattr(Scenario, "run_segments", watched)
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
    proc = run_cli(cli_args(CLI + ["run", str(cfg), "--out", str(tmp_path / "pq"), "--format", "parquet",
                                   "--max-output", "1MB"]))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "warning: trajectory.parquet will be about 2.58 MB (14,000 samples x 23 columns), more than --max-output 1 MB"]
    table = pq.read_table(tmp_path / "pq" / "trajectory.parquet")
    assert table.num_rows == 14_000 and "theta_hat1" in table.column_names
    bad = run_cli(cli_args(CLI + ["run", str(cfg), "--out", str(tmp_path / "bad"), "--max-output", "lots"]))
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


# ----- runs in segments --------------------------------------------------------------
SIGNALS = ("t", "q", "dq", "q_des", "dq_des", "ddq_des", "e", "s", "tau", "theta_hat", "theta", "candidate", "V")


def assert_same_run(a, b):
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert repr(a.switches) == repr(b.switches)  # repr: NaN fields compare equal
    assert (a.status, a.message, a.path) == (b.status, b.message, b.path)


#: events and switches (fig3), noise (robust), Algorithm 1 (fig1), adaptive SMC, the serial chain (UR5)
SEGMENT_CASES = {"fig3_alg2": ("fig3", "alg2"), "fig3_alg2_robust": ("fig3", "alg2_robust"),
                 "fig1_alg1": ("fig1", "alg1"), "fig2_asmc": ("fig2", "asmc"), "ur5_payload": None}


def _scenario(name):
    where = SEGMENT_CASES[name]
    if where is None:
        from importlib import resources
        from pathlib import Path
        return Scenario.from_toml(Path(str(resources.files("hsmc") / "configs")) / f"{name}.toml")
    return Scenario.from_toml(config_path(*where))


@pytest.mark.parametrize("name", list(SEGMENT_CASES))
def test_a_compiled_run_in_segments_is_the_whole_run_bit_for_bit(name):
    sc = _scenario(name)
    whole = sc.run(path="fast", raise_on_divergence=False)
    assert len(whole.switches) >= (0 if name == "fig2_asmc" else 2)
    for segment in (997, 4000):
        pieces = list(sc.run_segments(segment, path="fast"))
        assert [p.t.size for p in pieces[:-1]] == [segment] * (len(pieces) - 1)
        assert pieces[1].t[0] == segment * whole.period  # t on the run's grid
        assert_same_run(Trajectory.concatenate(pieces), whole)


@pytest.mark.parametrize("name", ["fig3_alg2_robust", "fig1_alg1"])
def test_a_general_run_in_segments_is_the_whole_run_bit_for_bit(name):
    sc = _scenario(name).with_overrides({"simulation.duration": 13.0, "events": []}
                                        if name == "fig3_alg2_robust" else {})
    whole = sc.run(path="general", raise_on_divergence=False)
    assert_same_run(Trajectory.concatenate(list(sc.run_segments(1777, path="general"))), whole)


def test_a_diverging_run_in_segments_stops_in_the_piece_where_it_diverged():
    sc = Scenario.from_toml(config_path("fig2", "smc")).with_overrides(
        {"controller.k": 100.0, "controller.boundary": "sign", "controller.phi": 1e-6, "simulation.state_bound": 2.2})
    for path in ("fast", "general"):
        whole = sc.run(path=path, raise_on_divergence=False)
        assert whole.diverged and 40 < whole.t.size < 19_000, whole.t.size
        pieces = list(sc.run_segments(17, path=path))
        assert [p.status for p in pieces] == ["ok"] * (len(pieces) - 1) + ["diverged"]
        assert_same_run(Trajectory.concatenate(pieces), whole)


def test_noise_in_segments_is_the_whole_draw_bit_for_bit():
    noise = hsmc.MeasurementNoise(q=(1e-3, 2e-3, 0.0), dq=1e-2, seed=7)
    nq, ndq = noise.draw(10_001, 3)
    for segment in (1, 999, 10_001, 20_000):
        parts = list(noise.draw_segments(10_001, 3, segment))
        assert [k0 for k0, _ in parts] == list(range(0, 10_001, segment))
        np.testing.assert_array_equal(np.concatenate([a for _, (a, _) in parts]), nq)
        np.testing.assert_array_equal(np.concatenate([b for _, (_, b) in parts]), ndq)


def test_metrics_accumulated_piece_by_piece_are_the_whole_runs():
    import json

    from hsmc.study.metrics import MetricsAccumulator, compute_metrics
    traj = synthetic(10_000, n=3, p=2, seed=3)
    traj.candidate[5000:] = 7  # a switch on a piece boundary
    windows = {"a": (0.0, 1.0), "straddle": (2.4995, 7.1234), "empty": (3.0, 3.0), "after": (20.0, 30.0),
               "to_end": (9.5, np.inf)}
    whole = compute_metrics(traj, 1.5, windows)
    for cuts in ([5000], [1, 2, 2499, 2500, 9999], list(range(0, 10_000, 333))):
        acc = MetricsAccumulator(traj.period, 3, 1.5, windows)
        edges = [0] + [c for c in cuts if c > 0] + [10_000]
        for a, b in zip(edges[:-1], edges[1:]):
            acc.add(Trajectory(**{k: getattr(traj, k)[a:b] for k in SIGNALS}, period=traj.period))
        assert json.dumps(acc.result(), sort_keys=True) == json.dumps(whole, sort_keys=True)
    assert whole["switches"] >= 1 and np.isnan(whole["windows"]["empty"]["rms_error"])


def test_the_envelope_piece_by_piece_is_the_whole_runs():
    from hsmc.sim.results import envelope_bucket
    traj = synthetic(100_003)
    k = envelope_bucket(traj.t.size, 1000)
    pieces = [Trajectory(**{name: getattr(traj, name)[a:a + 7 * k] for name in SIGNALS}, period=traj.period)
              for a in range(0, traj.t.size, 7 * k)]
    assert_same_run(Trajectory.concatenate([p.envelope(k) for p in pieces]), traj.decimated(1000))


def _stream_peak(sc, path):
    tracemalloc.start()
    tracemalloc.reset_peak()
    before = tracemalloc.get_traced_memory()[0]
    done = sc.stream(path, "parquet", plot_rows=20_000, segment=20_000)
    peak = tracemalloc.get_traced_memory()[1] - before
    tracemalloc.stop()
    return peak, done


def test_a_streamed_run_writes_the_whole_run_with_flat_memory(tmp_path):
    """``Scenario.stream`` (``hsmc run``): the file, the metrics and the plot are the whole
    run's, and a run four times as long needs about the same memory (tracemalloc: numpy
    reports its buffers); the whole run in memory would need four times as much."""
    base = Scenario.from_toml(config_path("fig2", "asmc"))
    short, long = (base.with_overrides({"simulation.duration": d}) for d in (60.0, 240.0))
    _stream_peak(short.with_overrides({"simulation.duration": 21.0}), tmp_path / "warm.parquet")
    p_short, _ = _stream_peak(short, tmp_path / "short.parquet")
    p_long, done = _stream_peak(long, tmp_path / "long.parquet")
    whole = long.run()
    in_memory = sum(getattr(whole, name).nbytes for name in SIGNALS)  # 240,000 rows: about 44 MB
    # measured: 16 MB and 17 MB (one piece, its Arrow chunk, the plot), against 44 MB held whole
    assert p_long < in_memory / 2 and p_long < 1.25 * p_short + 2**20, (p_short, p_long, in_memory)
    assert done.rows == 240_000 and done.bucket == 24 and done.plot.t.size == 20_000
    np.testing.assert_array_equal(pq.read_table(tmp_path / "long.parquet").to_pandas().to_numpy(), whole.table())
    assert done.metrics == long.metrics(whole)
    assert_same_run(done.plot, whole.decimated(20_000))


def test_a_runs_reference_columns_are_read_only_views_of_the_shared_samples():
    """The compiled path does not copy the reference into each trajectory: the scenario's
    samples are shared by its runs, so a trajectory's q_des cannot be written through."""
    sc = Scenario.from_toml(config_path("fig3", "alg2")).with_overrides({"simulation.duration": 2.0, "events": []})
    a, b = sc.run(), sc.run()
    assert np.shares_memory(a.q_des, b.q_des) and not a.q_des.flags.writeable
    with pytest.raises(ValueError):
        a.q_des[0, 0] = 5.0
    assert b.q_des[0, 0] != 5.0 and b.q_des[0, 0] == sc.run().q_des[0, 0]


@pytest.mark.parametrize("field, value", [("segment", 0), ("segment", 1.5), ("segment", True), ("segment", "a"),
                                          ("segment", None), ("segment", float("inf")), ("plot_rows", 1),
                                          ("plot_rows", -1), ("plot_rows", 2.5)])
def test_bad_segment_or_plot_rows_is_a_value_error_naming_it(tmp_path, field, value):
    sc = Scenario.from_toml(config_path("fig2", "asmc"))
    for call in ([lambda: next(iter(sc.run_segments(value, path=p))) for p in ("fast", "general")]
                 if field == "segment" else []) + [lambda: sc.stream(tmp_path / "t.csv", **{field: value})]:
        with pytest.raises(ValueError, match=f"^{field} must be a whole number"):
            call()
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGINT, started ignored"])
def test_ctrl_c_stops_a_long_run_within_a_piece_and_writes_nothing(tmp_path, sig):
    """SIGINT or SIGTERM while ``hsmc run`` writes a long run: exit 130 at once, one line,
    and no trajectory file (or its temporary file), metrics or folder left behind."""
    import signal
    import time
    text = config_path("fig3", "alg2").read_text().replace("duration = 40.0", "duration = 20000.0")
    cfg = tmp_path / "long.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    ignored = sig.endswith("started ignored")  # a shell's background job starts with SIGINT ignored
    proc = subprocess.Popen(CLI + ["run", str(cfg), "--out", str(out), "--format", "parquet", "--max-output", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignored else None)
    deadline = time.monotonic() + 120
    while not any(out.glob("*.tmp*")) and not any(out.glob(".*")) and time.monotonic() < deadline:
        time.sleep(0.05)  # until the writer has opened its temporary file: the run is under way
    time.sleep(0.5)
    sent = time.monotonic()
    proc.send_signal(getattr(signal, sig.split(",")[0]))
    stdout, stderr = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["interrupted: nothing written"]
    assert took < 5.0  # a piece of Fig. 3 takes about 10 ms to compute and 0.1 s to write; the whole run 30 s or more
    assert not out.exists()
