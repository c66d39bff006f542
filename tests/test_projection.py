"""Parameter projection (Section II, adaptive law with Khalil's smooth projection).

``hsmc.control._laws.projection_flow_inplace`` advances theta_hat over one control period with the
rate r = Gamma Psi held, along the ODE of its docstring (per component, Omega = [a, b]):

    r                              inside [a, b], or when r points back inside,
    r (1 + (b - theta)/delta)      above b with r > 0,
    r (1 + (theta - a)/delta)      below a with r < 0.

Checked: theta_hat never leaves Omega_delta = [a - delta, b + delta] for any sequence of
rates (huge ones, sign flips), plain linear motion theta + r T inside Omega, agreement
with a fine-step RK4 integration of the ODE (it is the exact flow), and the same through
``AdaptiveSMC.adapt``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numba import njit

import hsmc
from hsmc.control import _laws as K

SETTINGS = settings(deadline=None, max_examples=200)


@njit(cache=False)
def _khalil_rhs(x, r, a, b, d):
    if x > b and r > 0.0:
        return r * (1.0 + (b - x) / d)
    if x < a and r < 0.0:
        return r * (1.0 + (x - a) / d)
    return r


@njit(cache=False)
def rk4_projection(x, r, a, b, d, horizon, steps):
    """Fine-step RK4 of Khalil's projection ODE for one component with r held, with the
    event located: the right-hand side has a kink where theta leaves [a, b], and an RK4 step
    across a kink is only first order (found by hypothesis: 1.1e-6 off the exact flow with
    4000 steps, where theta reaches the bound 0.7 ms before the end of the period).  So the
    motion up to the bound ahead (from inside, or from the band back across Omega), where the
    right-hand side is the constant r (integrated exactly by any step), goes there in one
    step, and the fine steps start at the bound."""
    if (r > 0.0 and x <= b) or (r < 0.0 and x >= a):  # right-hand side r until the bound ahead
        bound = b if r > 0.0 else a
        t_hit = (bound - x) / r
        if t_hit >= horizon:
            return x + r * horizon
        x = bound
        horizon -= t_hit
    h = horizon / steps
    for _ in range(steps):
        k1 = _khalil_rhs(x, r, a, b, d)
        k2 = _khalil_rhs(x + 0.5 * h * k1, r, a, b, d)
        k3 = _khalil_rhs(x + 0.5 * h * k2, r, a, b, d)
        k4 = _khalil_rhs(x + h * k3, r, a, b, d)
        x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


@st.composite
def boxes(draw, p):
    """Per component: lo < hi, delta > 0, and a start inside Omega_delta."""
    lo = np.array([draw(st.floats(-20, 10)) for _ in range(p)])
    width = np.array([draw(st.floats(1e-3, 20)) for _ in range(p)])
    delta = np.array([draw(st.floats(1e-3, 2)) for _ in range(p)])
    hi = lo + width
    frac = np.array([draw(st.floats(0, 1)) for _ in range(p)])
    theta0 = (lo - delta) + frac * (width + 2 * delta)
    theta0 = np.clip(theta0, lo - delta, hi + delta)
    return lo, hi, delta, theta0


def rates(p, bound):
    """Rate vectors with components up to `bound` in magnitude, including exact zeros and
    numbers spanning many orders of magnitude."""
    comp = st.one_of(st.floats(-bound, bound), st.sampled_from([0.0, bound, -bound]),
                     st.floats(1e-6, 1e3), st.floats(-1e3, -1e-6))
    return st.lists(comp, min_size=p, max_size=p).map(np.array)


@SETTINGS
@given(data=st.data(), p=st.integers(1, 3))
def test_projection_never_leaves_omega_delta(data, p):
    """For any sequence of held rates (|r| up to 1e6, sign flips) and periods, theta_hat
    stays in [lo - delta, hi + delta] after every step."""
    lo, hi, delta, theta = data.draw(boxes(p))
    theta = theta.copy()
    steps = data.draw(st.lists(st.tuples(rates(p, 1e6), st.floats(1e-5, 2.0)), min_size=1, max_size=40))
    for sign_flip, (rate, horizon) in enumerate(steps):
        rate = rate * (-1) ** sign_flip
        K.projection_flow_inplace(theta, rate, lo, hi, delta, horizon)
        assert np.all(np.isfinite(theta))
        assert np.all(theta >= lo - delta), (theta, lo - delta)
        assert np.all(theta <= hi + delta), (theta, hi + delta)


def test_projection_huge_rate_saturates_at_band_edge():
    """A huge rate drives theta_hat to the edge of Omega_delta but not across it; reversing
    the rate brings it straight back inside (linear motion from the band)."""
    lo, hi, delta = np.array([-10.0]), np.array([10.0]), np.array([0.5])
    theta = np.array([0.0])
    K.projection_flow_inplace(theta, np.array([1e6]), lo, hi, delta, 1e-3)
    assert 10.0 < theta[0] <= 10.5
    assert theta[0] == 10.5  # 1e3 bound-lengths of delta: e^{-1e3 ... } underflows
    K.projection_flow_inplace(theta, np.array([-1.0]), lo, hi, delta, 0.25)
    assert theta[0] == 10.25
    # from the lower band, pushing further out decays towards lo - delta exponentially
    theta = np.array([-10.2])
    K.projection_flow_inplace(theta, np.array([-2.0]), lo, hi, delta, 0.1)
    np.testing.assert_allclose(theta[0], -10.5 + 0.3 * np.exp(-2.0 * 0.1 / 0.5), rtol=1e-15)


@SETTINGS
@given(data=st.data(), p=st.integers(1, 3))
def test_projection_is_linear_inside_omega(data, p):
    """Inside [lo, hi], if theta + r T stays inside, the step is exactly theta + r T
    (bitwise: the same floating-point operation), whatever the sign of r."""
    lo, hi, delta, _ = data.draw(boxes(p))
    frac = np.array([data.draw(st.floats(0.05, 0.95)) for _ in range(p)])
    theta0 = lo + frac * (hi - lo)
    rate = np.array([data.draw(st.floats(-100, 100)) for _ in range(p)])
    horizon = data.draw(st.floats(1e-6, 1e-2))
    target = theta0 + rate * horizon
    assume(np.all((target >= lo) & (target <= hi)))
    theta = theta0.copy()
    K.projection_flow_inplace(theta, rate, lo, hi, delta, horizon)
    np.testing.assert_array_equal(theta, target)


@SETTINGS
@given(data=st.data())
def test_projection_is_exact_flow_of_khalil_ode(data):
    """For moderate rates (|r| <= 20) the closed form equals a fine-step RK4 integration
    of Khalil's projection ODE to 1e-6, from inside Omega or from the band, crossing the
    bound or not, over a few consecutive held periods with sign flips."""
    lo, hi, delta, theta = data.draw(boxes(1))
    assume(delta[0] >= 0.05)
    x_ref = float(theta[0])
    steps = data.draw(st.lists(st.tuples(st.floats(-20, 20), st.floats(1e-3, 1.0)), min_size=1, max_size=4))
    for r, horizon in steps:
        K.projection_flow_inplace(theta, np.array([r]), lo, hi, delta, horizon)
        x_ref = rk4_projection(x_ref, r, lo[0], hi[0], delta[0], horizon, 4000)
        assert abs(theta[0] - x_ref) <= 1e-6 * (1.0 + abs(x_ref))


def test_projection_matches_rk4_on_a_crossing():
    """A hand-picked crossing: from 9 with r = 3 over 1 s, theta reaches b = 10 at t = 1/3
    and then approaches b + delta: theta(1) = b + delta - delta e^{-r (2/3) / delta}."""
    lo, hi, delta = np.array([-10.0]), np.array([10.0]), np.array([0.5])
    theta = np.array([9.0])
    K.projection_flow_inplace(theta, np.array([3.0]), lo, hi, delta, 1.0)
    expected = 10.5 - 0.5 * np.exp(-3.0 * (2.0 / 3.0) / 0.5)
    np.testing.assert_allclose(theta[0], expected, rtol=1e-14)
    np.testing.assert_allclose(theta[0], rk4_projection(9.0, 3.0, -10.0, 10.0, 0.5, 1.0, 20000), rtol=0, atol=1e-8)
    # an unprojected update would have gone to 12: the projection matters here
    assert theta[0] < 10.5 < 12.0


def test_projection_is_exact_when_the_bound_is_reached_just_before_the_period_ends():
    """The case hypothesis found against an RK4 reference without event location: from
    9.934 with r = -12.87 over 0.773 s, theta reaches a = 0 0.7 ms before the end and
    ends in the band at -delta + delta e^{r (T - t_hit) / delta}."""
    a, b, d, x0, r, T = 0.0, 14.78043039, 0.12263365, 9.93395692, -12.87109375, 0.7734375
    theta = np.array([x0])
    K.projection_flow_inplace(theta, np.array([r]), np.array([a]), np.array([b]), np.array([d]), T)
    t_hit = (a - x0) / r
    np.testing.assert_allclose(theta[0], a - d + d * np.exp(r * (T - t_hit) / d), rtol=1e-12)
    assert abs(theta[0] - rk4_projection(x0, r, a, b, d, T, 4000)) <= 1e-12


# ----------------------------------------------------------------------------------------
# Through AdaptiveSMC.adapt
# ----------------------------------------------------------------------------------------

ROBOT = hsmc.TwoLinkPlanar()


def _ctrl(gamma, lower=-10.0, upper=10.0, delta=0.5):
    return hsmc.AdaptiveSMC(ROBOT, gamma=gamma, lower=lower, upper=upper, delta=delta)


small = st.floats(-1e3, 1e3)


@SETTINGS
@given(y=st.lists(small, min_size=4, max_size=4), s=st.lists(small, min_size=2, max_size=2),
       gamma=st.floats(0.0, 1e3), period=st.floats(1e-4, 0.1),
       start=st.lists(st.floats(-10.5, 10.5), min_size=2, max_size=2), n_steps=st.integers(1, 20))
def test_adapt_stays_in_omega_delta_and_is_the_projected_law(y, s, gamma, period, start, n_steps):
    """AdaptiveSMC.adapt = projection flow of r = -Gamma Y^T S over one period; repeated
    adaptation (sign of S alternating) never leaves [-10.5, 10.5]; the input is not mutated."""
    y = np.array(y).reshape(2, 2)
    s = np.array(s)
    ctrl = _ctrl(gamma)
    theta = np.array(start)
    for i in range(n_steps):
        si = s * (-1) ** i
        before = theta.copy()
        nxt = ctrl.adapt(theta, y, si, period)
        np.testing.assert_array_equal(theta, before)  # pure
        expected = before.copy()
        K.projection_flow_inplace(expected, -gamma * (y.T @ si), ctrl.lower, ctrl.upper, ctrl.delta, period)
        np.testing.assert_allclose(nxt, expected, rtol=1e-14, atol=1e-12)
        assert np.all(nxt >= -10.5) and np.all(nxt <= 10.5)
        theta = nxt


def test_adapt_inside_omega_is_gradient_step():
    """Inside Omega and with a small step, theta_hat(t + T) = theta_hat - Gamma Y^T S T;
    per-parameter Gamma; gamma = 0 freezes the estimate (classical SMC)."""
    y = np.array([[1.0, 2.0], [0.5, -1.0]])
    s = np.array([0.3, -0.2])
    ctrl = _ctrl(np.array([10.0, 2.0]))
    theta = np.array([1.0, -2.0])
    nxt = ctrl.adapt(theta, y, s, 1e-3)
    np.testing.assert_allclose(nxt, theta - np.array([10.0, 2.0]) * (y.T @ s) * 1e-3, rtol=1e-15)
    assert not np.array_equal(nxt, theta)
    frozen = hsmc.ClassicalSMC(ROBOT, theta_hat=np.array([1.0, -2.0]))
    np.testing.assert_array_equal(frozen.adapt(theta, y, s, 1e-3), theta)


def test_adapt_projects_at_the_bound():
    """A push beyond upper through adapt follows the exponential approach to upper + delta."""
    ctrl = _ctrl(1.0, lower=-10.0, upper=10.0, delta=0.5)
    y = np.eye(2)
    s = np.array([-4.0, 4.0])  # r = -Y^T S = (4, -4): theta1 up, theta2 down
    nxt = ctrl.adapt(np.array([9.5, -9.5]), y, s, 1.0)
    # reach the bound after 1/8 s, then 7/8 s of e^{-r t / delta}
    e = 10.5 - 0.5 * np.exp(-4.0 * 0.875 / 0.5)
    np.testing.assert_allclose(nxt, [e, -e], rtol=1e-14)
