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
* :func:`plot_run` - everything about one run (``hsmc run``): positions, errors,
  torques and, for a hybrid run, the candidate in the loop and the estimate.
* :func:`save_figure` - write a figure (PNG by default) atomically.
"""

from __future__ import annotations

import os
import string
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .._io import atomic_open
from ..sim.results import Trajectory

__all__ = ["plot_paper_figure", "plot_tracking", "plot_run", "save_figure"]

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


def plot_run(traj: Trajectory, title: str | None = None) -> Figure:
    """Everything about one run: one column per joint, rows q_j vs q_dj, e_j, tau_j.

    If the run has candidates (``traj.candidate`` not all 0) a last row holds, side by
    side, the candidate index in the loop (step plot, 0 = none) and theta_hat (solid)
    vs the true theta (dashed).  Axes are ``fig.axes`` in this order: positions of
    joints 1..n, errors, torques, then candidate and parameters; lines as in
    :func:`plot_tracking` ([q_j, q_dj]) and :func:`plot_paper_figure` ([e_j], [tau_j]);
    the parameter axis holds [theta_hat_1, theta_1, ..., theta_hat_p, theta_p].
    """
    if not isinstance(traj, Trajectory):
        raise TypeError("plot_run takes one Trajectory; use plot_paper_figure for a dict of runs")
    n = traj.n
    hybrid = bool(np.any(np.asarray(traj.candidate) != 0))
    nrows = 3 + (1 if hybrid else 0)
    ncols = max(n, 2) if hybrid else n
    fig = Figure(figsize=(COL_WIDTH * ncols, ROW_HEIGHT * nrows), layout="constrained")
    # 2 grid columns per joint so that the last row can split in halves for any n
    gs = fig.add_gridspec(nrows, 2 * ncols)
    width = 2 * ncols // n if n else 2

    first = None
    grid = []
    for r in range(3):
        row = []
        for j in range(n):
            ax = fig.add_subplot(gs[r, j * width:(j + 1) * width], sharex=first)
            first = first or ax
            row.append(ax)
        grid.append(row)
    for j in range(n):
        ax = grid[0][j]
        ax.plot(traj.t, traj.q[:, j], color="black", linewidth=0.9, label=f"$q_{j + 1}$")
        ax.plot(traj.t, traj.q_des[:, j], color="black", linestyle="--", linewidth=0.9,
                label=f"$q_{{d{j + 1}}}$")
        ax.set_ylabel(f"$q_{j + 1}$, $q_{{d{j + 1}}}$ (rad)")
        ax.set_title(f"joint {j + 1}", fontsize=10)
        ax = grid[1][j]
        ax.plot(traj.t, traj.e[:, j], color=ERROR_COLOR, linewidth=0.9, label=f"$e_{j + 1}$")
        _switch_lines(ax, traj)
        ax.axhline(0.0, color="0.6", linewidth=0.5, zorder=0.6)
        ax.set_ylabel(f"$e_{j + 1}$ (rad)")
        ax = grid[2][j]
        ax.plot(traj.t, traj.tau[:, j], color="black", linewidth=0.7, label=fr"$\tau_{j + 1}$")
        ax.set_ylabel(fr"$\tau_{j + 1}$ (N·m)")
    bottom = list(grid[2])
    handles = _position_handles()

    if hybrid:
        half = ncols
        ax_c = fig.add_subplot(gs[3, :half], sharex=first)
        ax_c.step(traj.t, traj.candidate, where="post", color="tab:blue", linewidth=0.9, label="candidate")
        _switch_lines(ax_c, traj)
        ax_c.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax_c.set_ylabel("candidate i")
        ax_t = fig.add_subplot(gs[3, half:], sharex=first)
        for k in range(traj.p):
            ax_t.plot(traj.t, traj.theta_hat[:, k], color=f"C{k}", linewidth=0.9,
                      label=fr"$\hat\theta_{k + 1}$")
            ax_t.plot(traj.t, traj.theta[:, k], color=f"C{k}", linestyle="--", linewidth=0.9,
                      label=fr"$\theta_{k + 1}$")
        ax_t.set_ylabel(r"$\hat\theta$, $\theta$")
        for ax in grid[2]:
            ax.tick_params(labelbottom=True)
        bottom = [ax_c, ax_t]
        handles += [h for k in range(traj.p) for h in (
            Line2D([], [], color=f"C{k}", linewidth=1.0, label=fr"estimate $\hat\theta_{k + 1}$"),
            Line2D([], [], color=f"C{k}", linestyle="--", linewidth=1.0, label=fr"true $\theta_{k + 1}$"))]

    for ax in fig.axes:
        _style(ax)
        if ax not in bottom:
            ax.tick_params(labelbottom=False)
    for ax in bottom:
        ax.set_xlabel("t (s)")
    _finish_time_axis(first, traj)
    if traj.switches:
        handles.append(_switch_handle())
    _figure_legend(fig, handles)
    heading = title if title is not None else ""
    if traj.diverged:
        heading = f"{heading} (diverged at t = {traj.t[-1]:.3g} s)".strip() if len(traj.t) else heading
    if heading:
        fig.suptitle(heading)
    return fig


def save_figure(fig: Figure, path, dpi: int = DPI, format: str | None = None) -> str:
    """Write ``fig`` to ``path`` atomically (temporary file in the same directory, then
    ``os.replace``); PNG unless ``format`` or the file's suffix says otherwise (pdf,
    svg, ...).  Touches no global matplotlib state; returns the path written."""
    path = os.fspath(path)
    if format is None:
        suffix = os.path.splitext(path)[1].lstrip(".").lower()
        format = suffix if suffix in fig.canvas.get_supported_filetypes() else "png"
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format=format, dpi=dpi)
    return path
