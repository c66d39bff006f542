"""Command-line interface: ``hsmc run``, ``example``, ``reproduce``, ``validate``, ``sweep``, ``plot``, ``compare``, ``report``, ``rehearse``, ``bench``.

Exit codes: 0 success; 1 the simulation diverged (its partial outputs are written and
marked); 2 bad input (a one-line message naming the field, no traceback, nothing written).
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
from enum import Enum
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Multi-model hybrid sliding mode control for robot manipulators.")
# tables need room: 120 columns when the output is not a terminal (pipes, CI logs)
out_console = Console(width=None if sys.stdout.isatty() else 120)
err_console = Console(stderr=True)


def _check_out(out: Path):
    """Fail (exit 2) before any work when OUT cannot be a folder we can write; creates nothing."""
    if out.exists():
        if not out.is_dir():
            _fail(f"--out: {out} exists and is not a folder")
        if not os.access(out, os.W_OK):
            _fail(f"--out: {out} is not writable")
        return
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        _fail(f"--out: cannot create {out} ({parent} is not a writable folder)")


_INTERRUPT_SAID = []  # set by _interrupted: main() then adds no line of its own


def _interrupted(message: str):
    """Ctrl-C (or SIGTERM) handled by a command: its one line, then exit 130."""
    err_console.print(message, markup=False, emoji=False, highlight=False, soft_wrap=True)
    _INTERRUPT_SAID.append(message)
    raise typer.Exit(130)


def _fail(message: str, code: int = 2):
    err_console.print(f"error: {message}", markup=False, emoji=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


class Path_(str, Enum):
    auto = "auto"
    fast = "fast"
    general = "general"


class Format_(str, Enum):
    csv = "csv"
    parquet = "parquet"


_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "tb": 10**12, "kib": 2**10, "mib": 2**20,
          "gib": 2**30, "tib": 2**40}


def parse_size(text: str) -> int:
    """Bytes of a size such as ``100MB``, ``1.5 GB``, ``512MiB`` or ``0`` (ValueError if not one)."""
    import re
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*", str(text))
    if not m or m.group(2).lower() not in _UNITS:
        raise ValueError(f"expected a size such as 100MB, 2GB or 0 (got {text!r})")
    value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not value < 2**63:
        raise ValueError(f"{text!r} is too large")
    return int(value)


def _human(nbytes: float) -> str:
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if nbytes >= size:
            return f"{nbytes / size:.3g} {unit}"
    return f"{nbytes:.0f} B"


_FORMAT_OPTION = typer.Option(Format_.csv, "--format", help="trajectory file: csv, or parquet (smaller, typed)")
_MAX_OUTPUT_OPTION = typer.Option("100MB", "--max-output", metavar="SIZE",
                                  help="warn before simulating when the trajectory file would be larger "
                                       "(e.g. 100MB, 2GB; 0: never)")


_SET_OPTION = typer.Option(None, "--set", metavar="KEY=VALUE",
                           help="change the config before it is validated, e.g. --set plant.theta=[4.0] or "
                                "--set controller.supervisor.reevaluate=false (repeatable)")


def _load(config: Path, settings):
    """The scenario of CONFIG with --set applied; a bad config is one line, exit 2."""
    from .study.config import ConfigError
    from .study.scenario import Scenario
    try:
        return Scenario.from_toml(config, settings or ())
    except ConfigError as exc:
        _fail(str(exc))


@app.command()
def run(config: Path = typer.Argument(..., help="scenario TOML file"),
        out: Path = typer.Option(..., "--out", help="output folder (created)"),
        path: Path_ = typer.Option(None, "--path", help="simulation path (default: the config's, 'auto')"),
        fmt: Format_ = _FORMAT_OPTION, max_output: str = _MAX_OUTPUT_OPTION, settings: list[str] = _SET_OPTION,
        baseline: bool = typer.Option(False, "--baseline", help="also run adaptive SMC with the same gains "
                                      "(OUT/baseline/) and print the ratio of their errors per metrics window")):
    """Run one scenario: writes trajectory.csv (or .parquet), metrics.json, trajectory.png, config.toml and
    provenance.json into OUT."""
    limit = _max_output(max_output)
    _run_scenario(_load(config, settings), out, path, fmt.value, limit, baseline)


def _max_output(text: str) -> int:
    try:
        return parse_size(text)
    except ValueError as exc:
        _fail(f"--max-output: {exc}")


def _bundled() -> dict:
    """{name: description} of the configs inside the package (read as TOML, not validated)."""
    import tomllib
    from importlib import resources
    folder = Path(str(resources.files("hsmc") / "configs"))
    out = {}
    for f in sorted(folder.glob("*.toml")):
        try:
            out[f.stem] = str(tomllib.loads(f.read_text(encoding="utf-8")).get("description", ""))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            out[f.stem] = ""
    return out


@app.command()
def example(name: str = typer.Argument(None, help="a bundled scenario, e.g. ur5_payload (see --list)"),
            out: Path = typer.Option(None, "--out", help="output folder (created)"),
            list_: bool = typer.Option(False, "--list", help="list the bundled scenarios, a line each, and exit"),
            path: Path_ = typer.Option(None, "--path", help="simulation path (default: the config's, 'auto')"),
            fmt: Format_ = _FORMAT_OPTION, max_output: str = _MAX_OUTPUT_OPTION, settings: list[str] = _SET_OPTION,
            baseline: bool = typer.Option(False, "--baseline", help="also run the adaptive-SMC baseline (as run)")):
    """Run a scenario bundled with hsmc (the configs/ folder of the package), as `run` does."""
    from importlib import resources

    limit = _max_output(max_output)
    bundled = _bundled()
    if list_:
        width = max(map(len, bundled))
        for n, text in bundled.items():
            out_console.print(f"{n.ljust(width)}  {text}", markup=False, emoji=False, highlight=False, soft_wrap=True)
        return
    if name is None or name not in bundled:
        _fail(f"example: unknown scenario {name!r}; bundled: {', '.join(bundled)} (hsmc example --list says what "
              "each shows)" if name else "example: give a scenario name (hsmc example --list shows them)")
    if out is None:
        _fail("example: --out DIR is required")
    folder = Path(str(resources.files("hsmc") / "configs"))
    _run_scenario(_load(folder / f"{name}.toml", settings), out, path, fmt.value, limit, baseline)


def _warn(message: str) -> None:
    err_console.print(f"warning: {message}", markup=False, emoji=False, highlight=False, soft_wrap=True)


def _warn_size(sc, fmt: str, limit: int) -> None:
    """One line before the simulation when the trajectory file would exceed ``limit`` bytes."""
    from .sim.results import csv_columns, output_size
    if not limit:
        return
    comp = sc.components()
    robot, ni = comp.robot, comp.nonideal
    extras = () if ni is None else ni.extra_signals()
    samples = sc.config.simulation.duration / sc.config.simulation.control_period
    size = output_size(robot.n, robot.p, round(samples), fmt, extras)
    if size > limit:
        cols = len(csv_columns(robot.n, robot.p, extras=extras))
        _warn(f"trajectory.{fmt} will be about {_human(size)} ({round(samples):,} samples x {cols} columns), more "
              f"than --max-output {_human(limit)}" + ("; --format parquet is smaller" if fmt == "csv" else ""))


def _prepare(sc, fmt: str, limit: int, baseline: bool):
    """Everything that can refuse a run before OUT is created: the components (a MuJoCo plant
    is built here), --baseline's scenario, pyarrow for parquet; the warnings printed."""
    if fmt == "parquet":
        try:
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            _fail("--format parquet: needs pyarrow (pip install 'hsmc[dataframe]')")
    try:
        base = sc.baseline() if baseline else None
        for line in sc.warnings():
            _warn(line)
        _warn_size(sc, fmt, limit)
    except (ValueError, OSError) as exc:  # ConfigError is a ValueError; a MuJoCo model error too
        _fail(str(exc))
    return base


class _Progress:
    """While a run computes, on a terminal: a spinner saying that the first run of a robot and
    controller compiles the simulation loop (once: it is cached on disk), then the samples
    done.  A pipe or a log gets nothing (the README says the first run compiles)."""

    TEXT = "compiling the simulation loop for this robot and controller (their first run only; about 1-2 min)"

    def __init__(self, label: str):
        self.label, self.status = label, None

    def __enter__(self):
        if err_console.is_terminal:
            self.status = err_console.status(f"{self.label}: {self.TEXT}...")
            self.status.start()
        return self

    def __call__(self, done: int, total: int):
        if self.status is not None:
            self.status.update(f"{self.label}: {done:,} of {total:,} samples")

    def __exit__(self, *exc):
        if self.status is not None:
            self.status.stop()
        return False


def _simulate(sc, out: Path, path, fmt: str, created: bool):
    """``sc.stream`` into OUT/trajectory.FMT; Ctrl-C, SIGTERM, a bad path and a write error are one
    line (no half-written file; the folder removed when this run created it)."""
    restore = _interrupt_on_sigterm()
    try:
        with _Progress(sc.name) as prog:
            return sc.stream(out / f"trajectory.{fmt}", fmt, path=path.value if path else None, progress=prog)
    except (ValueError, OSError) as exc:  # e.g. --path fast on a scenario without a compiled form; a full disk
        if created:
            shutil.rmtree(out, ignore_errors=True)  # nothing was written: leave no folder
        _fail(f"--out: cannot write to {out} ({exc.strerror or exc})" if isinstance(exc, OSError) else str(exc))
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM, within one piece; the trajectory file is atomic
        _ignore_signals()  # a further signal must not interrupt the clean-up
        if created:
            shutil.rmtree(out, ignore_errors=True)
        _interrupted("interrupted: nothing written")
    finally:
        restore()


def _make_out(out: Path) -> bool:
    """Create OUT (and its parents); True if this call created it.  Exit 2 with one line if not."""
    _check_out(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"--out: cannot create {out} ({exc.strerror or exc})")
    return created


def _write_outputs(sc, out: Path, done, fmt: str) -> dict:
    """metrics.json, trajectory.png, config.toml and provenance.json of a finished run."""
    from .paper.experiments import write_json
    from .sim.plots import plot_run, save_figure
    from .study.provenance import write_run_record
    traj, m = done.plot, done.metrics
    m["switch_log"] = traj.switch_table()
    m["final_candidate_label"] = sc.candidate_label(m.get("final_candidate"))
    try:
        write_json(out / "metrics.json", m)
        note = f", envelope of {done.rows:,} samples" if done.bucket else ""
        save_figure(plot_run(traj, title=f"{traj.title or sc.name} ({traj.path} path{note})"), out / "trajectory.png")
        write_run_record(out, sc, getattr(sc, "source", None), getattr(sc, "settings", ()))
    except OSError as exc:
        _fail(f"--out: cannot write to {out} ({exc.strerror or exc})")
    return m


def _print_run(sc, m, out: Path, fmt: str, traj) -> None:
    table = Table(title=f"{sc.name}: {traj.status}, {traj.path} path")
    for col in ("RMS error [rad]", "peak error [rad]", "IAE [rad s]", "peak |tau| [N m]", "resets", "final candidate"):
        table.add_column(col, justify="right")
    table.add_row(f"{m['rms_error']:.4g}", f"{m['peak_error']:.4g}", f"{m['iae']:.4g}", f"{m['peak_torque']:.4g}",
                  str(m["resets"]), m.get("final_candidate_label", str(m["final_candidate"])))
    out_console.print(table)
    for name, w in m["windows"].items():
        rms = "null (past the end)" if w["rms_error"] is None else f"{w['rms_error']:.4g} rad"
        out_console.print(f"  window {name} [{w['start']:g}, {w['stop']:g}) s: RMS error {rms}",
                          markup=False, emoji=False)
    out_console.print(f"outputs: {out / f'trajectory.{fmt}'}, {out / 'metrics.json'}, {out / 'trajectory.png'}, "
                      f"{out / 'config.toml'}, {out / 'provenance.json'}", markup=False, emoji=False)


def _run_scenario(sc, out: Path, path, fmt: str = "csv", limit: int = 0, baseline: bool = False):
    base = _prepare(sc, fmt, limit, baseline)
    created = _make_out(out)
    done = _simulate(sc, out, path, fmt, created)
    m = _write_outputs(sc, out, done, fmt)
    _print_run(sc, m, out, fmt, done.plot)
    if base is not None and not done.plot.diverged:
        _run_baseline(sc, base, m, out / "baseline", path, fmt)
    if done.plot.diverged:
        _fail(done.plot.message, 1)


def _run_baseline(sc, base, m, out: Path, path, fmt: str) -> None:
    """``--baseline``: the adaptive-SMC run into OUT/baseline/, the ratio per window, a line if
    the hybrid run ends worse (also in metrics.json, "baseline")."""
    from .paper.experiments import write_json
    _make_out(out)
    done = _simulate(base, out, path, fmt, created=True)
    mb = _write_outputs(base, out, done, fmt)
    rows, worse = compare_windows(m, mb)
    table = Table(title=f"{sc.name} against its baseline (adaptive SMC, the same gains)")
    for col in ("window", "hybrid RMS [rad]", "baseline RMS [rad]", "baseline / hybrid"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["window"], _g(r["hybrid"]), _g(r["baseline"]), "" if r["ratio"] is None else f"{r['ratio']:.3g}x")
    out_console.print(table)
    m["baseline"] = {"folder": str(out), "windows": rows, "worse_in": worse}
    write_json(out.parent / "metrics.json", m)
    for r in rows:
        if r["window"] in worse:
            _warn(f"the hybrid controller ends worse than its baseline in {r['window']}: RMS error "
                  f"{r['hybrid']:.4g} rad against {r['baseline']:.4g} rad ({r['ratio']:.3g}x)")


def _g(x) -> str:
    return "null" if x is None else f"{x:.4g}"


def compare_windows(m: dict, mb: dict) -> tuple[list, list]:
    """Rows (window, hybrid RMS, baseline RMS, baseline / hybrid) for the whole run and each
    metrics window, and the windows where the hybrid run is worse (ratio < 1)."""
    rows = [("whole run", m.get("rms_error"), mb.get("rms_error"))]
    rows += [(name, w.get("rms_error"), (mb.get("windows", {}).get(name) or {}).get("rms_error"))
             for name, w in (m.get("windows") or {}).items()]
    out, worse = [], []
    for name, h, b in rows:
        ratio = b / h if h and b is not None and h > 0 else None
        out.append({"window": name, "hybrid": h, "baseline": b, "ratio": ratio})
        if ratio is not None and ratio < 1.0 and (name != "whole run" or len(rows) == 1):
            worse.append(name)
    return out, worse


class Figure_(str, Enum):
    fig1 = "fig1"
    fig2 = "fig2"
    fig3 = "fig3"
    all = "all"


@app.command()
def reproduce(figure: Figure_ = typer.Argument(Figure_.all, help="fig1, fig2, fig3 or all"),
              out: Path = typer.Option(Path("out/reproduction"), "--out", help="output folder"),
              sensitivity: bool = typer.Option(False, "--sensitivity", help="also the Fig. 3 claims over the grid of "
                                               "the settings the paper leaves open (1080 runs, batch path)"),
              noise: bool = typer.Option(False, "--noise", help="also the sensor-noise study of Figs. 2 and 3"),
              seeds: int = typer.Option(20, "--seeds", min=1, max=10_000, help="noise seeds per level (--noise)"),
              only: bool = typer.Option(False, "--only", help="with --sensitivity/--noise: skip the figures")):
    """Reproduce the paper's Section IV: CSV per run, metrics.json, one PNG per figure."""
    from .paper.experiments import FIGURES, reproduce as _reproduce

    _check_out(out)
    figures = list(FIGURES) if figure is Figure_.all else [figure.value]
    if only and not (sensitivity or noise):
        _fail("--only needs --sensitivity or --noise")
    if not only:
        _reproduce_figures(figures, out, _reproduce)
    if sensitivity or noise:
        _robustness(out, sensitivity, noise, seeds)


def _robustness(out: Path, sensitivity: bool, noise: bool, seeds: int) -> None:
    """``reproduce --sensitivity/--noise``: the studies of paper.robustness, tables printed."""
    from .paper import robustness as R

    out.mkdir(parents=True, exist_ok=True)
    if sensitivity:
        for cfg in R.GRID_CONFIGS:
            grid = R.sensitivity(cfg)
            R.write_sensitivity(grid, out)
            t = Table(title=f"Fig. 3 claims over the settings grid: {cfg} ({grid['summary']['points']} points)")
            for col in ("claim", "holds at", "worst margin", "worst at"):
                t.add_column(col)
            for c in grid["claims"]:
                at = ", ".join(f"{k} {v:g}" for k, v in c["worst_at"].items())
                t.add_row(c["claim"], f"{c['hold']} / {grid['summary']['points']}", f"{c['worst_margin']:.3g}", at)
            out_console.print(t)
    if noise:
        study = R.noise_study(seeds)
        R.write_noise(study, out)
        t = Table(title=f"Sensor noise, {seeds} seeds per level: Algorithm 2 (measured) against adaptive SMC")
        for col in ("figure", "sigma q, dq", "claim", "value", "holds"):
            t.add_column(col)
        for c in study["claims"]:
            t.add_row(c["figure"], f"{c['sigma_q']:g}, {c['sigma_dq']:g}", c["claim"], f"{c['value']:.3g}",
                      "yes" if c["holds"] else "NO")
        out_console.print(t)
    out_console.print(f"outputs in {out}/: " + ", ".join(
        (["sensitivity_*.json, sensitivity_*.csv, sensitivity_*.png"] if sensitivity else [])
        + (["noise.json, noise.csv, noise.png"] if noise else [])), markup=False, emoji=False)


def _reproduce_figures(figures, out: Path, _reproduce) -> None:

    def progress(fig, run, m):
        out_console.print(f"  {fig}/{run}: {m['status']}, RMS error {m['rms_error']:.4g} rad, "
                          f"{m['switches']} switches, {m['path']} path")

    res = _reproduce(figures, out, progress)
    table = Table(title="Headline numbers (windows in seconds)")
    for col in ("run", "RMS [0,40)", "RMS window", "IAE [0,8)", "switches", "final cand."):
        table.add_column(col, justify="right")
    for fig, runs in res["metrics"].items():
        for run, m in runs.items():
            win = next(iter(m["windows"].items()), None)
            wtxt = f"{win[1]['rms_error']:.3g} {win[0]}" if win else ""
            if fig == "fig1":
                wtxt = f"{m['windows']['after_10s']['rms_error']:.3g} after_10s"
            if fig == "fig3":
                wtxt = f"{m['windows']['between_jumps']['rms_error']:.3g} between_jumps"
            i8 = m["windows"].get("first_8s", {}).get("iae")
            table.add_row(f"{fig}/{run}", f"{m['rms_error']:.3g}", wtxt, "" if i8 is None else f"{i8:.3g}",
                          str(m["switches"]), str(m["final_candidate"]))
    out_console.print(table)
    ct = Table(title="The paper's claims, and the number we test for each")
    for col in ("figure", "the paper says", "paper holds", "we test", "value", "needs", "holds", "margin"):
        ct.add_column(col)
    for c in res["claims"]:
        paper = ("yes" if c["paper_claim_holds"] else "NO") + (" (our reading)" if c["paper_claim_quantified_by_us"] else "")
        margin = "" if c["margin"] is None else f"{c['margin']:.3g}x"
        ct.add_row(c["figure"], c["paper_claim"], paper, c["tested_claim"], f"{c['value']:.4g}",
                   f"{c['relation']} {c['threshold']:g}", "yes" if c["holds"] else "NO", margin)
    out_console.print(ct)
    tr = Table(title="Transients on Fig. 1's plant (IAE, rad s)")
    for col in ("run", "IAE [0, 2)", "IAE [0, 8)", "resets"):
        tr.add_column(col, justify="right")
    transient = out / "transient.json"
    if transient.is_file():
        import json
        for row in json.loads(transient.read_text()):
            tr.add_row(row["label"], f"{row['iae_0_2']:.4g}", f"{row['iae_0_8']:.4g}", str(row["resets"]))
        out_console.print(tr)
    out_console.print(f"outputs in {out}/: metrics.json, claims.json, " + ", ".join(f"{f}.png, {f}/*.csv" for f in figures))


@app.command()
def validate(config: Path = typer.Argument(..., help="scenario TOML file"), settings: list[str] = _SET_OPTION):
    """Check a scenario file without running it: what `run` would refuse, and its warnings."""
    from .study.config import ConfigError, load_config
    try:
        cfg = load_config(config, settings or ())
    except ConfigError as exc:
        _fail(str(exc))
    for line in _validate_warnings(config, cfg):
        _warn(line)
    out_console.print(f"{config}: valid ({cfg.controller.kind} controller, {cfg.simulation.duration:g} s)",
                      soft_wrap=True, markup=False, highlight=False)


def _validate_warnings(config: Path, cfg) -> list:
    """The scenario's warnings (gain design, limits), computed without the compiled engine."""
    from .study.scenario import Scenario
    try:
        return Scenario(cfg, config.parent).warnings()
    except (ValueError, OSError) as exc:
        _fail(str(exc))


@app.command()
def sweep(spec: Path = typer.Argument(..., help="a sweep definition (SWEEP.toml), or a scenario TOML file with --vary"),
          out: Path = typer.Option(..., "--out", help="output folder: sweep.json, sweep.jsonl, results.parquet, "
                                                      "summary.json"),
          vary: list[str] = typer.Option(None, "--vary", help="KEY=uniform:LOW:HIGH or KEY=normal:MEAN:STD "
                                                             "(repeatable; with a scenario file)"),
          runs: int = typer.Option(None, "--runs", help="number of runs (draws per grid point); default 100 with "
                                                       "--vary, the file's otherwise"),
          seed: int = typer.Option(None, "--seed", help="seed of the draws (same seed, same sweep); default 0"),
          workers: int = typer.Option(0, "--workers", help="threads (0: all cores)"),
          force_new: bool = typer.Option(False, "--force-new", help="discard a different sweep found in OUT"),
          scheduler: str = typer.Option(None, "--scheduler", help="a Dask scheduler ADDRESS (tcp://host:port): "
                                                                 "run on that cluster"),
          settings: list[str] = _SET_OPTION):
    """Sweep on all cores (grids and seeded draws); resumable: rerun the same command to finish
    an interrupted sweep.  Exit 130 when interrupted, 1 when every run diverged."""
    from .study.config import ConfigError
    from .study.sweep import MAX_RUNS, Axis, Sweep, SweepFolder, SweepFolderError, is_sweep_file, load_sweep
    from .study.sweep import parse_variation
    from .study.scenario import Scenario

    if workers < 0 or workers > 4096:
        _fail(f"--workers: must be 0 (all cores) or a thread count up to 4096 (got {workers})")
    if runs is not None and not 1 <= runs <= MAX_RUNS:
        _fail(f"--runs: must be in [1, {MAX_RUNS}] (got {runs})")
    if seed is not None and not 0 <= seed < 2 ** 63:
        _fail(f"--seed: must be in [0, 2**63) (got {seed})")
    try:
        if is_sweep_file(spec):
            if vary:
                _fail(f"--vary: {spec} is a sweep definition; put the axes in the file")
            sw = load_sweep(spec, settings or ())
            if runs is not None or seed is not None:
                sw = Sweep(sw.base, sw.axes, sw.runs if runs is None else runs, sw.seed if seed is None else seed,
                           sw.keep, sw.source)
        else:
            if not vary:
                _fail(f"--vary: {spec} is a scenario; give --vary KEY=DIST:A:B, or a sweep definition file")
            base = Scenario.from_toml(spec, settings or ())
            sw = Sweep(base, [Axis.from_variation(parse_variation(v)) for v in vary], 100 if runs is None else runs,
                       0 if seed is None else seed)
    except ConfigError as exc:
        _fail(str(exc))
    _check_out(out)
    client = _dask_client(scheduler) if scheduler else None
    stop, restore = _stop_on_signals()
    try:
        with SweepFolder(out, sw.identity(), force_new) as folder:
            res = _sweep_in(folder, sw, workers, client, stop)
    except SweepFolderError as exc:
        _fail(str(exc))
    except OSError as exc:  # e.g. the disk filled up: what was recorded stays, rerun to resume
        _fail(f"--out: cannot write to {out} ({exc.strerror or exc}); the runs recorded so far are kept")
    finally:
        if client is not None:
            client.close()
        restore()
    if res.interrupted:
        _ignore_signals()  # a further Ctrl-C while exiting must not kill or trace back
        try:
            _write_tables(sw, res, out, spec)  # what finished, marked incomplete (atomic writes)
        except typer.Exit:  # it could not write them (said in one line): still an interruption
            pass
        _interrupted(f"interrupted: {res.done} of {len(res)} done; rerun to resume")
    _sweep_report(sw, res, out, spec)


def _dask_client(address: str):
    try:
        from distributed import Client
    except ImportError:
        _fail("--scheduler: needs dask.distributed (pip install 'hsmc[cluster]')")
    try:
        return Client(address, timeout=5)
    except Exception as exc:  # noqa: BLE001 - any connection failure is a bad address
        _fail(f"--scheduler: cannot connect to {address} ({type(exc).__name__}: {exc})".replace("\n", " "))


def _stop_on_signals():
    """SIGINT and SIGTERM set the returned event (the sweep then stops within about one
    run's time); a second or third signal is ignored, so there is never a traceback."""
    import threading

    stop = threading.Event()
    old = {}

    def handler(signum, frame):
        stop.set()

    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            old[s] = signal.signal(s, handler)
    except ValueError:  # not the main thread: no handlers (the caller's stop rules)
        pass

    def restore():
        for s, h in old.items():
            signal.signal(s, h)
    return stop, restore


def _interrupt_on_sigterm():
    """SIGTERM raises KeyboardInterrupt as Ctrl-C does (so the atomic writers remove their
    temporary files); returns the function that puts the old handler back."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        return lambda: None
    return lambda: signal.signal(signal.SIGTERM, old)


def _ignore_signals():
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
    except ValueError:
        pass


def _sweep_in(folder, sw, workers, client, stop):
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    from rich.text import Text

    from .study.batch import run_batch

    class Rate(ProgressColumn):
        def render(self, task):
            return Text("" if not task.speed else f"{task.speed:.3g} runs/s")

    traj_dir = folder.out / "trajectories"

    def on_trajectory(i, traj):
        traj_dir.mkdir(exist_ok=True)
        traj.write_csv(traj_dir / f"run_{i:06d}.csv")

    def warn(message):
        err_console.print(f"warning: {message}", markup=False, emoji=False, highlight=False, soft_wrap=True)

    with Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), Rate(), TimeElapsedColumn(),
                  TextColumn("left"), TimeRemainingColumn(), console=err_console, transient=True,
                  disable=not err_console.is_terminal) as bar:
        task = bar.add_task("sweep", total=sw.total)
        return run_batch(sw.points(), total=sw.total, workers=workers or None, client=client, tag=folder.tag,
                         checkpoint=folder.records, progress=lambda done, total: bar.update(task, completed=done),
                         stop=stop, keep=sw.keep, on_trajectory=on_trajectory, warn=warn, hold=False)


def _write_tables(sw, res, out: Path, spec: Path):
    """results.parquet and summary.json of the runs finished so far, each written atomically.

    Also after an interruption: then they hold the finished runs only, and summary.json
    says ``"complete": false`` with ``done`` of ``total``; a rerun that completes the sweep
    rewrites both.  sweep.jsonl stays the record of truth (a crash, SIGKILL, leaves
    the tables of the last completed or interrupted invocation).  Both are streamed from
    sweep.jsonl (the sweep holds each run's outcome only, not its metrics)."""
    from .paper.experiments import write_json
    from .study.batch import checkpoint_records, write_checkpoint_parquet
    from .study.sweep import summarize

    records = out / "sweep.jsonl"
    summary = summarize(rec["metrics"] for rec in checkpoint_records(records, res.ids))
    summary.update(config=str(spec), identity=sw.identity_hash(), axes=[ax.to_dict() for ax in sw.axes],
                   seed=sw.seed, draws_per_point=sw.runs, resumed=res.resumed, complete=not res.interrupted,
                   done=res.done, total=len(res))
    outputs = [out / "sweep.jsonl"]
    try:
        write_checkpoint_parquet(records, out / "results.parquet", res.ids)
        outputs.append(out / "results.parquet")
    except ImportError:
        err_console.print("note: results.parquet not written (needs pyarrow: pip install 'hsmc[dataframe]')",
                          markup=False, emoji=False, highlight=False)
    except OSError as exc:
        _fail(f"--out: cannot write {out / 'results.parquet'} ({exc.strerror or exc})")
    try:
        write_json(out / "summary.json", summary)
    except OSError as exc:
        _fail(f"--out: cannot write {out / 'summary.json'} ({exc.strerror or exc})")
    outputs.append(out / "summary.json")
    return summary, outputs


def _sweep_report(sw, res, out: Path, spec: Path):
    from rich.text import Text

    summary, outputs = _write_tables(sw, res, out, spec)
    title = (f"{sw.base.name}: {summary['runs']} runs ({res.resumed} resumed), {summary['diverged']} diverged"
             + (f", {summary['errors']} failed" if summary["errors"] else ""))
    table = Table(title=Text(title))
    for col in ("metric", "mean", "std", "5 %", "median", "95 %"):
        table.add_column(col, justify="right")
    rows = list(summary["metrics"].items())
    for w, ms in summary["windows"].items():
        rows += [(f"{w}.{k}", s) for k, s in ms.items()]
    for key, s in rows:
        table.add_row(Text(key), *(f"{s[x]:.4g}" for x in ("mean", "std", "q05", "median", "q95")))
    out_console.print(table)
    if (out / "trajectories").is_dir():
        outputs.append(out / "trajectories")
    out_console.print("outputs: " + ", ".join(map(str, outputs)), markup=False, emoji=False, highlight=False)
    bad = sum(s != "ok" for s in res.statuses)
    if res.metrics and bad == len(res.metrics):
        first = next((e for e in res.errors if e), None)
        what = f"all {bad} runs failed ({first})" if summary["errors"] else f"all {bad} runs diverged"
        _fail(what, 1)


@app.command()
def plot(folder: Path = typer.Argument(..., help="sweep folder (results.parquet, or an older sweep.jsonl)"),
         x: str = typer.Option(..., "--x", help="drawn value on the x axis, e.g. plant.theta.0"),
         y: str = typer.Option(None, "--y", help="a second drawn value: a heat map over x × y"),
         metric: str = typer.Option("rms_error", "--metric", help="metric, e.g. rms_error or windows.late.rms_error"),
         ratio_to: str = typer.Option(None, "--ratio-to",
                                      help="divide by another metric, or by the same metric of a baseline sweep FOLDER"),
         out: Path = typer.Option(None, "--out",
                                  help="image file (.png, .svg, .pdf); default FOLDER/plot_<metric>_<x>[_<y>].png")):
    """Plot a sweep: a metric against one drawn value (curve) or two (heat map)."""
    from .study.sweep_plots import cli_plot
    raise typer.Exit(cli_plot(folder, x, y, metric, out, ratio_to=ratio_to))


@app.command()
def compare(configs: list[Path] = typer.Argument(..., help="two or more scenario TOML files (the first is the "
                                                          "reference of the ratios), or one comparison file "
                                                          "(COMPARE.toml: configs, seeds, set; or the grid: "
                                                          "scenarios, controllers, conditions, seeds; resumable)"),
            out: Path = typer.Option(..., "--out", help="output folder: compare.json, compare.md, compare.png "
                                                        "(and compare_box.png with --seeds)"),
            settings: list[str] = _SET_OPTION,
            seeds: int = typer.Option(None, "--seeds", help="run each config with simulation.noise.seed = 0 .. N-1: "
                                                           "mean and 95 % confidence interval per metric (N >= 2; "
                                                           "a grid file: replaces its seeds, N >= 1)"),
            workers: int = typer.Option(0, "--workers", help="threads (0: all cores)"),
            scheduler: str = typer.Option(None, "--scheduler", help="a Dask scheduler ADDRESS (tcp://host:port): "
                                                                   "run a grid comparison file on that cluster"),
            force_new: bool = typer.Option(False, "--force-new", help="a grid comparison file: discard another "
                                                                     "comparison found in OUT")):
    """Compare configs side by side: each runs its own scenario; their controllers and gains, metrics
    (whole run and per metrics window) and ratios to the first config, error and torque norms overlaid
    (docs/comparison.md).  --set applies to every config.  One COMPARE.toml with ``scenarios``:
    scenarios x controllers x conditions x seeds, resumable (rerun the same command)."""
    from .study import compare as C

    if workers < 0 or workers > 4096:
        _fail(f"--workers: must be 0 (all cores) or a thread count up to 4096 (got {workers})")
    if len(configs) == 1:  # a comparison file: a file that is not TOML is its own one-line error
        try:
            C.read_toml(configs[0])
        except C.ConfigError as exc:
            _fail(" ".join(str(exc).split()))
    if len(configs) == 1 and C.is_grid_file(configs[0]):
        raise typer.Exit(_compare_grid(C, configs[0], out, settings, seeds, workers, scheduler, force_new))
    for flag, given in (("--scheduler", scheduler), ("--force-new", force_new)):
        if given:
            _fail(f"{flag}: only for a comparison file with scenarios (the grid form, docs/comparison.md)")
    spec = None
    try:
        if len(configs) == 1 and C.is_compare_file(configs[0]):
            spec = C.load_compare_file(configs[0], settings or (), seeds)
            configs, settings, seeds = spec.configs, spec.settings, spec.seeds
        entries, notes = C.load_entries(configs, settings or (), seeds)
    except (C.CompareError, ValueError) as exc:
        _fail(str(exc))
    _check_out(out)
    for line in [f"{e.path}: {w}" for e in entries for w in e.warnings] + notes:
        _warn(line)
    result, written, resumed = _compare_run(C, entries, notes, settings, seeds, out, spec, workers)
    _print_compare(result, written)
    if resumed:
        out_console.print(f"{resumed} runs taken from {out / C.CHECKPOINT} (recorded by an earlier call)",
                          markup=False, emoji=False, highlight=False)
    bad = [(c["name"], s) for c in result["configs"] for s in ([c["status"]] if not seeds else c["status"])
           if s != "ok"]
    if bad:
        _fail(f"{len(bad)} of {sum(len(e.scenarios) for e in entries)} runs did not end ok ("
              + ", ".join(sorted({f'{n}: {s}' for n, s in bad})) + "); compare.md gives each config's status", 1)


def _compare_grid(C, spec: Path, out: Path, settings, seeds, workers: int, scheduler, force_new: bool) -> int:
    """``hsmc compare COMPARE.toml`` with scenarios: validate every cell (exit 2, nothing written),
    run on the sweep machinery (resumable; Ctrl-C keeps the records, exit 130), write the outputs;
    exit 1 when some run did not end ok."""
    from .study import tune as T
    from .study.sweep import SweepFolderError
    try:
        grid = C.load_grid(spec, settings or (), seeds)
        plan = T.plan_tuning(grid)
    except C.CompareError as exc:
        _fail(str(exc))
    _check_out(out)
    client = _dask_client(scheduler) if scheduler else None
    stop, restore = _stop_on_signals()
    try:
        if plan is not None:
            grid = _auto_tune(T, grid, plan, workers, stop)
        with _CompareProgress(grid.total) as prog:
            res, records, traces = C.run_grid(grid, out, workers=workers or None, client=client, stop=stop,
                                              progress=prog, force_new=force_new, warn=_warn)
        if records is None or stop.is_set():
            _ignore_signals()
            _interrupted(f"interrupted: {res.done} of {grid.total} runs done, kept in {out / C.GRID_RECORDS}; "
                         "rerun to resume")
        result = C.build_grid_result(grid, records)
        written = C.write_grid_outputs(result, grid, traces, out, out / C.GRID_RECORDS, res.ids)
    except (SweepFolderError, C.CompareError) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"--out: cannot write to {out} ({exc.strerror or exc}); the runs recorded so far are kept")
    finally:
        if client is not None:
            client.close()
        restore()
    _print_grid(C, result, written, res.resumed)
    bad = [(c["controller"], c["condition"], s) for c in result["cells"] for s in c["status"] if s != "ok"]
    if bad:
        _fail(f"{len(bad)} of {grid.total} runs did not end ok (" + ", ".join(sorted({f"{a}/{b}: {s}" for a, b, s
                                                                                      in bad}))
              + "); compare.md gives the metrics of the others", 1)
    return 0


def _auto_tune(T, grid, plan, workers: int, stop):
    """A grid's auto-tune on its training scenario (``study.tune``): one line per tuned
    controller with its choice; Ctrl-C: nothing written, exit 130."""
    from .study.compare import at_end_note
    with _CompareProgress(plan.total, "tune") as prog:
        tuned = T.tune_grid(grid, plan, workers=workers or None, stop=stop, progress=prog)
    if tuned is None or stop.is_set():
        _ignore_signals()
        _interrupted("interrupted during the auto-tune on the training scenario: nothing written; rerun to start "
                     "it again")
    for name, c in tuned.auto_tune["controllers"].items():
        score = "-inf" if c["objective"] is None else f"{c['objective']:.4g}"
        n = (f"the best of {len(c['trials'])} trials" if c.get("rounds") is None
             else f"the best of round {c['rounds']}'s points, {c['runs']} trials in {c['rounds']} round"
                  + ("s" if c["rounds"] > 1 else ""))
        out_console.print(f"auto-tune {name}: {', '.join(c['chosen'])} ({n} on the "
                          f"training scenario, {Path(tuned.auto_tune['scenario']).name} with tuning.set; objective "
                          f"{score}){at_end_note(c)}", markup=False, emoji=False, highlight=False, soft_wrap=True)
    return tuned


def _print_grid(C, result: dict, written: list, resumed: int) -> None:
    from rich.text import Text
    for s in result["scenarios"]:
        for k in result["conditions"]:
            header, rows = C.grid_table(result, s, k["name"])
            table = Table(title=Text(f"{s}, {k['name']}: mean ± 95 % CI over {result['seeds']} seeds; "
                                     f"(ratio to {result['controllers'][0]['name']})"))
            for col in header:
                table.add_column(Text(col), justify="right")
            for r in rows:
                table.add_row(*(Text(str(x)) for x in r))
            out_console.print(table)
    if resumed:
        out_console.print(f"{resumed} of {result['runs']} runs taken from the records (an earlier call)",
                          markup=False, emoji=False, highlight=False)
    out_console.print("outputs: " + ", ".join(map(str, written)), markup=False, emoji=False, highlight=False)


def _compare_run(C, entries, notes, settings, seeds, out: Path, spec, workers: int):
    """Run and write a comparison; Ctrl-C or SIGTERM: nothing written (the folder removed when
    this call made it), except a comparison file's records (OUT/compare.jsonl), kept to resume.
    While the runs' threads run, a signal only stops them (no KeyboardInterrupt raised there,
    where it could leave a lock held: ``study.batch._ctrl_c_stops``); the runs under way end,
    then the interruption is handled here as one raised anywhere else."""
    created = not out.exists()
    restore = _interrupt_on_sigterm()
    resumed: list = []
    try:
        checkpoint = None
        if spec is not None and seeds:
            out.mkdir(parents=True, exist_ok=True)
            checkpoint = out / C.CHECKPOINT
        stop, restore_stop = _stop_on_signals()  # while the runs' threads run (study.batch._ctrl_c_stops)
        try:
            with _CompareProgress(sum(len(e.scenarios) for e in entries)) as prog:
                metrics, trajs = C.run_entries(entries, workers or None, prog, checkpoint, resumed, stop)
        finally:
            restore_stop()
        result = C.build_result(entries, metrics, settings or (), notes, seeds, trajs,
                                spec.name if spec is not None else None)
        written = C.write_outputs(result, entries, trajs, out)
    except KeyboardInterrupt:
        _ignore_signals()
        if checkpoint is not None and checkpoint.is_file():
            _interrupted(f"interrupted: the finished runs are kept in {checkpoint}; rerun to resume")
        _remove_if_created(out, created)
        _interrupted("interrupted: nothing written")
    except OSError as exc:
        if checkpoint is None:
            _remove_if_created(out, created)
        _fail(f"--out: cannot write to {out} ({exc.strerror or exc})")
    finally:
        restore()
    return result, written, (resumed[0] if resumed else 0)


def _remove_if_created(out: Path, created: bool) -> None:
    if created:
        shutil.rmtree(out, ignore_errors=True)


class _CompareProgress:
    """A progress bar on a terminal (nothing in a pipe or a log)."""

    def __init__(self, total: int, label: str = "compare"):
        self.total, self.bar, self.label = total, None, label

    def __enter__(self):
        if err_console.is_terminal:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
            self.bar = Progress(TextColumn(self.label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                console=err_console, transient=True)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=self.total)
        return self

    def __call__(self, done: int, total: int):
        if self.bar is not None:
            self.bar.update(self.task, completed=done)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.stop()
        return False


def _print_compare(result: dict, written: list) -> None:
    from rich.text import Text

    from .study.compare import gains_rows, metric_rows
    for title, (header, rows) in (("controllers and the gains they ran with", gains_rows(result)),
                                  ("metrics" + (f": mean ± 95 % CI over {result['seeds']} seeds" if result["seeds"]
                                                else "") + "; (ratio to the first config)", metric_rows(result))):
        table = Table(title=Text(title))
        for col in header:
            table.add_column(Text(col), justify="right")
        for r in rows:
            table.add_row(*(Text(str(x)) for x in r))
        out_console.print(table)
    out_console.print("outputs: " + ", ".join(map(str, written)), markup=False, emoji=False, highlight=False)


@app.command()
def report(folder: Path = typer.Argument(..., help="a run, reproduce, sweep or compare output folder"),
           out: Path = typer.Option(None, "--out", help="HTML file (default FOLDER/report.html)")):
    """Write one self-contained HTML report (config, metrics, claims, every figure) that opens offline."""
    from .report import cli_report
    raise typer.Exit(cli_report(folder, out))


@app.command()
def design(config: Path = typer.Argument(..., help="a scenario TOML (its optional 'design' table sets the search), "
                                                  "or a design file: scenario = PATH and a 'design' table"),
           out: Path = typer.Option(..., "--out", help="output folder: design.json, design.csv, design.png, runs/"),
           runs: bool = typer.Option(None, "--runs/--no-runs", help="run each design at its own K (default: the "
                                                                     "file's design.run, true)")):
    """The gain design of Section II.A: the smallest switching gain K >= |Δβ|max of classical SMC over
    Omega and of the hybrid design per candidate subset, against the number of candidates N (a lower
    bound, with the worst state found); then each design run at its own K (docs/design.md)."""
    from rich.text import Text

    from .study import design as D
    from .study.config import ConfigError

    try:
        job = D.load_design(config)
    except ConfigError as exc:
        _fail(str(exc))
    _check_out(out)
    say = lambda text: err_console.print(text, markup=False, emoji=False, highlight=False)  # noqa: E731
    try:
        result = D.compute(job, say)
        if job.settings.run if runs is None else runs:
            result["runs"] = D.run_designs(job, result, out, say)
        written = D.write_outputs(result, out)
    except ValueError as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        _interrupted("interrupted: design.json, design.csv and design.png not written")
    header, rows = D.table_rows(result)
    shown = {"design": "design", "counts": "N", "candidates": "cand.", "k_min": "K_min", "sampled_k_min": "sampled",
             "gain_factor": "x K", "status": "status", "rms_after_transient": "RMS", "peak_error": "peak",
             "layer_loop_gain": "loop gain", "bound_held": "held", "tracks": "tracks"}
    table = Table(title=Text(f"{result['scenario']}: K_min >= max |Δβ_j| (a lower bound; {result['robot']}, "
                             f"{result['assumptions']['region']} region; errors in rad after the transient)"))
    for col in shown.values():
        table.add_column(col, justify="right")
    for row in rows:
        cells = dict(zip(header, row))
        table.add_row(*(Text("" if cells[c] is None else f"{cells[c]:.4g}" if isinstance(cells[c], float)
                             else str(cells[c])) for c in shown))
    out_console.print(table)
    sc = result["scaling"]
    if sc["reference_k_n1"]:
        worst = max(abs(r["ratio_to_1_over_n_minus_1"] - 1) for r in sc["rows"])
        out_console.print(f"K_min(N) (N - 1) / K_min(1): within {worst:.1e} of 1 for every N (Δβ linear in "
                          "θ - θ_i, cells of half-width (upper - lower) / (2 (N - 1)))", markup=False, emoji=False)
    if "paper" in result:
        pc = result["paper"]
        ours = ", ".join(f"{m} region {v['k']:.5g} ({v['ratio_to_paper']:.3g}x)" for m, v in pc["ours"].items())
        out_console.print(f"paper (Section II.A): K >= {pc['k']:g}; ours, classical: {ours}; S(0)'M(0)S(0) <= "
                          f"{pc['initial_level']:g} in the paper, {pc['initial_level_ours']['value']:.5g} here",
                          markup=False, emoji=False)
    out_console.print("outputs: " + ", ".join(map(str, written)) + (f", {out / 'runs'}" if result.get("runs") else ""),
                      markup=False, emoji=False)


@app.command()
def rehearse(config: Path = typer.Argument(..., help="scenario TOML file"),
             out: Path = typer.Option(..., "--out", help="output folder (created)"),
             robot: str = typer.Option(None, "--robot", help="ur, franka or none (default: by the config's robot)"),
             rate: float = typer.Option(None, "--rate", help="control rate, Hz (default: the robot's)"),
             duration: float = typer.Option(None, "--duration", help="seconds (default: the config's)"),
             viewer: bool = typer.Option(False, "--viewer", help="show the arm (MuJoCo's viewer; needs a display)"),
             rt_priority: int = typer.Option(0, "--rt-priority", help="SCHED_FIFO priority of both processes "
                                                                      "(0: ordinary scheduling)")):
    """Rehearse a run on the robot: the controller and its safety layer against a MuJoCo arm in another
    process, paced to wall-clock time (docs/deploy.md).  Ctrl-C stops it safely."""
    from .deploy.rehearsal import cli_rehearse
    raise typer.Exit(cli_rehearse(config, out, robot, rate, duration, viewer, rt_priority))


@app.command()
def bench(json_out: bool = typer.Option(False, "--json", help="print the results as JSON"),
          quick: bool = typer.Option(False, "--quick", help="fewer repetitions (a smoke test)")):
    """Run the benchmark suite (benchmarks/) and write benchmarks/results.json."""
    from .bench import main as bench_main
    bench_main(json_out=json_out, quick=quick)


_SIGINT_SEEN: list = []  # a Ctrl-C reached _on_sigint during this main()


def _on_sigint(signum, frame):
    """Python's own SIGINT handler (KeyboardInterrupt), which also records the Ctrl-C: a
    KeyboardInterrupt raised inside a ctypes callback is printed and dropped ("Exception
    ignored", llvmlite's during a numba compile), and the compile then fails with another
    error, which main() must still report as the interrupt."""
    _SIGINT_SEEN.append(signum)
    signal.default_int_handler(signum, frame)


_on_sigint.raises_keyboard_interrupt = True  # study.batch._ctrl_c_stops stands in for it as for Python's


def _interruptible() -> None:
    """Ctrl-C (SIGINT) interrupts every command, even when this process was started with it
    ignored (a shell's background job, a test harness started so): one line, exit 130."""
    _SIGINT_SEEN.clear()
    try:
        if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, signal.default_int_handler):
            signal.signal(signal.SIGINT, _on_sigint)
    except ValueError:  # pragma: no cover - not the main thread
        pass
    if not getattr(sys.unraisablehook, "drops_keyboard_interrupt", False):
        sys.unraisablehook = _quiet_interrupts(sys.unraisablehook)


def _quiet_interrupts(hook):
    """``sys.unraisablehook`` without the "Exception ignored ... KeyboardInterrupt" report of a
    Ctrl-C dropped in a callback (main() reports the interrupt in its one line)."""
    def quiet(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _SIGINT_SEEN.append(signal.SIGINT)
            return
        hook(unraisable)
    quiet.drops_keyboard_interrupt = True
    return quiet


def main():
    _interruptible()
    try:  # typer >= 0.20 vendors its own click
        from typer._click import exceptions as click_exc
    except ImportError:  # pragma: no cover
        from click import exceptions as click_exc
    try:
        code = app(standalone_mode=False)
    except click_exc.NoArgsIsHelpError as exc:
        out_console.print(exc.ctx.get_help(), markup=False, highlight=False)
        sys.exit(0)
    except click_exc.UsageError as exc:  # bad arguments: one line, exit 2, like a bad config
        where = f"{exc.ctx.command_path}: " if exc.ctx is not None else ""
        err_console.print(f"error: {where}{exc.format_message()}", markup=False, emoji=False, highlight=False,
                          soft_wrap=True)
        sys.exit(2)
    except click_exc.ClickException as exc:
        err_console.print(f"error: {exc.format_message()}", markup=False, emoji=False, highlight=False,
                          soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        code = 130
    except Exception as exc:
        if not _SIGINT_SEEN:
            raise
        code = 130  # a library's error after a Ctrl-C it dropped (numba's compiler, mid-compile)
    if code == 130 and not _INTERRUPT_SAID:  # typer turns a Ctrl-C in a command into a silent exit 130
        err_console.print("interrupted", markup=False, emoji=False, highlight=False)
    if code == 130:
        _forget_unhandled_interrupt()
    sys.exit(code if isinstance(code, int) else 0)


def _forget_unhandled_interrupt():
    """Exit 130 after Ctrl-C, not death by SIGINT.  CPython marks a KeyboardInterrupt that
    leaves an ``exec`` of a string (numba compiles through them) as unhandled, even when a
    caller catches it, and at exit then kills itself with SIGINT: seen as return code -2 in
    about one Ctrl-C in ten during a compile.  Evaluating a string resets the mark."""
    exec("pass")  # noqa: S102 - a constant string


if __name__ == "__main__":
    main()
