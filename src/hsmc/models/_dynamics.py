"""The compiled robot interface: what the engine asks of a robot's dynamics.

A compiled robot is a record ``rob = (form, ints, reals)`` of constants (``form`` a
``registry.ROBOT_FORM`` code; ``ints`` and ``reals`` packed arrays whose layout belongs
to that form) and a workspace ``rws`` (float64, from the robot's ``compiled()``), as
Pinocchio pairs a Model with a Data.  The functions below dispatch on ``form``:

1. ``kinematics(rob, rws, q)``: the position-dependent quantities at q, into ``rws``
   (cos/sin of q2 for the two-link arm; joint transforms for a serial chain).  The three
   functions after it read them: one control sample computes kinematics once.
2. ``regressor(rob, rws, dq, v, a, Y, y0)``: Y theta + y0 = M(q) a + C(q, dq) v + g(q),
   the Slotine-Li regressor (Christoffel C) with its known part y0.
3. ``momentum(rob, rws, x, W, w0)``: W theta + w0 = M(q) x.
4. ``filter_bias(rob, rws, dq, W2, w20)``: W2 theta + w20 = -C(q, dq)^T dq + g(q).
5. ``rk4(rob, rws, q, dq, tau, theta, h, tmp, kin_at_q)``: one classical RK4 step of the
   plant with tau held, in place (tmp: 6 x n scratch); ``kin_at_q`` says the kinematics of 1
   are this q's.  It may overwrite the kinematics of 1.
6. ``forward(rob, rws, q, dq, tau, theta, ddq)``: ddq = M^-1 (tau - C dq - g); may
   overwrite the kinematics of 1.

theta is the robot's uncertain parameter vector; the known rest of the dynamics is in
y0, w0, w20 (zero for the paper's arm, whose every parameter is uncertain).

The two-link kernels are inlined (a few flops each); a serial chain's recursive
algorithms are called, not inlined: each is compiled once (``_chain_*`` below) instead
of once per call site, which took the first compile of the loop from minutes to
seconds, and the callers pass borrowed arrays (``_jit.borrowed``), so a call costs no
reference counting.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit import JIT, LOOP, fill
from ..registry import FORM_TWOLINK
from . import _chain as C
from . import _twolink as T


@njit(**LOOP)
def _chain_kinematics(ints, reals, rws, q):
    C.chain_kinematics(ints, reals, rws, q)


@njit(**LOOP)
def _chain_regressor(ints, reals, rws, dq, v, a, y, y0):
    C.chain_regressor(ints, reals, rws, dq, v, a, y, y0)


@njit(**LOOP)
def _chain_momentum(ints, reals, rws, x, w, w0):
    C.chain_momentum(ints, reals, rws, x, w, w0)


@njit(**LOOP)
def _chain_filter_bias(ints, reals, rws, dq, w2, w20):
    C.chain_filter_bias(ints, reals, rws, dq, w2, w20)


@njit(**LOOP)
def _chain_forward(ints, reals, rws, q, dq, tau, theta, ddq):
    C.chain_forward(ints, reals, rws, q, dq, tau, theta, ddq)


@njit(**JIT)
def friction_columns_into(dq, at, viscous, coulomb, eps, y):
    """The friction columns of a regressor from column ``at`` on: diag(q̇) (viscous F_v) then
    diag(tanh(q̇ / eps)) (Coulomb F_c), each present when its flag is; the other entries of
    those columns are left as they are (0).  The one formula of friction in the model
    (``models.friction_model``; the compiled control sample, ``control._step`` contract 1b)."""
    n = dq.shape[0]
    if viscous:
        for j in range(n):
            y[j, at + j] = dq[j]
        at += n
    if coulomb:
        for j in range(n):
            y[j, at + j] = np.tanh(dq[j] / eps)


@njit(**JIT)
def kinematics(rob, rws, q):
    if rob[0] == FORM_TWOLINK:
        rws[0] = np.cos(q[1])
        rws[1] = np.sin(q[1])
    else:
        _chain_kinematics(rob[1], rob[2], rws, q)


@njit(**JIT)
def regressor(rob, rws, dq, v, a, y, y0):
    if rob[0] == FORM_TWOLINK:
        T._twolink_regressor_cs(rws[0], rws[1], dq, v, a, y)
        fill(y0, 0.0)
    else:
        _chain_regressor(rob[1], rob[2], rws, dq, v, a, y, y0)


@njit(**JIT)
def momentum(rob, rws, x, w, w0):
    if rob[0] == FORM_TWOLINK:
        T._twolink_momentum_c(rws[0], x, w)
        fill(w0, 0.0)
    else:
        _chain_momentum(rob[1], rob[2], rws, x, w, w0)


@njit(**JIT)
def filter_bias(rob, rws, dq, w2, w20):
    if rob[0] == FORM_TWOLINK:
        T._twolink_bias_s(rws[1], dq, w2)
        fill(w20, 0.0)
    else:
        _chain_filter_bias(rob[1], rob[2], rws, dq, w2, w20)


@njit(**JIT)
def forward(rob, rws, q, dq, tau, theta, ddq):
    if rob[0] == FORM_TWOLINK:
        T.twolink_forward_into(q, dq, tau, theta, ddq)
    else:
        _chain_forward(rob[1], rob[2], rws, q, dq, tau, theta, ddq)


@njit(**JIT)
def rk4(rob, rws, q, dq, tau, theta, h, tmp, kin_at_q):
    """Classical RK4 (the two-link arm: its hand-optimised kernel, the same numbers).
    ``kin_at_q``: the kinematics in ``rws`` are those of this q (the sample's), so the
    first stage reuses them."""
    if rob[0] == FORM_TWOLINK:
        if kin_at_q:
            T._twolink_rk4_cs(q, dq, tau, theta, h, rws[0], rws[1])
        else:
            T._twolink_rk4_cs(q, dq, tau, theta, h, np.cos(q[1]), np.sin(q[1]))
        return
    n = q.shape[0]
    a1, a2, a3, a4, qs, vs = tmp[0], tmp[1], tmp[2], tmp[3], tmp[4], tmp[5]
    _chain_forward(rob[1], rob[2], rws, q, dq, tau, theta, a1)
    for j in range(n):
        qs[j] = q[j] + 0.5 * h * dq[j]
        vs[j] = dq[j] + 0.5 * h * a1[j]
    _chain_forward(rob[1], rob[2], rws, qs, vs, tau, theta, a2)
    # q accumulates h/6 (dq + 2 v2 + 2 v3 + v4), dq accumulates h/6 (a1 + 2 a2 + 2 a3 + a4)
    for j in range(n):
        a4[j] = vs[j]  # v2, kept for the final sum
    for j in range(n):
        qs[j] = q[j] + 0.5 * h * vs[j]
        vs[j] = dq[j] + 0.5 * h * a2[j]
    _chain_forward(rob[1], rob[2], rws, qs, vs, tau, theta, a3)
    w = h / 6.0
    for j in range(n):
        v2 = a4[j]
        v3 = vs[j]
        qs[j] = q[j] + h * v3
        vs[j] = dq[j] + h * a3[j]
        a4[j] = dq[j] + 2.0 * v2 + 2.0 * v3  # partial sum of the q increment
        a1[j] = a1[j] + 2.0 * a2[j] + 2.0 * a3[j]  # partial sum of the dq increment
    _chain_forward(rob[1], rob[2], rws, qs, vs, tau, theta, a2)  # a2 now holds a4
    for j in range(n):
        q[j] = q[j] + w * (a4[j] + vs[j])
        dq[j] = dq[j] + w * (a1[j] + a2[j])
