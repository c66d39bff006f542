"""Plots of :class:`~hsmc.sim.results.Trajectory` data, kept apart from the results.

As in python-control, the functions here take data and return a
:class:`matplotlib.figure.Figure`; they never call ``plt.show()`` and never touch
pyplot's global state or the backend.  Figures are built with
``matplotlib.figure.Figure`` directly, so they render (``fig.savefig`` or
:func:`save_figure`) without a display and do not leak into pyplot's figure manager;
in a notebook display one with ``IPython.display.display(fig)`` or return it from a
cell.

* :func:`plot_paper_figure` - the paper's Figs. 1-2 layout: one column per run, rows
  a, b: tracking errors of joints 1, 2 (red), rows c, d: torques; dotted lines at the
  estimator resets (candidate switches).
* :func:`plot_tracking` - the paper's Fig. 3 layout: desired (dashed) and actual
  (solid) joint positions, and a row of torques.
* :func:`plot_run` - everything about one run of an n-joint arm (``hsmc run``,
  ``Trajectory.plot``): per-joint error and torque grids, the uncertain parameters'
  estimate against the truth, the candidate in the loop and the resets, the plant's
  parameter jumps.
* :func:`save_figure` - write a figure (PNG by default) atomically.

Annotations name :class:`~hsmc.sim.results.Trajectory` without importing it (the results
import this module for ``Trajectory.plot``: no import circle).
"""

from __future__ import annotations

import os
import re
import string
import textwrap
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, MaxNLocator

from .._io import atomic_open
from ..units import parameter_unit

__all__ = ["plot_paper_figure", "plot_tracking", "plot_run", "save_figure", "parameter_unit", "shown_parameters"]

COL_WIDTH = 4.2   # inches per column
ROW_HEIGHT = 1.9  # inches per row
DPI = 120
ERROR_COLOR = "tab:red"
SWITCH_COLOR = "0.45"
MANY_SWITCHES = 60


# ----------------------------------------------------------------------------- helpers

def _check_runs(runs: Mapping[str, Trajectory]) -> int:
    """The common number of joints of the runs (a non-empty mapping)."""
    if not isinstance(runs, Mapping):
        raise TypeError("runs must be a dict mapping a column title to a Trajectory")
    if not runs:
        raise ValueError("runs is empty: give at least one Trajectory")
    ns = {name: traj.n for name, traj in runs.items()}
    if len(set(ns.values())) != 1:
        raise ValueError(f"the runs have different numbers of joints: {ns}")
    return next(iter(ns.values()))


def _letter(i: int) -> str:
    letters = string.ascii_lowercase
    return letters[i] if i < len(letters) else f"{letters[i // 26 - 1]}{letters[i % 26]}"


def _panel_letter(ax, letter: str) -> None:
    """The row label ("a", "b", ...) in the panel's upper right corner, as in the paper."""
    ax.text(0.985, 0.94, letter, transform=ax.transAxes, ha="right", va="top",
            fontsize=10, fontweight="bold", zorder=5,
            bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.75))


def _switch_lines(ax, traj: Trajectory) -> None:
    """Faint vertical dotted lines at the reset times (one LineCollection, not lines)."""
    if not traj.switches:
        return
    times = np.array([rec.t for rec in traj.switches], dtype=float)
    many = len(times) > MANY_SWITCHES
    ax.vlines(times, 0.0, 1.0, transform=ax.get_xaxis_transform(),
              colors=SWITCH_COLOR, linestyles=":", linewidths=0.4 if many else 0.8,
              alpha=0.35 if many else 0.55, zorder=0.5, label="_switches")


def _column_title(name: str, traj: Trajectory) -> str:
    return f"{name} (diverged at t = {traj.t[-1]:.3g} s)" if traj.diverged and len(traj.t) else str(name)


def _finish_time_axis(ax, traj: Trajectory) -> None:
    if len(traj.t) > 1:
        ax.set_xlim(traj.t[0], traj.t[-1] + traj.period)


def _position_handles() -> list:
    return [Line2D([], [], color="black", linewidth=1.0, label="actual $q_j$"),
            Line2D([], [], color="black", linestyle="--", linewidth=1.0, label="desired $q_{dj}$")]


def _switch_handle() -> Line2D:
    return Line2D([], [], color=SWITCH_COLOR, linestyle=":", linewidth=1.0, label="estimator reset (switch)")


def _figure_legend(fig: Figure, handles: list) -> None:
    """One legend for the whole figure, below the axes (in-axes legends hide data)."""
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6),
               fontsize=8, frameon=False)


def _style(ax) -> None:
    ax.grid(True, linewidth=0.4, alpha=0.4)
    ax.tick_params(labelsize=8)


# ----------------------------------------------------------------------------- figures

def plot_paper_figure(runs: Mapping[str, Trajectory], title: str | None = None,
                      zoom_after: float | None = None) -> Figure:
    """The paper's Figs. 1-2: one column per run (in dict order, titled by the key).

    Rows, for n joints: tracking error e_j = q_j - q_dj of joints 1..n (red, rad), then
    torques tau_j of joints 1..n (N·m), labelled a, b, ... in the corner.  The columns
    share their time axis; the error rows carry faint dotted lines at the estimator
    resets (``traj.switches``).  Axes are ``fig.axes`` in row-major order; in each, the
    first line is the plotted signal.  With ``zoom_after`` the error rows' y-limits fit
    the errors for t >= zoom_after (the initial transient runs off the axes), so the
    steady-state differences between columns become visible; all columns share them.
    """
    n = _check_runs(runs)
    ncols, nrows = len(runs), 2 * n
    zoom = None
    if zoom_after is not None:
        peaks = [np.abs(tr.e[tr.window_slice(zoom_after, np.inf)]).max(initial=0.0) for tr in runs.values()]
        zoom = 1.1 * max(max(peaks), 1e-12)
    fig = Figure(figsize=(COL_WIDTH * ncols, ROW_HEIGHT * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex="col", squeeze=False)
    for c, (name, traj) in enumerate(runs.items()):
        for j in range(n):
            ax = axes[j, c]
            ax.plot(traj.t, traj.e[:, j], color=ERROR_COLOR, linewidth=0.9, label=f"$e_{j + 1}$")
            _switch_lines(ax, traj)
            ax.axhline(0.0, color="0.6", linewidth=0.5, zorder=0.6)
            if zoom is not None:
                ax.set_ylim(-zoom, zoom)
            if c == 0:
                ax.set_ylabel(f"$e_{j + 1}$ (rad)" + ("" if zoom is None else f", t ≥ {zoom_after:g} s"))
            ax = axes[n + j, c]
            ax.plot(traj.t, traj.tau[:, j], color="black", linewidth=0.7, label=fr"$\tau_{j + 1}$")
            if c == 0:
                ax.set_ylabel(fr"$\tau_{j + 1}$ (N·m)")
        for r in range(nrows):
            ax = axes[r, c]
            _style(ax)
            _panel_letter(ax, _letter(r))
            _finish_time_axis(ax, traj)
        axes[0, c].set_title(_column_title(name, traj), fontsize=10)
        axes[-1, c].set_xlabel("t (s)")
    if any(traj.switches for traj in runs.values()):
        _figure_legend(fig, [Line2D([], [], color=ERROR_COLOR, linewidth=1.0, label="tracking error $e_j$"),
                             _switch_handle()])
    if title:
        fig.suptitle(title)
    return fig


def plot_tracking(runs: Mapping[str, Trajectory], title: str | None = None) -> Figure:
    """The paper's Fig. 3: per run (column), desired vs actual position of each joint.

    Rows 1..n: q_j (black solid) and q_dj (black dashed, drawn on top) in rad; last
    row: all torques tau_1..tau_n (N·m).  Axes are ``fig.axes`` in row-major order; in
    a position axis the lines are [q_j, q_dj], in the torque axis [tau_1, ..., tau_n].
    """
    n = _check_runs(runs)
    ncols, nrows = len(runs), n + 1
    fig = Figure(figsize=(COL_WIDTH * ncols, ROW_HEIGHT * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex="col", squeeze=False)
    for c, (name, traj) in enumerate(runs.items()):
        for j in range(n):
            ax = axes[j, c]
            ax.plot(traj.t, traj.q[:, j], color="black", linestyle="-", linewidth=0.9, label=f"$q_{j + 1}$")
            ax.plot(traj.t, traj.q_des[:, j], color="black", linestyle="--", linewidth=0.9,
                    label=f"$q_{{d{j + 1}}}$")
            if c == 0:
                ax.set_ylabel(f"$q_{j + 1}$, $q_{{d{j + 1}}}$ (rad)")
        ax = axes[n, c]
        for j in range(n):
            ax.plot(traj.t, traj.tau[:, j], color=f"C{j}", linewidth=0.7, label=fr"$\tau_{j + 1}$")
        if c == 0:
            ax.set_ylabel(r"$\tau$ (N·m)")
        for r in range(nrows):
            _style(axes[r, c])
            _finish_time_axis(axes[r, c], traj)
        axes[0, c].set_title(_column_title(name, traj), fontsize=10)
        axes[-1, c].set_xlabel("t (s)")
    _figure_legend(fig, _position_handles() + [Line2D([], [], color=f"C{j}", linewidth=1.2,
                                                       label=fr"$\tau_{j + 1}$") for j in range(n)])
    if title:
        fig.suptitle(title)
    return fig


# ----------------------------------------------------------------------------- one run, n joints

GRID_COL_WIDTH = 4.0   # inches per column of plot_run's joint grids (3 columns or fewer)
GRID_COL_WIDTH_4 = 3.5  # ... with 4 columns (7 or 8 joints)
GRID_ROW_HEIGHT = 1.55  # inches per row of plot_run
EVENT_COLOR = "tab:purple"
ESTIMATE_COLOR = "tab:blue"
MAX_PARAMETER_PANELS = 6
FEW_PARAMETERS = 4  # up to this many, every parameter gets a panel
CHANGE_RTOL = 1e-9  # a parameter "changes" if its range exceeds this times its size (or 1e-12)


def _grid_columns(n: int) -> int:
    """Columns of the per-joint grids: every joint side by side up to 3; 2 x 2 for 4; 3 wide
    for 5, 6 and 9; 4 wide for 7, 8 and more (at most one empty cell for 5 .. 8 joints)."""
    if n <= 3:
        return max(n, 1)
    if n == 4:
        return 2
    if n in (5, 6, 9):
        return 3
    return 4


def _param_label(traj: Trajectory, k: int) -> str:
    """Parameter k's display name: its ``param_names`` entry, or θ_{k+1} (mathtext) for unnamed
    or generic ("theta3") parameters."""
    names = traj.param_names
    name = str(names[k]) if names is not None and k < len(names) else ""
    generic = re.fullmatch(r"theta_?(\d+)", name)
    if not name or generic:
        return fr"$\theta_{{{k + 1}}}$"
    return name


def _joint_label(traj: Trajectory, j: int) -> str:
    names = traj.joint_names
    if names is not None and j < len(names) and str(names[j]):
        return str(names[j])
    return f"joint {j + 1}"


def _changes(x: np.ndarray) -> np.ndarray:
    """Per column: its range (max - min), 0 where it is constant up to rounding."""
    if x.shape[0] == 0:
        return np.zeros(x.shape[1])
    finite = np.where(np.isfinite(x), x, np.nan)
    rng = np.nanmax(finite, axis=0) - np.nanmin(finite, axis=0) if np.isfinite(finite).any() else np.zeros(x.shape[1])
    rng = np.nan_to_num(rng, nan=0.0)
    size = np.nan_to_num(np.nanmax(np.abs(finite), axis=0), nan=0.0)
    return np.where(rng > np.maximum(CHANGE_RTOL * size, 1e-12), rng, 0.0)


def shown_parameters(traj: Trajectory, limit: int = MAX_PARAMETER_PANELS) -> tuple[list[int], str]:
    """Which parameters :func:`plot_run` draws, and a note saying so ("" when all are shown).

    Up to ``FEW_PARAMETERS`` (4), all of them.  Otherwise those whose truth or estimate
    changes during the run, at most ``limit``: first those whose true value changes (largest
    change first), then those whose estimate moves most (by its range max - min)."""
    p = traj.p
    if p <= FEW_PARAMETERS:
        return list(range(p)), ""
    truth, est = _changes(np.asarray(traj.theta)), _changes(np.asarray(traj.theta_hat))
    jumping = [k for k in np.argsort(-truth, kind="stable") if truth[k] > 0]
    moving = [k for k in np.argsort(-est, kind="stable") if est[k] > 0 and truth[k] == 0]
    changing = len(jumping) + len(moving)
    chosen = [int(k) for k in (jumping + moving)[:limit]]
    if not changing:
        return [], f"none of the {p} parameters changes"
    what = "changes" if changing == 1 else "change"
    if len(chosen) < changing:
        note = f"showing {len(chosen)} of {p} parameters, those that {what} most ({changing} {what})"
    else:
        note = f"showing {len(chosen)} of {p} parameters, those that {what}"
    return chosen, note


_PREFIXES = ((1.0, ""), (1e3, "m"), (1e6, "µ"), (1e9, "n"))


def _error_scale(e: np.ndarray) -> tuple[float, str]:
    """(factor, prefix) that puts the largest |e| in [1, 1000) rad, mrad, µrad or nrad."""
    finite = np.abs(e[np.isfinite(e)]) if e.size else np.zeros(0)
    peak = float(finite.max()) if finite.size else 0.0
    for factor, prefix in _PREFIXES:
        if peak * factor >= 1.0:
            return factor, prefix
    return (1.0, "") if peak == 0.0 else _PREFIXES[-1]


def _scaled_ticks(ax, factor: float) -> None:
    """Tick labels in units of 1/factor (the data stay in SI units), no offset text."""
    if factor == 1.0:
        ax.ticklabel_format(axis="y", useOffset=False)
        return
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v * factor:.6g}"))


def _no_offset(ax) -> None:
    """Plain tick labels: an offset / multiplier text would sit on the panel title."""
    ax.ticklabel_format(axis="y", useOffset=False, style="plain")


def _event_lines(ax, traj: Trajectory) -> None:
    """Vertical dash-dot lines at the plant's parameter jumps (``traj.event_times``)."""
    times = np.asarray([float(x) for x in (traj.event_times or [])], dtype=float)
    if times.size:
        ax.vlines(times, 0.0, 1.0, transform=ax.get_xaxis_transform(), colors=EVENT_COLOR,
                  linestyles="-.", linewidths=1.0, alpha=0.75, zorder=2.5, label="_events")


def _event_handle() -> Line2D:
    return Line2D([], [], color=EVENT_COLOR, linestyle="-.", linewidth=1.0, label="parameter jump (plant)")


def _default_title(traj: Trajectory, hybrid: bool) -> str:
    """A description built from the run: joints, parameters, controller type, path, duration."""
    n, p = traj.n, traj.p
    parts = [f"{n}-joint arm"]
    if p:
        named = traj.param_names is not None and p <= 3 and not any(
            re.fullmatch(r"theta_?\d+", str(x)) for x in traj.param_names)
        what = ", ".join(str(x) for x in traj.param_names) if named else f"{p} uncertain parameter" + ("s" if p > 1 else "")
        parts.append(f"unknown {what}" if named else what)
    parts.append("hybrid (estimate resets)" if hybrid else "single model")
    if len(traj.t):
        parts.append(f"{traj.t[-1] + traj.period:.3g} s, {traj.path} path")
    return ", ".join(parts)


def _hide_inner_ticks(axes_grid: list[list], n_used: int, ncols: int) -> None:
    """In a grid filled row by row with ``n_used`` panels, time tick labels only on the lowest
    panel of each column."""
    for idx in range(n_used):
        below = idx + ncols
        ax = axes_grid[idx]
        ax.tick_params(labelbottom=below >= n_used)


def plot_run(traj: Trajectory, title: str | None = None, positions: bool = False,
             zoom_after: float | None = None) -> Figure:
    """Everything about one run of an n-joint arm, readable for 6-7 joints.

    Sections, top to bottom, all on one shared time axis:

    * (``positions=True`` only) q_j (solid) vs q_dj (dashed), one panel per joint;
    * tracking errors e_j = q_j - q_dj (red), one small panel per joint in a grid of up to
      4 columns (titled "e_j · <joint name>", ``traj.joint_names`` or "joint j"); the tick
      labels are in rad, mrad, µrad or nrad (one unit for all joints, in the y label; the
      plotted data stay in rad);
    * torques tau_j (N·m), the same grid;
    * the uncertain parameters: theta_hat (solid) against the true theta (black dashed), one
      panel per parameter titled by its name (``traj.param_names``; theta_k if unnamed),
      its y label the name and the unit the name implies (:func:`parameter_unit`:
      payload_mass -> "payload_mass (kg)").  For p <= 4 every parameter; for more, only
      those whose truth or estimate changes, at most 6 (:func:`shown_parameters`); then
      the y labels are the units alone and the first panel's (left-aligned) title starts
      with "showing m of p parameters, ...";
    * for a hybrid run (``traj.candidate`` not all 0), the candidate in the loop (step
      plot, 0 = none) with a marker at each reset (``traj.switches``, at the new index).

    Every time panel has dash-dot lines at ``traj.event_times`` (the plant's parameter
    jumps); the error, parameter and candidate panels faint dotted lines at the resets.  The
    figure title is ``title``, else ``traj.title``, else one built from n, p, the kind of
    run and the path; "(diverged at t = ...)" is appended for a diverged run.  One figure
    legend (below) explains the line styles; it never lists the joints or parameters.

    ``zoom_after``: the error panels' y-limits fit |e_j| for t >= zoom_after (the initial
    transient runs off the axes).

    ``fig.axes`` order: [positions 1..n], errors 1..n, torques 1..n, parameter panels, then
    the candidate panel.  Lines: error panel [e_j], torque panel [tau_j], parameter panel
    [theta_hat_k, theta_k], candidate panel [candidate (steps-post), reset markers], position
    panel [q_j, q_dj].  Each axes' ``hsmc_role`` attribute is "position", "error", "torque",
    "parameter" or "candidate" (and ``hsmc_index`` the joint or parameter index, 0-based).
    """
    if isinstance(traj, Mapping) or not all(hasattr(traj, a) for a in ("t", "e", "tau", "candidate")):
        raise TypeError("plot_run takes one Trajectory; use plot_paper_figure for a dict of runs")
    lay = _run_layout(traj, positions)
    fig = Figure(figsize=(lay.width, GRID_ROW_HEIGHT * sum(r for _, r in lay.sections) + 0.9), layout="constrained")
    outer = fig.add_gridspec(len(lay.sections), 1, height_ratios=[r for _, r in lay.sections])
    panels = _Panels(fig, traj)
    bottom_axes = _joint_grids(panels, outer, lay, *_error_zoom(traj, zoom_after), zoom_after)
    if lay.brows:
        bottom_axes = _bottom_grid(panels, outer, lay)
    for ax in bottom_axes:
        ax.set_xlabel("t (s)", fontsize=8)
    if panels.first is not None:
        _finish_time_axis(panels.first, traj)
    handles = _run_legend(traj, positions, bool(lay.shown), lay.hybrid)
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), max(3, int(lay.width // 1.7))),
               fontsize=8, frameon=False)
    heading = title if title is not None else (traj.title or _default_title(traj, lay.hybrid))
    if traj.diverged and len(traj.t):
        heading = f"{heading} (diverged at t = {traj.t[-1]:.3g} s)".strip()
    if not lay.brows and lay.note:
        heading = f"{heading}\n({lay.note})"
    if heading:
        fig.suptitle(heading, fontsize=11)
    return fig


class _Layout(NamedTuple):
    """:func:`plot_run`'s grid: joint panels in ``ncols`` columns, the parameter and
    candidate panels below in ``bcols``; ``sections`` are (role, rows) top to bottom."""

    n: int
    hybrid: bool
    shown: list
    note: str
    ncols: int
    nbottom: int
    bcols: int
    brows: int
    sections: list
    width: float


def _run_layout(traj, positions: bool) -> _Layout:
    n = traj.n
    hybrid = bool(np.any(np.asarray(traj.candidate) != 0))
    shown, note = shown_parameters(traj)
    ncols = _grid_columns(n)
    jrows = -(-n // ncols) if n else 0
    nbottom = len(shown) + (1 if hybrid else 0)
    bcols = min(max(nbottom, 1), max(ncols, 3))
    brows = -(-nbottom // bcols) if nbottom else 0
    sections = ([("position", jrows)] if positions else []) + [("error", jrows), ("torque", jrows)]
    if brows:
        sections.append(("bottom", brows))
    width = (GRID_COL_WIDTH_4 if max(ncols, bcols) >= 4 else GRID_COL_WIDTH) * max(ncols, bcols)
    return _Layout(n, hybrid, shown, note, ncols, nbottom, bcols, brows, sections, width)


class _Panels:
    """The figure of :func:`plot_run` and its panels, all on the first panel's time axis."""

    def __init__(self, fig, traj):
        self.fig, self.traj, self.first = fig, traj, None

    def add(self, spec, role, index):
        ax = self.fig.add_subplot(spec, sharex=self.first)
        self.first = self.first or ax
        ax.hsmc_role, ax.hsmc_index = role, index
        _style(ax)
        _event_lines(ax, self.traj)
        return ax


def _error_zoom(traj, zoom_after):
    """(per-joint y-limits of the error panels or None, the error unit's factor and prefix)."""
    zoom = None
    shown_e = np.asarray(traj.e)
    if zoom_after is not None and len(traj.t):
        shown_e = shown_e[traj.window_slice(zoom_after, np.inf)]
        zoom = 1.1 * np.maximum(np.abs(shown_e).max(axis=0, initial=0.0), 1e-12)
    e_factor, e_prefix = _error_scale(shown_e)
    return zoom, e_factor, e_prefix


def _joint_grids(panels, outer, lay, zoom, e_factor, e_prefix, zoom_after) -> list:
    """The position, error and torque grids; returns the last grid's bottom-row axes."""
    n, ncols = lay.n, lay.ncols
    bottom_axes = []
    for s_idx, (role, rows) in enumerate(lay.sections):
        if role == "bottom":
            continue
        sub = outer[s_idx].subgridspec(rows, ncols)
        grid = []
        for j in range(n):
            ax = panels.add(sub[j // ncols, j % ncols], role, j)
            unit = _joint_panel(ax, panels.traj, role, j, zoom, zoom_after, e_factor, e_prefix)
            if j % ncols == 0:
                ax.set_ylabel(unit, fontsize=8)
            grid.append(ax)
        _hide_inner_ticks(grid, n, ncols)
        if role == lay.sections[-1][0]:
            bottom_axes += [grid[j] for j in range(n) if j + ncols >= n]
    return bottom_axes


def _bottom_grid(panels, outer, lay) -> list:
    """The parameter panels and the candidate panel; returns their bottom-row axes."""
    traj, bcols, nbottom = panels.traj, lay.bcols, lay.nbottom
    sub = outer[len(lay.sections) - 1].subgridspec(lay.brows, bcols)
    cells = [sub[i // bcols, i % bcols] for i in range(nbottom)]
    bottom_panels = []
    for i, k in enumerate(lay.shown):
        ax = panels.add(cells[i], "parameter", k)
        # the first panel carries the note, wrapped to its width (it must not run over its neighbour)
        _parameter_panel(ax, traj, k, lay.note, lay.note if i == 0 else "", max(20, int(12 * lay.width / bcols)))
        bottom_panels.append(ax)
    if lay.hybrid:
        ax = panels.add(cells[len(lay.shown)], "candidate", 0)
        _candidate_panel(ax, traj)
        bottom_panels.append(ax)
    _hide_inner_ticks(bottom_panels, nbottom, bcols)
    return [bottom_panels[i] for i in range(nbottom) if i + bcols >= nbottom]


def _joint_panel(ax, traj, role, j, zoom, zoom_after, e_factor, e_prefix) -> str:
    """Joint j's panel of :func:`plot_run`'s ``role`` section ("position", "error" or
    "torque"); returns its y label."""
    name = _joint_label(traj, j)
    if role == "position":
        ax.plot(traj.t, traj.q[:, j], color="black", linewidth=0.9, label=f"$q_{{{j + 1}}}$")
        ax.plot(traj.t, traj.q_des[:, j], color="black", linestyle="--", linewidth=0.9, label=f"$q_{{d{j + 1}}}$")
        ax.set_title(f"$q_{{{j + 1}}}$ · {name}", fontsize=9)
        _no_offset(ax)
        return "position (rad)"
    if role == "error":
        ax.plot(traj.t, traj.e[:, j], color=ERROR_COLOR, linewidth=0.8, label=f"$e_{{{j + 1}}}$")
        _switch_lines(ax, traj)
        ax.axhline(0.0, color="0.6", linewidth=0.5, zorder=0.6)
        if zoom is not None:
            ax.set_ylim(-zoom[j], zoom[j])
        ax.set_title(f"$e_{{{j + 1}}}$ · {name}", fontsize=9)
        _scaled_ticks(ax, e_factor)
        return f"error ({e_prefix}rad)" + ("" if zoom is None else f", t ≥ {zoom_after:g} s")
    ax.plot(traj.t, traj.tau[:, j], color="black", linewidth=0.6, label=fr"$\tau_{{{j + 1}}}$")
    _no_offset(ax)
    ax.set_title(fr"$\tau_{{{j + 1}}}$ · {name}", fontsize=9)
    return "torque (N·m)"


def _parameter_panel(ax, traj, k, note, heading_note, wrap) -> None:
    """Parameter k's panel of :func:`plot_run`: theta_hat against theta; ``note`` (some
    parameters left out) shortens the y label to the unit, ``heading_note`` (that note, on
    the first panel only) goes above the title, wrapped at ``wrap`` characters."""
    label = _param_label(traj, k)
    ax.plot(traj.t, traj.theta_hat[:, k], color=ESTIMATE_COLOR, linewidth=1.0, label=fr"$\hat\theta$ {label}")
    ax.plot(traj.t, traj.theta[:, k], color="black", linestyle="--", linewidth=1.0, label=fr"$\theta$ {label}")
    _switch_lines(ax, traj)
    _no_offset(ax)
    unit = parameter_unit(traj.param_names[k] if traj.param_names is not None else None)
    # the name is the title; with many panels the y label is only the unit (long names
    # would run into the neighbouring panel), with few (payload_mass) name and unit
    if unit:
        ax.set_ylabel(unit if note else f"{label} ({unit})", fontsize=8)
    heading = textwrap.fill(heading_note, width=wrap) + "\n" + label if heading_note else label
    ax.set_title(heading, fontsize=9, loc="left" if heading_note else "center")


def _candidate_panel(ax, traj) -> None:
    """:func:`plot_run`'s candidate panel: the index in the loop, a marker at each reset."""
    ax.step(traj.t, traj.candidate, where="post", color=ESTIMATE_COLOR, linewidth=0.9, label="candidate")
    recs = traj.switches or []
    ax.plot([r.t for r in recs], [r.target for r in recs], linestyle="none", marker="o", markersize=3.5,
            markerfacecolor="white", markeredgecolor="tab:orange", markeredgewidth=1.0, label="resets")
    _switch_lines(ax, traj)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True, nbins=5))
    ax.set_ylabel("candidate i (0 = none)", fontsize=8)
    ax.set_title(f"candidate in the loop, {len(recs)} reset{'s' if len(recs) != 1 else ''}", fontsize=9)


def _run_legend(traj, positions, parameters, hybrid) -> list:
    """The handles of :func:`plot_run`'s one legend: line styles, never joints or parameters."""
    handles = [Line2D([], [], color=ERROR_COLOR, linewidth=1.0, label="tracking error $e_j$")]
    if positions:
        handles = _position_handles() + handles
    if parameters:
        handles += [Line2D([], [], color=ESTIMATE_COLOR, linewidth=1.0, label=r"estimate $\hat\theta$"),
                    Line2D([], [], color="black", linestyle="--", linewidth=1.0, label=r"true $\theta$")]
    if hybrid:
        handles.append(Line2D([], [], linestyle="none", marker="o", markersize=4, markerfacecolor="white",
                              markeredgecolor="tab:orange", label="reset to candidate"))
    if traj.switches:
        handles.append(_switch_handle())
    if traj.event_times:
        handles.append(_event_handle())
    return handles


def save_figure(fig: Figure, path, dpi: int = DPI, format: str | None = None) -> str:
    """Write ``fig`` to ``path`` atomically (temporary file in the same directory, then
    ``os.replace``); PNG unless ``format`` or the file's suffix says otherwise (pdf,
    svg, ...); ValueError for a suffix matplotlib cannot write (``o.txt``).  Touches no
    global matplotlib state; returns the path written."""
    path = os.fspath(path)
    if format is None:
        suffix = os.path.splitext(path)[1].lstrip(".").lower()
        if suffix and suffix not in fig.canvas.get_supported_filetypes():
            raise ValueError(f"{path}: matplotlib cannot write a .{suffix} image; give a .png, .svg or .pdf name")
        format = suffix or "png"
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format=format, dpi=dpi)
    return path
