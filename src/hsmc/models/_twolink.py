"""Compiled kernels of the paper's two-link planar arm, eq. (4): theta = (m1 l^2, m2 l^2).

1. M(q) = [[th1 + 2 th2 + 2 th2 cos q2, th2 (1 + cos q2)], [th2 (1 + cos q2), th2]];
   no gravity (the arm moves in the horizontal plane).
2. C is the Christoffel form C = [[-h dq2, -h (dq1 + dq2)], [h dq1, 0]], h = th2 sin q2,
   so that dM/dt - 2C is skew-symmetric ("property 2"); the paper prints a C with the
   same C dq but not skew (docs/method.md).
3. The ``*_c`` / ``*_cs`` variants take cos q2 (and sin q2) precomputed: a control sample
   evaluates the trigonometry of its q once (``models._dynamics.kinematics``) and every
   kernel of that sample shares it.
4. The dynamics are linear in theta with no known part, so every "W theta + w0" of the
   robot interface (``models._dynamics``) has w0 = 0 here.

Hand-optimised: the paper's figures run on these kernels (tests/test_equivalence.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit import JIT


@njit(**JIT)
def twolink_mass_into(q, theta, out):
    """M(q) of eq. (4): m11 = th1 + 2 th2 + 2 th2 cos q2, m12 = m21 = th2 (1 + cos q2), m22 = th2."""
    _twolink_mass_c(np.cos(q[1]), theta, out)


@njit(**JIT)
def _twolink_mass_c(c, theta, out):
    out[0, 0] = theta[0] + 2.0 * theta[1] + 2.0 * theta[1] * c
    out[0, 1] = theta[1] * (1.0 + c)
    out[1, 0] = out[0, 1]
    out[1, 1] = theta[1]


@njit(**JIT)
def twolink_coriolis_into(q, dq, theta, out):
    """C(q, dq), Christoffel form (not the paper's printed C, see docs/method.md)."""
    h = theta[1] * np.sin(q[1])
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


@njit(**JIT)
def twolink_regressor_into(q, dq, v, a, out):
    """Slotine-Li regressor: Y(q, dq, v, a) theta = M(q) a + C(q, dq) v (no gravity)."""
    _twolink_regressor_cs(np.cos(q[1]), np.sin(q[1]), dq, v, a, out)


@njit(**JIT)
def _twolink_regressor_cs(c, s, dq, v, a, out):
    out[0, 0] = a[0]
    out[0, 1] = (2.0 + 2.0 * c) * a[0] + (1.0 + c) * a[1] - s * (dq[1] * v[0] + (dq[0] + dq[1]) * v[1])
    out[1, 0] = 0.0
    out[1, 1] = (1.0 + c) * a[0] + a[1] + s * dq[0] * v[0]


@njit(**JIT)
def twolink_filter_regressors_into(q, dq, w1, w2):
    """Regressors of the momentum and of the rest of the dynamics, for filtering.

    The dynamics are tau = d/dt(M dq) - (dM/dt) dq + C dq + g.  With p = M dq = W1 theta
    and -(dM/dt) dq + C dq + g = -C^T dq + g = W2 theta (using dM/dt = C + C^T), a
    first-order filter a/(s+a) applied to both sides gives tau_f = (a (W1 - W1_f) + W2_f)
    theta, with no joint acceleration (docs/method.md, measured criterion).
    """
    _twolink_filter_regressors_cs(np.cos(q[1]), np.sin(q[1]), dq, w1, w2)


@njit(**JIT)
def _twolink_filter_regressors_cs(c, s, dq, w1, w2):
    w1[0, 0] = dq[0]
    w1[0, 1] = (2.0 + 2.0 * c) * dq[0] + (1.0 + c) * dq[1]
    w1[1, 0] = 0.0
    w1[1, 1] = (1.0 + c) * dq[0] + dq[1]
    w2[0, 0] = 0.0
    w2[0, 1] = 0.0
    w2[1, 0] = 0.0
    w2[1, 1] = s * dq[0] * (dq[0] + dq[1])


@njit(**JIT)
def _twolink_accel(q1, q2, v1, v2, tau1, tau2, th1, th2):
    # Forward dynamics of eq. (4): ddq = M^-1 (tau - C dq); 2x2 solve by Cramer's rule.
    return _twolink_accel_cs(np.cos(q2), np.sin(q2), v1, v2, tau1, tau2, th1, th2)


@njit(**JIT)
def _twolink_accel_cs(c, s, v1, v2, tau1, tau2, th1, th2):
    h = th2 * s
    m11 = th1 + 2.0 * th2 + 2.0 * th2 * c
    m12 = th2 * (1.0 + c)
    m22 = th2
    r1 = tau1 + h * v2 * (2.0 * v1 + v2)
    r2 = tau2 - h * v1 * v1
    inv = 1.0 / (m11 * m22 - m12 * m12)
    return (m22 * r1 - m12 * r2) * inv, (m11 * r2 - m12 * r1) * inv


@njit(**JIT)
def twolink_forward_into(q, dq, tau, theta, out):
    """Forward dynamics ddq = M(q)^-1 (tau - C(q, dq) dq) of eq. (4)."""
    a1, a2 = _twolink_accel(q[0], q[1], dq[0], dq[1], tau[0], tau[1], theta[0], theta[1])
    out[0] = a1
    out[1] = a2


@njit(**JIT)
def twolink_rk4_inplace(q, dq, tau, theta, h):
    """One classical RK4 step of length h of eq. (4) with the torque held (ZOH)."""
    _twolink_rk4_cs(q, dq, tau, theta, h, np.cos(q[1]), np.sin(q[1]))


@njit(**JIT)
def _cos_sin_shifted(x, c, s, d):
    """(cos(x + d), sin(x + d)) from c = cos x, s = sin x by angle addition.

    An RK4 stage moves q2 by d = O(h |dq2|), tiny at a 1 ms step: then cos d and sin d come
    from their Taylor polynomials (for |d| < 0.05 the first neglected terms are below
    1e-17, under the rounding of double precision), which is several times cheaper than
    libm's cos and sin; larger steps fall back to them.
    """
    if abs(d) < 0.05:
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 * (1.0 / 362880.0)))))
        return c * cd - s * sd, s * cd + c * sd
    return np.cos(x + d), np.sin(x + d)


@njit(**JIT)
def _twolink_rk4_cs(q, dq, tau, theta, h, c, s):
    t1, t2, th1, th2 = tau[0], tau[1], theta[0], theta[1]
    x1, x2, v1, v2 = q[0], q[1], dq[0], dq[1]
    a1, a2 = _twolink_accel_cs(c, s, v1, v2, t1, t2, th1, th2)
    k1 = (v1, v2, a1, a2)
    cb, sb = _cos_sin_shifted(x2, c, s, 0.5 * h * k1[1])
    b1, b2 = _twolink_accel_cs(cb, sb, v1 + 0.5 * h * a1, v2 + 0.5 * h * a2, t1, t2, th1, th2)
    k2 = (v1 + 0.5 * h * a1, v2 + 0.5 * h * a2, b1, b2)
    cc, sc = _cos_sin_shifted(x2, c, s, 0.5 * h * k2[1])
    c1, c2 = _twolink_accel_cs(cc, sc, v1 + 0.5 * h * b1, v2 + 0.5 * h * b2, t1, t2, th1, th2)
    k3 = (v1 + 0.5 * h * b1, v2 + 0.5 * h * b2, c1, c2)
    cd, sd = _cos_sin_shifted(x2, c, s, h * k3[1])
    d1, d2 = _twolink_accel_cs(cd, sd, v1 + h * c1, v2 + h * c2, t1, t2, th1, th2)
    k4 = (v1 + h * c1, v2 + h * c2, d1, d2)
    w = h / 6.0
    q[0] = x1 + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    q[1] = x2 + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    dq[0] = v1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    dq[1] = v2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])


@njit(**JIT)
def _twolink_momentum_c(c, x, w):
    """W with M(q) x = W theta (the momentum regressor at x; W1 of the filter at x = dq)."""
    w[0, 0] = x[0]
    w[0, 1] = (2.0 + 2.0 * c) * x[0] + (1.0 + c) * x[1]
    w[1, 0] = 0.0
    w[1, 1] = (1.0 + c) * x[0] + x[1]


@njit(**JIT)
def _twolink_bias_s(s, dq, w2):
    """W2 with -C(q, dq)^T dq + g(q) = W2 theta."""
    w2[0, 0] = 0.0
    w2[0, 1] = 0.0
    w2[1, 0] = 0.0
    w2[1, 1] = s * dq[0] * (dq[0] + dq[1])
