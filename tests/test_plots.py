"""hsmc.sim.plots: figures built from Trajectory data, returned (never shown), saved atomically."""

from __future__ import annotations

import os

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

import hsmc
from hsmc.control.controllers import SwitchRecord
from hsmc.sim.plots import plot_paper_figure, plot_run, plot_tracking, save_figure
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

def role_axes(fig, role: str) -> list:
    return [ax for ax in fig.axes if getattr(ax, "hsmc_role", None) == role]


def event_collections(ax) -> list[LineCollection]:
    return [c for c in ax.collections if isinstance(c, LineCollection) and c.get_label() == "_events"]


def reset_collections(ax) -> list[LineCollection]:
    return [c for c in ax.collections if isinstance(c, LineCollection) and c.get_label() == "_switches"]


def legend_sizes(fig) -> list[int]:
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return [len(leg.get_texts()) for leg in legends]


def png_pixels(fig) -> np.ndarray:
    import io

    from matplotlib.image import imread

    buf = io.BytesIO()
    save_figure(fig, buf) if False else fig.savefig(buf, format="png", dpi=60)
    buf.seek(0)
    return imread(buf, format="png")


def panel_title(ax) -> str:
    """The title, wherever it is placed (the first parameter panel's is left-aligned)."""
    return ax.get_title() or ax.get_title(loc="left")


def assert_time_panels_share_x(fig):
    first = fig.axes[0]
    assert all(first.get_shared_x_axes().joined(first, ax) for ax in fig.axes)


def assert_panels_do_not_overlap(fig):
    """No two panels' tight boxes (axes, ticks, labels, titles) overlap by more than a
    sliver: labels do not run into the neighbouring panels."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            a, b = boxes[i], boxes[j]
            w = min(a.x1, b.x1) - max(a.x0, b.x0)
            h = min(a.y1, b.y1) - max(a.y0, b.y0)
            assert w <= 2 or h <= 2, (panel_title(fig.axes[i]), panel_title(fig.axes[j]), w, h)


def test_run_adaptive_layout(adaptive):
    """Paper arm, adaptive: an error and a torque panel per joint, a panel per parameter
    (p = 2 <= 4), no candidate panel; the data are the trajectory's, unscaled."""
    fig = plot_run(adaptive, title="adaptive")
    assert isinstance(fig, Figure)
    errs, taus, pars = role_axes(fig, "error"), role_axes(fig, "torque"), role_axes(fig, "parameter")
    assert len(errs) == len(taus) == adaptive.n and len(pars) == adaptive.p
    assert not role_axes(fig, "candidate")
    assert fig.axes == errs + taus + pars  # documented order
    for j in range(adaptive.n):
        np.testing.assert_array_equal(errs[j].lines[0].get_xdata(), adaptive.t)
        np.testing.assert_array_equal(errs[j].lines[0].get_ydata(), adaptive.e[:, j])
        np.testing.assert_array_equal(taus[j].lines[0].get_ydata(), adaptive.tau[:, j])
        assert f"joint {j + 1}" in errs[j].get_title()
        assert errs[j].lines[0].get_color() in ("tab:red", "#d62728")
    for k, ax in enumerate(pars):
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), adaptive.theta_hat[:, k])
        np.testing.assert_array_equal(ax.lines[1].get_ydata(), adaptive.theta[:, k])
        assert ax.lines[1].get_linestyle() == "--"
        assert ax.get_title() == fr"$\theta_{{{k + 1}}}$"  # θ_k in mathtext, not an internal name
    assert "rad" in errs[0].get_ylabel() and "N·m" in taus[0].get_ylabel()
    assert all(ax.get_xlabel() == "t (s)" for ax in pars)
    assert fig.get_suptitle() == "adaptive"
    assert_time_panels_share_x(fig)


def test_run_hybrid_layout(hybrid):
    """Hybrid: a candidate panel (steps-post) with a marker at each reset (time, new index),
    and dotted reset lines on the error, parameter and candidate panels, not the torques."""
    assert np.any(hybrid.candidate != 0) and hybrid.switches
    fig = plot_run(hybrid)
    (ax_c,) = role_axes(fig, "candidate")
    assert fig.axes[-1] is ax_c
    np.testing.assert_array_equal(ax_c.lines[0].get_ydata(), hybrid.candidate)
    assert ax_c.lines[0].get_drawstyle() == "steps-post"
    np.testing.assert_allclose(ax_c.lines[1].get_xdata(), [r.t for r in hybrid.switches])
    np.testing.assert_array_equal(ax_c.lines[1].get_ydata(), [r.target for r in hybrid.switches])
    assert f"{len(hybrid.switches)} reset" in ax_c.get_title()
    for ax in role_axes(fig, "error") + role_axes(fig, "parameter") + [ax_c]:
        (coll,) = reset_collections(ax)
        xs = sorted(seg[0, 0] for seg in coll.get_segments())
        assert xs == pytest.approx(sorted(r.t for r in hybrid.switches))
    assert not any(reset_collections(ax) for ax in role_axes(fig, "torque"))
    assert_time_panels_share_x(fig)
    # no event times: no event markers
    assert not any(event_collections(ax) for ax in fig.axes)


def test_run_positions_and_zoom(adaptive):
    fig = plot_run(adaptive, positions=True, zoom_after=1.0)
    pos = role_axes(fig, "position")
    assert len(pos) == adaptive.n and fig.axes[:adaptive.n] == pos
    np.testing.assert_array_equal(pos[1].lines[1].get_ydata(), adaptive.q_des[:, 1])
    errs = role_axes(fig, "error")
    tail = np.abs(adaptive.e[adaptive.window_slice(1.0, np.inf)]).max(axis=0)
    for j, ax in enumerate(errs):
        assert ax.get_ylim()[1] == pytest.approx(1.1 * tail[j])
    assert "t ≥ 1 s" in errs[0].get_ylabel()


@pytest.mark.parametrize("n", [1, 3, 12])
def test_run_other_sizes(n):
    traj = synthetic(n=n, p=2, switches=4)
    fig = plot_run(traj)
    assert len(role_axes(fig, "error")) == len(role_axes(fig, "torque")) == n
    assert len(fig.axes) == 2 * n + 2 + 1
    np.testing.assert_array_equal(role_axes(fig, "error")[0].lines[0].get_ydata(), traj.e[:, 0])
    assert max(legend_sizes(fig)) <= 8


def test_run_rejects_a_dict(adaptive):
    with pytest.raises(TypeError):
        plot_run({"a": adaptive})


def test_run_title_fallbacks():
    """title argument, else traj.title, else one built from the run (no internal names)."""
    traj = synthetic(n=6, p=60)
    traj.param_names = [f"theta{k}" for k in range(60)]
    built = plot_run(traj).get_suptitle()
    assert "6-joint" in built and "60 uncertain parameters" in built and "theta" not in built
    traj.title = "UR5, all inertial parameters"
    assert plot_run(traj).get_suptitle() == "UR5, all inertial parameters"
    assert plot_run(traj, title="mine").get_suptitle() == "mine"
    traj.status = "diverged"
    assert "diverged at t =" in plot_run(traj).get_suptitle()


def test_parameter_units_and_selection():
    from hsmc.sim.plots import parameter_unit, shown_parameters

    assert parameter_unit("payload_mass") == "kg"
    assert parameter_unit("wrist_3_link_m") == "kg"
    assert parameter_unit("forearm_link_mcy") == "kg·m"
    assert parameter_unit("upper_arm_link_Izz") == parameter_unit("shoulder_link_Ixy") == "kg·m²"
    assert parameter_unit("theta3") == parameter_unit(None) == ""
    # many parameters: the one whose truth jumps first, then the estimates that move most
    traj = synthetic(n=2, p=20)
    traj.theta[:] = 1.0
    traj.theta[100:, 7] = 2.0
    traj.theta_hat[:] = 0.5
    for k, scale in ((3, 0.1), (11, 0.3), (15, 0.2)):
        traj.theta_hat[:, k] = 0.5 + scale * np.linspace(0, 1, traj.t.size)
    shown, note = shown_parameters(traj)
    assert shown == [7, 11, 15, 3] and "showing 4 of 20" in note
    assert shown_parameters(traj, limit=2)[0] == [7, 11]
    traj.theta_hat[:] = 0.5
    traj.theta[:] = 1.0
    assert shown_parameters(traj) == ([], "none of the 20 parameters changes")
    fig = plot_run(traj)
    assert not role_axes(fig, "parameter") and "none of the 20" in fig.get_suptitle()


# ----------------------------------------------------------------------------- URDF arms

def _arm_run(robot: str, duration: float, jumps, uncertain: str = "payload_mass", hybrid: bool = True):
    pytest.importorskip("pinocchio")
    pytest.importorskip("example_robot_data")
    from hsmc.models.serial_chain import SerialChain
    from hsmc.sim.compiled import simulate_fast
    from hsmc.study import Components

    arm = SerialChain.example(robot, uncertain=uncertain)
    n = arm.n
    kd = np.array([40, 40, 20, 20, 5, 5, 2.0])[-n:] if n == 7 else np.array([40, 40, 20, 5, 5, 2.0])
    q0 = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8]) if n == 7 else np.array([0.0, -1.0, 1.0, 0.0, 0.0, 0.0])
    ref = hsmc.Sinusoid((0.3,) * n, tuple(np.linspace(0.8, 1.5, n)), (0.0,) * n, tuple(q0))
    if uncertain == "all":
        theta = arm.nominal_theta()
        ctrl = hsmc.AdaptiveSMC(arm, lam=5.0, kd=kd, k=0.2 * kd, phi=0.2, gamma=1.0, theta_hat0=theta,
                                lower=theta - 1.0, upper=theta + 1.0, delta=0.25)
        events = tuple(hsmc.ParameterJump(t, tuple(th)) for t, th in jumps(theta))
    else:
        theta = np.array([0.0])
        base = hsmc.AdaptiveSMC(arm, lam=5.0, kd=kd, k=0.2 * kd, phi=0.2, gamma=5.0, lower=0.0, upper=5.0, delta=0.25)
        fam = hsmc.CandidateFamily.from_list(np.linspace(0, 5, 11)[:, None], n, k=base.k, phi=base.phi)
        ctrl = (hsmc.HybridSMC(base, fam, hsmc.Instantaneous(dwell=0.03, dead_zone=0.0), hsmc.OracleCriterion())
                if hybrid else base)
        events = tuple(hsmc.ParameterJump(t, (m,)) for t, m in jumps)
    comp = Components(arm, theta, q0, ref.sample(np.zeros(1))[1][0], ref, ctrl,
                      hsmc.Timing(duration, 1e-3, 1e-3), events, 1e3)
    traj = simulate_fast(comp)
    traj.param_names = list(arm.param_names)
    traj.joint_names = list(arm.joint_names)
    traj.event_times = [ev.time for ev in events]
    return arm, traj


@pytest.fixture(scope="module")
def ur5_run():
    arm, traj = _arm_run("ur5", 4.0, [(1.0, 3.0), (2.5, 1.0)])
    traj.title = "UR5, payload 0 → 3 → 1 kg, Algorithm 2 (oracle)"
    return arm, traj


@pytest.fixture(scope="module")
def panda_run():
    return _arm_run("panda", 3.0, [(1.0, 2.0)])


def _check_arm_figure(fig, arm, traj):
    n = arm.n
    errs, taus = role_axes(fig, "error"), role_axes(fig, "torque")
    assert len(errs) == len(taus) == n
    for j, (ax_e, ax_t) in enumerate(zip(errs, taus)):
        assert arm.joint_names[j] in ax_e.get_title() and arm.joint_names[j] in ax_t.get_title()
        np.testing.assert_array_equal(ax_e.lines[0].get_ydata(), traj.e[:, j])
    # a grid of at most 4 columns: no panel row holds more than 4 error panels
    rows = {}
    for ax in errs:
        rows.setdefault(round(ax.get_position().y0, 3), []).append(ax)
    assert max(len(r) for r in rows.values()) <= 4 and len(rows) >= 2
    (ax_p,) = role_axes(fig, "parameter")
    assert "payload_mass" in ax_p.get_ylabel() and "kg" in ax_p.get_ylabel()
    assert "payload_mass" in ax_p.get_title()
    assert max(legend_sizes(fig)) <= 8
    for ax in fig.axes:  # event markers on every time panel, at the event times
        (coll,) = event_collections(ax)
        assert sorted(seg[0, 0] for seg in coll.get_segments()) == pytest.approx(traj.event_times)
    assert_time_panels_share_x(fig)
    assert_panels_do_not_overlap(fig)
    px = png_pixels(fig)
    assert px.shape[0] > 200 and px.shape[1] > 300
    assert px[..., :3].std() > 0.05  # not blank


def test_ur5_figure(ur5_run, tmp_path):
    arm, traj = ur5_run
    assert arm.n == 6 and traj.switches
    fig = plot_run(traj)
    _check_arm_figure(fig, arm, traj)
    assert fig.get_suptitle() == traj.title
    (ax_c,) = role_axes(fig, "candidate")
    np.testing.assert_array_equal(ax_c.lines[0].get_ydata(), traj.candidate)
    save_figure(fig, tmp_path / "ur5.png")
    assert (tmp_path / "ur5.png").read_bytes().startswith(PNG_SIGNATURE)


def test_panda_figure(panda_run):
    arm, traj = panda_run
    assert arm.n == 7
    fig = plot_run(traj)
    _check_arm_figure(fig, arm, traj)
    assert fig.get_suptitle().startswith("7-joint arm") and "payload_mass" in fig.get_suptitle()


def test_trajectory_plot_is_plot_run(ur5_run):
    _, traj = ur5_run
    fig = traj.plot()
    assert isinstance(fig, Figure)
    assert len(fig.axes) == len(plot_run(traj).axes)
    assert traj.plot(title="given").get_suptitle() == "given"


def test_sixty_parameters_show_at_most_six():
    """UR5 with all 60 inertial parameters uncertain, a short adaptive run in which one
    truth jumps: at most 6 parameter panels of one estimate and one truth each, the jumping
    parameter first, the panel title says only some are shown; no legend lists them."""
    def jumps(theta):
        th = theta.copy()
        th[50] += 0.5  # wrist_3_link mass
        return [(0.25, th)]

    arm, traj = _arm_run("ur5", 0.5, jumps, uncertain="all")
    assert traj.p == 60
    fig = plot_run(traj)
    pars = role_axes(fig, "parameter")
    assert 1 <= len(pars) <= 6
    assert sum(len(ax.lines) for ax in pars) == 2 * len(pars)
    assert pars[0].hsmc_index == 50 and arm.param_names[50] in panel_title(pars[0])
    assert "showing 6 of 60 parameters" in panel_title(pars[0])
    assert [panel_title(ax) for ax in pars[1:]] == [arm.param_names[ax.hsmc_index] for ax in pars[1:]]
    assert pars[0].get_ylabel() == "kg"
    assert max(legend_sizes(fig)) <= 8
    assert "theta" not in fig.get_suptitle() and "60 uncertain parameters" in fig.get_suptitle()
    assert_panels_do_not_overlap(fig)
    assert png_pixels(fig)[..., :3].std() > 0.05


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


def test_save_figure_format_from_the_suffix(tmp_path, adaptive):
    """PNG without a suffix, else the suffix's format; a suffix matplotlib cannot write (o.txt)
    is a ValueError and writes nothing (it used to write PNG bytes into figure.out)."""
    out = tmp_path / "figure.out"
    with pytest.raises(ValueError, match="cannot write a .out image"):
        save_figure(plot_tracking({"a": adaptive}), out)
    assert not out.exists()
    bare = tmp_path / "figure"
    save_figure(plot_tracking({"a": adaptive}), bare)
    assert bare.read_bytes().startswith(PNG_SIGNATURE)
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

