"""Reference trajectories: q_d, q̇_d, q̈_d are the exact, mutually consistent signals.

* PrefilteredSquareWave: the paper's square wave (period 8 s, +-1 rad) through the
  critically damped filter q̈d = wn^2 (r - qd) - 2 wn q̇d (Section II.A) equals the
  analytic step response y1(t) = 1 - (1 + wn t) e^{-wn t} on the first half-period and
  the superposition of steps (+1 at 0, -2 at 4, +2 at 8, ...) afterwards.
* Sinusoid: analytic derivatives.
* SampledTrajectory: a not-a-knot cubic spline reproduces a cubic exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import hsmc

WN = 2.0
DT = 1e-3


def step_response(t, wn=WN):
    """Unit step response of wn^2 / (s + wn)^2 from rest, and its two derivatives (0 for t < 0)."""
    t = np.asarray(t, float)
    tp = np.maximum(t, 0.0)
    ex = np.exp(-wn * tp)
    on = t >= 0
    y = np.where(on, 1.0 - (1.0 + wn * tp) * ex, 0.0)
    dy = np.where(on, wn * wn * tp * ex, 0.0)
    ddy = np.where(on, wn * wn * (1.0 - wn * tp) * ex, 0.0)
    return y, dy, ddy


def superposed(t, period=8.0, amplitude=1.0, wn=WN):
    """Response to the square wave as steps: +A at 0, then -2A, +2A, ... every half period."""
    half = period / 2
    y = np.zeros_like(t)
    dy = np.zeros_like(t)
    ddy = np.zeros_like(t)
    n_edges = int(np.ceil(t[-1] / half)) + 1
    for i in range(n_edges):
        c = amplitude if i == 0 else 2 * amplitude * (-1) ** i
        a, b, cc = step_response(t - i * half, wn)
        y += c * a
        dy += c * b
        ddy += c * cc
    return y, dy, ddy


def square_ref(t, period=8.0, amplitude=1.0):
    """r(t) = +A on [0, T/2), -A on [T/2, T), ... computed with integers (exact on the grid)."""
    k = np.rint(t / DT).astype(np.int64)
    half_steps = int(round(period / 2 / DT))
    return np.where((k // half_steps) % 2 == 0, amplitude, -amplitude)


@pytest.fixture(scope="module")
def square():
    ref = hsmc.PrefilteredSquareWave(n=2, amplitude=1.0, period=8.0, wn=WN, initial=0.0)
    t = np.arange(24000) * DT  # [0, 24): three periods
    qd, dqd, ddqd = ref.sample(t)
    return t, qd, dqd, ddqd


def test_square_wave_first_half_period_is_step_response(square):
    """On [0, 4): qd = 1 - (1 + wn t) e^{-wn t}, q̇d = wn^2 t e^{-wn t},
    q̈d = wn^2 (1 - wn t) e^{-wn t}, for both joints, to ~1e-12."""
    t, qd, dqd, ddqd = square
    m = t < 4.0
    y, dy, ddy = step_response(t[m])
    for j in range(2):
        np.testing.assert_allclose(qd[m, j], y, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dqd[m, j], dy, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ddqd[m, j], ddy, rtol=0, atol=1e-12)
    assert qd[0, 0] == 0.0 and dqd[0, 0] == 0.0 and ddqd[0, 0] == pytest.approx(WN ** 2)


def test_square_wave_second_half_period_is_superposition(square):
    """On [4, 8): the response to +1 at t = 0 plus -2 at t = 4 (linearity), to ~1e-12."""
    t, qd, dqd, ddqd = square
    m = (t >= 4.0) & (t < 8.0)
    y1, dy1, ddy1 = step_response(t[m])
    y2, dy2, ddy2 = step_response(t[m] - 4.0)
    np.testing.assert_allclose(qd[m, 0], y1 - 2 * y2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd[m, 0], dy1 - 2 * dy2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddqd[m, 0], ddy1 - 2 * ddy2, rtol=0, atol=1e-12)
    # the edge: q̈d jumps by -2 wn^2 at t = 4, qd and q̇d are continuous
    k = int(round(4.0 / DT))
    assert ddqd[k, 0] - ddqd[k - 1, 0] == pytest.approx(-2 * WN ** 2, abs=0.05)


def test_square_wave_three_periods_superposition(square):
    """Over [0, 24) (six edges) the exact discretisation does not drift: it equals the
    superposition of all steps to ~1e-11."""
    t, qd, dqd, ddqd = square
    y, dy, ddy = superposed(t)
    np.testing.assert_allclose(qd[:, 1], y, rtol=0, atol=1e-11)
    np.testing.assert_allclose(dqd[:, 1], dy, rtol=0, atol=1e-11)
    np.testing.assert_allclose(ddqd[:, 1], ddy, rtol=0, atol=1e-11)


def test_square_wave_satisfies_prefilter_ode(square):
    """q̈d = wn^2 (r - qd) - 2 wn q̇d at every sample, r the square wave."""
    t, qd, dqd, ddqd = square
    r = square_ref(t)[:, None]
    np.testing.assert_allclose(ddqd, WN ** 2 * (r - qd) - 2 * WN * dqd, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(hsmc.PrefilteredSquareWave().square(t), r[:, 0])


def _fd_errors(dt):
    """Max errors of central differences of qd (vs q̇d) and of q̇d (vs q̈d), off the edges,
    and the velocity error at the edge samples."""
    ref = hsmc.PrefilteredSquareWave(n=1, wn=WN)
    t = np.arange(int(round(24.0 / dt))) * dt
    qd, dqd, ddqd = (x[:, 0] for x in ref.sample(t))
    # q̈d jumps at the edges (t = 4, 8, ...): leave out the samples whose stencil straddles one
    k = np.arange(1, t.size - 1)
    edge = k % int(round(4.0 / dt)) == 0
    dv = (qd[2:] - qd[:-2]) / (2 * dt) - dqd[1:-1]
    da = (dqd[2:] - dqd[:-2]) / (2 * dt) - ddqd[1:-1]
    return np.abs(dv[~edge]).max(), np.abs(da[~edge]).max(), np.abs(dv[edge])


def test_square_wave_derivatives_consistent_with_samples():
    """Central differences of the samples agree with q̇d and q̈d to O(dt^2) away from the
    edges: the errors are h^2/6 times the sup of d^3 qd and d^4 qd, which are reached just
    after an edge of height 2: |d^3 qd| <= 4 wn^3 = 32, |d^4 qd| <= 6 wn^4 = 96 (5% slack
    for the not quite settled state at the edge); they quarter when dt halves.  At an edge,
    where q̈d jumps by 2 wn^2 = 8, the central difference of qd is off by exactly
    dt * 8 / 4 (first order), as it must be."""
    ev1, ea1, edge1 = _fd_errors(1e-3)
    ev2, ea2, _ = _fd_errors(5e-4)
    h2 = 1e-3 ** 2
    assert ev1 < 1.05 * 4 * WN ** 3 / 6 * h2
    assert ea1 < 1.05 * 6 * WN ** 4 / 6 * h2
    assert 3.5 < ev1 / ev2 < 4.5
    assert 3.5 < ea1 / ea2 < 4.5
    np.testing.assert_allclose(edge1, 1e-3 * 2 * WN ** 2 / 4, rtol=1e-2)


def test_square_wave_initial_and_amplitude():
    """``initial`` is the filter's resting output; the response scales with the amplitude."""
    t = np.arange(4000) * DT
    qd, dqd, _ = hsmc.PrefilteredSquareWave(n=1, amplitude=0.5, initial=0.3).sample(t)
    y, dy, _ = step_response(t)
    # from rest at 0.3 towards 0.5: qd = 0.3 + (0.5 - 0.3) y1
    np.testing.assert_allclose(qd[:, 0], 0.3 + 0.2 * y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd[:, 0], 0.2 * dy, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------------


@settings(deadline=None, max_examples=100)
@given(amp=st.floats(-3, 3), omega=st.floats(0.1, 10), phase=st.floats(-np.pi, np.pi), offset=st.floats(-2, 2))
def test_sinusoid_analytic_derivatives(amp, omega, phase, offset):
    """Sinusoid: qd = offset + A sin(w t + phi), q̇d = A w cos(.), q̈d = -A w^2 sin(.), per
    joint (joint 2 has other constants), and q̇d matches central differences of qd."""
    ref = hsmc.Sinusoid(amplitude=(amp, 1.0), omega=(omega, 2.0), phase=(phase, 0.5), offset=(offset, -1.0))
    assert ref.n == 2
    t = np.linspace(0.0, 10.0, 1001)
    qd, dqd, ddqd = ref.sample(t)
    assert qd.shape == dqd.shape == ddqd.shape == (t.size, 2)
    arg = omega * t + phase
    np.testing.assert_allclose(qd[:, 0], offset + amp * np.sin(arg), rtol=0, atol=1e-12)
    np.testing.assert_allclose(dqd[:, 0], amp * omega * np.cos(arg), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ddqd[:, 0], -amp * omega ** 2 * np.sin(arg), rtol=0, atol=1e-11)
    np.testing.assert_allclose(qd[:, 1], -1.0 + np.sin(2 * t + 0.5), rtol=0, atol=1e-12)
    h = 1e-5
    qp, _, _ = ref.sample(t + h)
    qm, _, _ = ref.sample(t - h)
    np.testing.assert_allclose((qp - qm) / (2 * h), dqd, rtol=0, atol=1e-6 * (1 + abs(amp) * omega ** 3))


def test_sinusoid_constant_reference():
    """Amplitude 0 gives a constant reference with zero derivatives (used by the
    computed-torque regulation test)."""
    qd, dqd, ddqd = hsmc.Sinusoid(amplitude=(0, 0), offset=(0.5, -0.3)).sample(np.arange(10) * 0.1)
    np.testing.assert_array_equal(qd, np.tile([0.5, -0.3], (10, 1)))
    assert not dqd.any() and not ddqd.any()


# ----------------------------------------------------------------------------------------


def test_sampled_trajectory_reproduces_cubic():
    """A not-a-knot cubic spline through samples of a cubic is that cubic: q, q̇, q̈ exact
    (to rounding) between and at irregular sample times, for each of two joints."""
    rng = np.random.default_rng(3)
    times = np.sort(np.r_[0.0, rng.uniform(0.0, 5.0, 10), 5.0])
    coef = np.array([[0.3, -1.0], [1.2, 0.4], [-0.7, 0.25], [0.11, -0.05]])  # c0..c3 per joint

    def cubic(t):
        t = t[:, None]
        q = coef[0] + coef[1] * t + coef[2] * t ** 2 + coef[3] * t ** 3
        dq = coef[1] + 2 * coef[2] * t + 3 * coef[3] * t ** 2
        ddq = 2 * coef[2] + 6 * coef[3] * t
        return q, dq, ddq

    ref = hsmc.SampledTrajectory(times, cubic(times)[0])
    assert ref.n == 2
    tt = np.linspace(0.0, 5.0, 777)
    got, want = ref.sample(tt), cubic(tt)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-10)


def test_sampled_trajectory_one_joint_from_1d():
    """A 1-D q is one joint."""
    t = np.arange(6.0)
    ref = hsmc.SampledTrajectory(t, 2.0 * t)
    assert ref.n == 1
    qd, dqd, ddqd = ref.sample(np.array([0.5, 2.5]))
    np.testing.assert_allclose(qd[:, 0], [1.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(dqd[:, 0], [2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(ddqd[:, 0], [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("times", [[0.0, 1.0, 1.0, 2.0, 3.0],  # repeated time
                                   [0.0, 1.0, 3.0, 2.0, 4.0],  # decreasing step
                                   [4.0, 3.0, 2.0, 1.0, 0.0]])  # reversed
def test_sampled_trajectory_rejects_non_increasing_times(times):
    """Times must be strictly increasing."""
    with pytest.raises(ValueError, match="strictly increasing"):
        hsmc.SampledTrajectory(np.array(times), np.zeros((5, 2)))


def test_sampled_trajectory_rejects_bad_shapes():
    """Fewer than 4 samples, or a row count different from the number of times, is an error."""
    with pytest.raises(ValueError):
        hsmc.SampledTrajectory(np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(ValueError):
        hsmc.SampledTrajectory(np.arange(5.0), np.zeros((4, 2)))


# ---------------------------------------------------------------------------------------- per-joint square wave

from hsmc.sim.references import PointToPoint, PrefilteredSquareWave  # noqa: E402

PER_JOINT = dict(amplitude=(1.0, 0.5, -0.3), period=(8.0, 4.0, 6.0), wn=(2.0, 5.0, 1.0), initial=(0.0, 0.2, -0.1))


def test_square_wave_per_joint_is_independent_scalar_ones():
    """Per-joint amplitude / period / wn / initial: column j is bit for bit the scalar
    reference with joint j's values (its own filter coefficients), and q̈d satisfies joint
    j's prefilter ODE with joint j's square wave."""
    ref = PrefilteredSquareWave(**PER_JOINT)
    assert ref.n == 3 and not ref.uniform
    t = np.arange(16000) * DT
    got = ref.sample(t)
    r = ref.square(t)
    assert r.shape == (t.size, 3)
    for j in range(3):
        one = PrefilteredSquareWave(n=1, **{k: v[j] for k, v in PER_JOINT.items()})
        for g, w in zip(got, one.sample(t)):
            np.testing.assert_array_equal(g[:, j], w[:, 0])
        np.testing.assert_array_equal(r[:, j], one.square(t))
        wn = PER_JOINT["wn"][j]
        np.testing.assert_allclose(got[2][:, j], wn ** 2 * (r[:, j] - got[0][:, j]) - 2 * wn * got[1][:, j],
                                   rtol=0, atol=1e-12)
    # joint 2 (wn = 5, period 4, from 0.2 to 0.5) is the step response with its own wn on [0, 2)
    m = t < 2.0
    y, dy, _ = step_response(t[m], wn=5.0)
    np.testing.assert_allclose(got[0][m, 1], 0.2 + 0.3 * y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1][m, 1], 0.3 * dy, rtol=0, atol=1e-12)


def test_square_wave_mixed_scalars_and_lists():
    """Scalars broadcast over the joints; lists become tuples; n comes from the lengths."""
    ref = PrefilteredSquareWave(amplitude=[1.0, 2.0], wn=3.0)
    assert ref.n == 2 and ref.amplitude == (1.0, 2.0) and ref.wn == 3.0
    np.testing.assert_array_equal(ref.joint_values("wn"), [3.0, 3.0])
    hash(ref)  # stays hashable (frozen, tuples)
    t = np.arange(3000) * DT
    qd = ref.sample(t)[0]
    np.testing.assert_allclose(qd[:, 1], 2.0 * qd[:, 0], rtol=0, atol=1e-12)
    # explicit n broadcasts scalars; all-scalar default is the paper's 2 joints
    assert PrefilteredSquareWave(n=6, wn=(1.0,) * 6).n == 6
    assert PrefilteredSquareWave().n == 2
    assert PrefilteredSquareWave().sample(t)[0].shape == (t.size, 2)


@pytest.mark.parametrize("kw, match", [
    (dict(n=3, amplitude=(1.0, 2.0)), r"amplitude has 2 values but the reference has 3 joints"),
    (dict(amplitude=(1.0, 2.0), period=(8.0, 8.0, 8.0)), r"period has 3 values .* 2 joints"),
    (dict(wn=(2.0, -1.0)), r"wn must be > 0"),
    (dict(period=0.0), r"period must be > 0"),
    (dict(initial=(0.0, np.nan)), r"initial must be finite"),
    (dict(amplitude=np.inf), r"amplitude must be finite"),
    (dict(amplitude=[[1.0, 2.0]]), r"amplitude must be a number or one number per joint"),
    (dict(amplitude=()), r"amplitude must be a number or one number per joint"),
    (dict(n=0), r"n must be a positive integer"),
])
def test_square_wave_validation_names_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        PrefilteredSquareWave(**kw)


# ---------------------------------------------------------------------------------------- point to point

P2P_POINTS = np.array([[0.0, -1.0, 1.0], [0.8, -0.5, 1.0], [0.2, -1.2, 1.6], [0.2, 0.0, 0.9]])
P2P_TIMES = (0.0, 1.5, 2.7, 4.0)


def minjerk(t, q0, q1, T):
    """The textbook quintic: q0 + (q1 - q0)(10 u^3 - 15 u^4 + 6 u^5), u = t / T, and derivatives."""
    u = np.asarray(t)[:, None] / T
    d = np.asarray(q1) - np.asarray(q0)
    return (q0 + d * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5), d * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T,
            d * (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2)


@pytest.fixture(scope="module")
def p2p():
    return PointToPoint(P2P_POINTS, P2P_TIMES)


def test_p2p_exact_at_via_points_and_at_rest(p2p):
    """At each via time q_d is the via-point exactly and q̇_d = q̈_d = 0; before 0 and after
    the last time the end points are held at rest."""
    assert p2p.n == 3 and p2p.duration == 4.0
    np.testing.assert_array_equal(p2p.durations, np.diff(P2P_TIMES))
    qd, dqd, ddqd = p2p.sample(np.array(P2P_TIMES))
    np.testing.assert_array_equal(qd, P2P_POINTS)
    assert not dqd.any() and not ddqd.any()
    qd, dqd, ddqd = p2p.sample(np.array([-1.0, -1e-9, 4.0 + 1e-9, 10.0, 1e6]))
    np.testing.assert_array_equal(qd, P2P_POINTS[[0, 0, -1, -1, -1]])
    assert not dqd.any() and not ddqd.any()
    assert not np.signbit(dqd).any()  # no -0.0 at rest


def test_p2p_is_the_minimum_jerk_quintic(p2p):
    """Inside segment i the samples equal the textbook quintic from p_{i-1} to p_i."""
    for i in range(1, 4):
        t0, t1 = P2P_TIMES[i - 1], P2P_TIMES[i]
        t = np.linspace(t0, t1, 301)[1:-1]
        for g, w in zip(p2p.sample(t), minjerk(t - t0, P2P_POINTS[i - 1], P2P_POINTS[i], t1 - t0)):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)


def test_p2p_continuity_at_via_points(p2p):
    """q_d, q̇_d and q̈_d are continuous across each via time (C^2): the one-sided values an
    epsilon either side agree to O(eps) (q̈: O(jerk eps)), and both tend to (p_i, 0, 0)."""
    eps = 1e-7
    for i, tv in enumerate(P2P_TIMES):
        left = p2p.sample(np.array([tv - eps]))
        right = p2p.sample(np.array([tv + eps]))
        for k, (a, b) in enumerate(zip(left, right)):
            np.testing.assert_allclose(a, b, rtol=0, atol=[1e-12, 1e-10, 1e-4][k])
        np.testing.assert_allclose(left[0][0], P2P_POINTS[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(left[2][0], 0.0, atol=1e-4)


def test_p2p_derivatives_match_finite_differences(p2p):
    """Central differences (step h) of q_d and q̇_d agree with q̇_d and q̈_d: to h^2/6 sup|d^3 q|
    and h^2/6 sup|d^4 q| inside the segments (|d^3 q| <= 60 |Δq| / T^3, |d^4 q| <= 360 |Δq| / T^4),
    and at a via time, where only the jerk jumps (q̈ is continuous), the difference of q̇ is
    off by h/4 times the jerk jump, at most h/4 * 2 * 60 |Δq| / T^3 (first order, as it must)."""
    h = 1e-4
    t = np.linspace(-0.5, 4.5, 2001)
    qd, dqd, ddqd = p2p.sample(t)
    qp, dqp, _ = p2p.sample(t + h)
    qm, dqm, _ = p2p.sample(t - h)
    dq = np.abs(np.diff(P2P_POINTS, axis=0)).max()
    T = p2p.durations.min()
    jerk, snap = 60 * dq / T ** 3, 360 * dq / T ** 4
    near = (np.abs(t[:, None] - np.array(P2P_TIMES)) <= h).any(axis=1)
    ev = np.abs((qp - qm) / (2 * h) - dqd)
    ea = np.abs((dqp - dqm) / (2 * h) - ddqd)
    assert ev.max() < 1.05 * h ** 2 / 6 * jerk + 1e-10
    assert ea[~near].max() < 1.05 * h ** 2 / 6 * snap + 1e-10
    assert ea.max() < 1.05 * h / 4 * 2 * jerk
    assert ea[near].max() > 10 * ea[~near].max()  # the grid hits a via time: the first-order kink shows


def test_p2p_peaks_are_the_closed_form(p2p):
    """Sampled max |q̇| and |q̈| per segment equal 15/8 |Δq| / T and 10/sqrt(3) |Δq| / T^2."""
    pv, pa = p2p.peaks()
    for i in range(3):
        t = np.linspace(P2P_TIMES[i], P2P_TIMES[i + 1], 20001)
        _, dqd, ddqd = p2p.sample(t)
        dq = np.abs(P2P_POINTS[i + 1] - P2P_POINTS[i])
        T = P2P_TIMES[i + 1] - P2P_TIMES[i]
        np.testing.assert_allclose(pv[i], 15 / 8 * dq / T, rtol=1e-14)
        np.testing.assert_allclose(pa[i], 10 / np.sqrt(3) * dq / T ** 2, rtol=1e-14)
        np.testing.assert_allclose(np.abs(dqd).max(axis=0), pv[i], rtol=1e-6, atol=1e-15)
        np.testing.assert_allclose(np.abs(ddqd).max(axis=0), pa[i], rtol=1e-6, atol=1e-15)


def test_p2p_limit_violations_name_segment_joint_peak_limit():
    """Segment 2 of P2P (1.2 s): joint 2 moves 0.7 rad, peak |q̇| = 15/8 * 0.7 / 1.2 = 1.09375."""
    with pytest.raises(ValueError, match=r"segment 2 \(points\[1\] -> points\[2\].*joint 2 peak velocity "
                                         r"\|dq/dt\| = 1\.09375 exceeds vmax = 1\b"):
        PointToPoint(P2P_POINTS, P2P_TIMES, vmax=(2.0, 1.0, 2.0))
    # acceleration: segment 3 (1.3 s), joint 2 moves 1.2 rad: 10/sqrt(3) * 1.2 / 1.69 = 4.09952...
    peak = 10 / np.sqrt(3) * 1.2 / 1.3 ** 2
    with pytest.raises(ValueError, match=rf"segment 3 .*joint 2 peak acceleration \|d2q/dt2\| = "
                                         rf"{peak:.6g} exceeds amax = 4\b"):
        PointToPoint(P2P_POINTS, P2P_TIMES, amax=(10.0, 4.0, 10.0))
    # the scalar limit is every joint's; a satisfied limit passes
    with pytest.raises(ValueError, match="joint 1 peak velocity"):
        PointToPoint(P2P_POINTS, P2P_TIMES, vmax=0.5)
    PointToPoint(P2P_POINTS, P2P_TIMES, vmax=2.0, amax=5.0)


@pytest.mark.parametrize("kw, match", [
    (dict(points=[[0.0, 1.0]], times=[0.0]), r"points must be K x n with K >= 2"),
    (dict(points=P2P_POINTS, times=(0.0, 1.0, 2.0)), r"times must have K = 4 values"),
    (dict(points=P2P_POINTS, times=(0.5, 1.0, 2.0, 3.0)), r"times must start at 0"),
    (dict(points=P2P_POINTS, times=(0.0, 1.0, 1.0, 3.0)), r"strictly increasing \(times\[1\] = 1, times\[2\] = 1\)"),
    (dict(points=P2P_POINTS, times=P2P_TIMES, vmax=(1.0, 2.0)), r"vmax must be a number or 3 numbers"),
    (dict(points=P2P_POINTS, times=P2P_TIMES, amax=0.0), r"amax must be > 0"),
    (dict(points=[[0.0], [np.nan]], times=[0.0, 1.0]), r"points must be finite"),
    (dict(points=P2P_POINTS), r"needs times, or vmax and/or amax"),
    (dict(points=[[0.0], [0.0]], vmax=1.0), r"segment 1 .* zero duration"),
])
def test_p2p_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        PointToPoint(**kw)


def test_p2p_durations_from_limits():
    """Without times each segment gets the shortest T meeting vmax and amax for every joint:
    the binding joint reaches its limit exactly, no joint exceeds one; with ``grid`` the
    durations are rounded up to whole multiples of it."""
    vmax, amax = (1.0, 0.5, 2.0), (3.0, 2.0, 1.0)
    ref = PointToPoint(P2P_POINTS, vmax=vmax, amax=amax)
    dq = np.abs(np.diff(P2P_POINTS, axis=0))
    want = np.maximum(15 / 8 * dq / vmax, np.sqrt(10 / np.sqrt(3) * dq / amax)).max(axis=1)
    np.testing.assert_allclose(ref.durations, want, rtol=1e-14)
    assert ref.times[0] == 0.0
    pv, pa = ref.peaks()
    assert np.all(pv <= np.array(vmax) * (1 + 1e-12)) and np.all(pa <= np.array(amax) * (1 + 1e-12))
    binding = np.maximum(pv / vmax, pa / amax).max(axis=1)
    np.testing.assert_allclose(binding, 1.0, rtol=1e-12)
    # the class method: the same, rounded up to the control grid
    g = PointToPoint.from_limits(P2P_POINTS, vmax=vmax, amax=amax, grid=1e-3)
    k = g.durations / 1e-3
    np.testing.assert_allclose(k, np.round(k), rtol=0, atol=1e-9)
    assert np.all(g.durations >= ref.durations) and np.all(g.durations < ref.durations + 1e-3 + 1e-12)
    # only vmax: T = 15/8 max_j |Δq_j| / vmax
    v = PointToPoint(P2P_POINTS, vmax=1.0)
    np.testing.assert_allclose(v.durations, 15 / 8 * dq.max(axis=1), rtol=1e-14)


def test_p2p_is_hashable_and_one_joint_from_1d():
    ref = PointToPoint([0.0, 1.0, -1.0], [0.0, 1.0, 2.0])
    assert ref.n == 1 and ref == PointToPoint([[0.0], [1.0], [-1.0]], (0.0, 1.0, 2.0))
    hash(ref)
    np.testing.assert_allclose(ref.sample(np.array([0.5]))[0], [[0.5]], atol=1e-15)
