"""hsmc.study.plots: figures built from Trajectory data, returned (never shown), saved atomically."""

from __future__ import annotations

import os

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

import hsmc
from hsmc.control.controllers import SwitchRecord
from hsmc.study.plots import plot_paper_figure, plot_run, plot_tracking, save_figure
from hsmc.sim.results import Trajectory

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def adaptive() -> Trajectory:
    return hsmc.Scenario.from_dict({"controller": {"kind": "adaptive_smc"}, "simulation": {"duration": 2.0}}).run()


@pytest.fixture(scope="module")
def hybrid() -> Trajectory:
    return hsmc.Scenario.from_dict({"controller": {"kind": "hybrid"}, "simulation": {"duration": 2.0}}).run()


def synthetic(n: int = 3, p: int = 2, samples: int = 200, switches: int = 0, status: str = "ok") -> Trajectory:
    """A made-up trajectory of any size (the simulator only has the 2-link robot)."""
    rng = np.random.default_rng(n * 100 + p)
    t = np.arange(samples) * 0.01
    mat = lambda k: rng.standard_normal((samples, k))  # noqa: E731
    q, q_des = mat(n), mat(n)
    cand = np.zeros(samples, dtype=np.int64)
    if switches:
        cand[samples // 2:] = 3
    recs = [SwitchRecord(float(x), 0, 3, 0.0, 0.0, np.nan, np.nan)
            for x in np.linspace(t[1], t[-2], switches)]
    return Trajectory(t=t, q=q, dq=mat(n), q_des=q_des, dq_des=mat(n), ddq_des=mat(n), e=q - q_des,
                      s=mat(n), tau=mat(n), theta_hat=mat(p), theta=mat(p), candidate=cand, V=rng.random(samples),
                      switches=recs, status=status, period=0.01)


def switch_collections(ax) -> list[LineCollection]:
    return [c for c in ax.collections if isinstance(c, LineCollection)]


# ----------------------------------------------------------------------------- paper figure

def test_paper_figure_layout_and_data(adaptive, hybrid):
    fig = plot_paper_figure({"Theorem 1": adaptive, "Theorem 2": hybrid}, title="Fig. 1")
    assert isinstance(fig, Figure)
    axes = np.array(fig.axes).reshape(4, 2)  # rows a..d, one column per run
    for c, traj in enumerate((adaptive, hybrid)):
        for j in range(2):
            np.testing.assert_array_equal(axes[j, c].lines[0].get_xdata(), traj.t)
            np.testing.assert_array_equal(axes[j, c].lines[0].get_ydata(), traj.e[:, j])
            np.testing.assert_array_equal(axes[2 + j, c].lines[0].get_ydata(), traj.tau[:, j])
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_ydata(), adaptive.e[:, 0])
    assert [axes[0, c].get_title() for c in range(2)] == ["Theorem 1", "Theorem 2"]
    assert fig.get_suptitle() == "Fig. 1"
    # row letters in the corner, units on the axes, time on the bottom row
    for r, letter in enumerate("abcd"):
        for c in range(2):
            assert letter in [t.get_text() for t in axes[r, c].texts]
    assert "rad" in axes[0, 0].get_ylabel() and "rad" in axes[1, 0].get_ylabel()
    assert "N·m" in axes[2, 0].get_ylabel() and "N·m" in axes[3, 0].get_ylabel()
    assert axes[3, 0].get_xlabel() == "t (s)" and axes[3, 1].get_xlabel() == "t (s)"
    # columns share their time axis
    assert axes[0, 0].get_shared_x_axes().joined(axes[0, 0], axes[3, 0])
    # errors in red, as in the paper
    assert axes[0, 0].lines[0].get_color() in ("tab:red", "#d62728")


def test_paper_figure_switch_lines(adaptive, hybrid):
    assert hybrid.switches, "the hybrid fixture should reset its estimate at least once"
    fig = plot_paper_figure({"asmc": adaptive, "hybrid": hybrid})
    axes = np.array(fig.axes).reshape(4, 2)
    assert not switch_collections(axes[0, 0])  # no switches in the adaptive run
    for j in range(2):
        (coll,) = switch_collections(axes[j, 1])
        xs = sorted(seg[0, 0] for seg in coll.get_segments())
        assert xs == pytest.approx(sorted(r.t for r in hybrid.switches))
        assert coll.get_linestyle()[0][1] is not None  # dotted, not solid
    for r in (2, 3):  # torque rows carry no switch lines
        assert not switch_collections(axes[r, 1])


def test_paper_figure_many_switches_are_thinner():
    few = plot_paper_figure({"few": synthetic(n=2, switches=5)})
    many = plot_paper_figure({"many": synthetic(n=2, switches=150)})
    (cf,) = switch_collections(few.axes[0])
    (cm,) = switch_collections(many.axes[0])
    assert len(cm.get_segments()) == 150
    assert cm.get_linewidth()[0] < cf.get_linewidth()[0]


def test_paper_figure_general_n_and_single_run():
    traj = synthetic(n=3)
    fig = plot_paper_figure({"only": traj})
    assert len(fig.axes) == 6  # 3 error rows + 3 torque rows, one column
    np.testing.assert_array_equal(fig.axes[2].lines[0].get_ydata(), traj.e[:, 2])
    np.testing.assert_array_equal(fig.axes[3].lines[0].get_ydata(), traj.tau[:, 0])
    assert [fig.axes[r].texts[0].get_text() for r in range(6)] == list("abcdef")


def test_paper_figure_rejects_bad_input(adaptive):
    with pytest.raises(ValueError):
        plot_paper_figure({})
    with pytest.raises(ValueError):
        plot_paper_figure({"2 joints": adaptive, "3 joints": synthetic(n=3)})
    with pytest.raises(TypeError):
        plot_paper_figure(adaptive)


def test_diverged_run_is_labelled():
    fig = plot_paper_figure({"smc": synthetic(n=2, status="diverged")})
    assert "diverged" in fig.axes[0].get_title()


# ----------------------------------------------------------------------------- tracking

def test_tracking_layout_and_data(adaptive, hybrid):
    fig = plot_tracking({"Theorem 2": hybrid, "ASMC": adaptive}, title="Fig. 3")
    assert isinstance(fig, Figure)
    axes = np.array(fig.axes).reshape(3, 2)  # q1, q2, torques
    for c, traj in enumerate((hybrid, adaptive)):
        for j in range(2):
            actual, desired = axes[j, c].lines[:2]
            np.testing.assert_array_equal(actual.get_ydata(), traj.q[:, j])
            np.testing.assert_array_equal(desired.get_ydata(), traj.q_des[:, j])
            assert actual.get_linestyle() == "-" and desired.get_linestyle() == "--"
            assert actual.get_color() == desired.get_color() == "black"
        for j in range(2):
            np.testing.assert_array_equal(axes[2, c].lines[j].get_ydata(), traj.tau[:, j])
        assert axes[2, c].get_xlabel() == "t (s)"
    assert "N·m" in axes[2, 0].get_ylabel()
    assert fig.legends, "solid/dashed are explained in a figure legend"


# ----------------------------------------------------------------------------- single run

def test_run_adaptive_has_no_candidate_row(adaptive):
    fig = plot_run(adaptive, title="adaptive")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 6  # q, e, tau rows x 2 joints
    ax_q1, ax_q2, ax_e1, ax_e2, ax_t1, ax_t2 = fig.axes
    np.testing.assert_array_equal(ax_q1.lines[0].get_ydata(), adaptive.q[:, 0])
    np.testing.assert_array_equal(ax_q2.lines[1].get_ydata(), adaptive.q_des[:, 1])
    np.testing.assert_array_equal(ax_e1.lines[0].get_ydata(), adaptive.e[:, 0])
    np.testing.assert_array_equal(ax_e2.lines[0].get_ydata(), adaptive.e[:, 1])
    np.testing.assert_array_equal(ax_t2.lines[0].get_ydata(), adaptive.tau[:, 1])
    assert ax_t1.get_xlabel() == "t (s)"
    assert fig.get_suptitle() == "adaptive"


def test_run_hybrid_has_candidate_and_parameter_row(hybrid):
    assert np.any(hybrid.candidate != 0)
    fig = plot_run(hybrid)
    assert len(fig.axes) == 8
    ax_e1 = fig.axes[2]
    np.testing.assert_array_equal(ax_e1.lines[0].get_ydata(), hybrid.e[:, 0])
    assert switch_collections(ax_e1)
    ax_c, ax_th = fig.axes[6:]
    np.testing.assert_array_equal(ax_c.lines[0].get_ydata(), hybrid.candidate)
    assert ax_c.lines[0].get_drawstyle() == "steps-post"
    for k in range(hybrid.p):
        np.testing.assert_array_equal(ax_th.lines[2 * k].get_ydata(), hybrid.theta_hat[:, k])
        np.testing.assert_array_equal(ax_th.lines[2 * k + 1].get_ydata(), hybrid.theta[:, k])
    assert ax_c.get_xlabel() == ax_th.get_xlabel() == "t (s)"
    # every axis shares the time axis
    shared = fig.axes[0].get_shared_x_axes()
    assert all(shared.joined(fig.axes[0], ax) for ax in fig.axes)


@pytest.mark.parametrize("n", [1, 3])
def test_run_other_sizes(n):
    traj = synthetic(n=n, p=2, switches=4)
    fig = plot_run(traj)
    assert len(fig.axes) == 3 * n + 2
    np.testing.assert_array_equal(fig.axes[n].lines[0].get_ydata(), traj.e[:, 0])


def test_run_rejects_a_dict(adaptive):
    with pytest.raises(TypeError):
        plot_run({"a": adaptive})


# ----------------------------------------------------------------------------- saving

def test_save_figure_writes_png(tmp_path, adaptive, hybrid):
    out = tmp_path / "fig.png"
    fig = plot_paper_figure({"a": adaptive, "b": hybrid})
    assert save_figure(fig, out) == str(out)
    data = out.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 1000
    assert os.listdir(tmp_path) == ["fig.png"]  # no temporary file left behind
    # overwriting in place works too
    save_figure(plot_run(hybrid), out)
    assert out.read_bytes().startswith(PNG_SIGNATURE)


def test_save_figure_png_whatever_the_suffix(tmp_path, adaptive):
    out = tmp_path / "figure.out"
    save_figure(plot_tracking({"a": adaptive}), out)
    assert out.read_bytes().startswith(PNG_SIGNATURE)
    pdf = tmp_path / "figure.pdf"
    save_figure(plot_tracking({"a": adaptive}), pdf)
    assert pdf.read_bytes().startswith(b"%PDF")


def test_save_figure_failure_leaves_nothing(tmp_path, adaptive):
    with pytest.raises(Exception):
        save_figure(plot_run(adaptive), tmp_path / "x.png", format="no-such-format")
    assert os.listdir(tmp_path) == []


def test_no_pyplot_state(adaptive):
    import sys

    pyplot_loaded = "matplotlib.pyplot" in sys.modules
    before = sys.modules["matplotlib.pyplot"].get_fignums() if pyplot_loaded else []
    plot_paper_figure({"a": adaptive})
    plot_tracking({"a": adaptive})
    plot_run(adaptive)
    if pyplot_loaded:  # figures are not registered with pyplot's figure manager
        assert sys.modules["matplotlib.pyplot"].get_fignums() == before
    else:  # and plotting does not even import pyplot
        assert "matplotlib.pyplot" not in sys.modules

