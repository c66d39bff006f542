"""Compiled recursive rigid-body algorithms for serial chains (numba), parameters affine in theta.

Contracts
---------
1. Model.  A serial chain of nb = n one-dof joints (joint i's parent is joint i-1, joint 0's
   parent is the world), each revolute or prismatic about a unit axis ``a_i`` fixed in its
   own frame (Pinocchio's RX/RY/RZ/RevoluteUnaligned/PX/PY/PZ/PrismaticUnaligned).  The
   placement (E_i, t_i) of joint i's frame in joint i-1's frame at q_i = 0 is Pinocchio's
   ``model.jointPlacements[i]``; the joint motion is Rot(a_i, q_i) or a translation a_i q_i.
   Dynamics: M(q) ddq + C(q, dq) dq + g(q) = tau, C the Christoffel matrix (so dM/dt - 2C is
   skew-symmetric), gravity the spatial vector of ``model.gravity``.
2. Parameters.  pi (10 nb) holds, per body, Pinocchio's ``Inertia.toDynamicParameters()``
   (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz), inertia about the joint
   origin in the joint frame.  pi(theta) = pi0 + A theta.  Every kernel returning a
   theta-linear quantity returns it as ``W theta + w0``: column k of W is the algorithm run
   with pi = A[:, k], w0 the algorithm run with pi = pi0 (everything, gravity included, is
   linear in pi; Atkeson, An & Hollerbach 1986).  A is stored sparsely as "blocks": the
   nonzero 10-vectors A[10 b : 10 b + 10, k], grouped by body b (CSR), so a column touching
   one body costs O(its ancestors) and bodies without blocks cost nothing.
3. Frames.  All recursions run in world coordinates, spatial vectors at the world origin,
   ordered [angular; linear] (Featherstone, "Rigid Body Dynamics Algorithms", 2008, §2 and
   the world-coordinate forms of RNEA §5.3, CRBA §6.2, ABA §7.3): v_i = v_{i-1} + S_i dq_i,
   a_i = a_{i-1} + S_i ddq_i + (v_{i-1} x S_i) dq_i, with no per-link transforms; only the
   theta-regressor columns (W) go to the body frame, where pi_b is constant, through the
   6 x 10 body regressor (item 6).  World inertias use the 10 world parameters
   (m, h = m c, I_O) about the world origin.
4. ``chain_kinematics(ints, reals, ws, q)``: forward kinematics into region K of ws: per
   body R_i, p_i (world pose of joint frame i), S_i (world motion axis: [z; p x z] revolute,
   [0; z] prismatic) and the world parameters of pi0 (bodies with pi0_b != 0).  Every other
   kernel except ``chain_forward`` reads region K: call this first, at the same q.
5. ``chain_regressor(ints, reals, ws, dq, v, a, Y, y0)``: Y theta + y0 = M a + C(q, dq) v + g
   (Slotine & Li 1987, with the Christoffel C).  C(q, x) y is symmetric bilinear, so by
   polarisation C(q, dq) v = [h(dq + v) - h(dq - v)] / 4, h(w) = C(q, w) w, which reduces to
   one forward pass with u = V(dq), w = V(v) (world body velocities) and
       alpha_i = alpha_{i-1} + S_i a_i + ((u_{i-1} v_i + w_{i-1} dq_i) x S_i) / 2,
       alpha_{-1} = -gravity,   f_i = I_i alpha_i + (u_i x* I_i w_i + w_i x* I_i u_i) / 2,
   tau_j = S_j . sum_{i >= j} f_i.  f_i is linear in pi_i: in the body frame
   f = Y_b(alpha, u, w) pi_b with Y_b written out in ``_yb_fill`` (a, L, P below).
   Niemeyer & Slotine 1991 recursive form, symmetrised so that C is Christoffel-consistent.
6. Body regressor.  With P = sym(omega_u omega_w^T) (p00 .. p12) and
   L = alpha_lin + (omega_u x v_w + omega_w x v_u) / 2, f = Y_b pi_b is ``_sl_force``; the
   plain inertia regressor Phi(x) (I x = Phi(x) pi) is the special case u = w = 0.
7. ``chain_momentum(ints, reals, ws, x, W, w0)``: W theta + w0 = M(q) x (RNEA at zero
   velocity, no gravity, acceleration x).
8. ``chain_filter_bias(ints, reals, ws, dq, W2, w20)``: W2 theta + w20 = -C(q, dq)^T dq + g(q),
   exact: C^T dq = dT/dq (T = dq^T M dq / 2, Christoffel C) and in world coordinates
   dT/dq_j = (u_j x S_j) . H_j, H_j = sum_{i >= j} I_i u_i (subtree momentum), so
   (-C^T dq + g)_j = S_j . G_j - (u_j x S_j) . H_j, G_j = sum_{i >= j} I_i (-gravity).
9. ``chain_mass(ints, reals, ws, theta, M)``: the full n x n M(q; pi(theta)) by the CRBA on
   composite world inertias, M_ij = S_i . (Ic_j S_j), i <= j.
10. ``chain_forward(ints, reals, ws, q, dq, tau, theta, ddq)``: ddq = M^-1 (tau - C dq - g) for
   pi(theta) by the world-coordinate ABA; runs its own kinematics into region F, so region K
   (chain_kinematics) is left untouched.
11. Workspace.  ``ws`` (float64, length ``workspace_size(n)`` = ints[3]) =
   [region K: KS n | region F: KS n | scratch Z], Z = 2 KS n.  Per body, stride KS = 28, in
   K and F: R (9, row-major), p (3), S (6), world params of pi0 (10, bodies with pi0 != 0).
   K is written only by chain_kinematics, F only by chain_forward; Z is overwritten by
   every kernel except chain_kinematics (regressor: u, w, alpha per body (18 n) then Y_b
   (60); momentum: a (6 n), Phi (60); filter bias: u, dS/dt (12 n), two Phi (120); mass:
   30 values; ABA: IA (36), pA, c, U, D, u per body (ABA_S n) then 26 values).  Nothing in
   Z survives a call.  Kernels are re-entrant on distinct ws only.
12. ``ints`` (int64): [0] n, [1] p, [2] nblk, [3] ws size, [4] any pi0 != 0, [5] layout
   version, [6] any armature != 0, [7] 0; then jtype[n] (0 revolute, 1 prismatic), axis kind[n] (0/1/2 = x/y/z
   aligned, 3 general), has_pi0[n], body_ptr[n + 1] (blocks of body b: body_ptr[b] ..
   body_ptr[b + 1] - 1), blk_col[nblk], blk_body[nblk].
   ``reals`` (float64): gravity (linear 3, angular 3); per joint E (9, row-major), t (3),
   axis (3); pi0 (10 n); block values (10 nblk); if ints[6]: the armature (n), from
   offset 6 + 25 n + 10 nblk.  Built by ``pack``.
14. Armature (rotor inertia a_j on joint j's axis, Pinocchio's ``model.armature``):
   M + diag(a), i.e. the known parts y0 += a * (the regressor's a) and w0 += a * x,
   chain_mass adds it to the diagonal and the ABA to D_j = S_j^T U_j + a_j (Featherstone
   7.3; Pinocchio's aba).  -C^T dq + g does not change (a is constant).  Without armature
   (ints[6] = 0) no kernel does any operation more, so the numbers are those of before.
13. No allocation inside kernels (scalar code, all scratch in ws); outputs are written, not
   accumulated.  Inputs are not checked here (the Python class checks them).  Each kernel
   is its passes, one short inlined function each, handing over through Z: the regressor
   and -C^T dq + g a forward pass, a backward pass for the known part and the columns; the
   ABA its three passes (Featherstone 2008, 7.3).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._jit import JIT

__all__ = [
    "KS", "LAYOUT_VERSION", "pack", "workspace_size",
    "chain_kinematics", "chain_regressor", "chain_momentum", "chain_filter_bias", "chain_mass",
    "chain_forward",
]

HDR = 8  #: ints header length
KS = 28  #: per-body stride of the kinematics regions (R 9, p 3, S 6, world pi0 10)
ABA_S = 56  #: per-body stride of the ABA scratch (IA 36, pA 6, c 6, U 6, D, u)
LAYOUT_VERSION = 1


# ----------------------------------------------------------------------------- packing (Python)

def workspace_size(n: int) -> int:
    """Length of ws for an n-body chain (see contract 11)."""
    return 2 * KS * n + max(ABA_S * n, 18 * n + 60, 12 * n + 120, 6 * n + 60) + 32


def pack(jtype, kind, E, t, axis, pi0, A, gravity_linear, gravity_angular=(0.0, 0.0, 0.0), armature=None):
    """Build (ints, reals) of contract 12 from per-joint arrays (jtype (n,), kind (n,),
    E (n, 3, 3), t (n, 3), axis (n, 3)), pi0 (10 n,), A (10 n, p), gravity and the joints'
    armature (n,; None or all zero: none, and the layout is that of a chain without it)."""
    jtype = np.asarray(jtype, dtype=np.int64)
    kind = np.asarray(kind, dtype=np.int64)
    n = int(jtype.shape[0])
    E = np.asarray(E, dtype=np.float64).reshape(n, 9)
    t = np.asarray(t, dtype=np.float64).reshape(n, 3)
    axis = np.asarray(axis, dtype=np.float64).reshape(n, 3)
    pi0 = np.asarray(pi0, dtype=np.float64).reshape(10 * n)
    A = np.asarray(A, dtype=np.float64)
    A = A.reshape(10 * n, A.shape[-1] if A.ndim == 2 else 1)
    p = int(A.shape[1])
    blk_body, blk_col, blk_val = [], [], []
    for b in range(n):
        for k in range(p):
            blk = A[10 * b:10 * b + 10, k]
            if np.any(blk != 0.0):
                blk_body.append(b)
                blk_col.append(k)
                blk_val.append(blk)
    nblk = len(blk_col)
    body_ptr = np.searchsorted(np.asarray(blk_body, dtype=np.int64), np.arange(n + 1), side="left")
    has_pi0 = np.array([np.any(pi0[10 * b:10 * b + 10] != 0.0) for b in range(n)], dtype=np.int64)
    header = np.zeros(HDR, dtype=np.int64)
    arm = np.zeros(n) if armature is None else np.asarray(armature, dtype=np.float64).reshape(n)
    header[:7] = (n, p, nblk, workspace_size(n), int(has_pi0.any()), LAYOUT_VERSION, int(np.any(arm != 0.0)))
    ints = np.concatenate([header, jtype, kind, has_pi0, body_ptr.astype(np.int64),
                           np.asarray(blk_col, dtype=np.int64), np.asarray(blk_body, dtype=np.int64)])
    joints = np.concatenate([E, t, axis], axis=1).reshape(-1)
    vals = np.asarray(blk_val, dtype=np.float64).reshape(-1)
    parts = [np.asarray(gravity_linear, dtype=np.float64).reshape(3),
             np.asarray(gravity_angular, dtype=np.float64).reshape(3), joints, pi0, vals]
    if header[6]:
        parts.append(arm)
    reals = np.concatenate(parts)
    return np.ascontiguousarray(ints), np.ascontiguousarray(reals)


# ----------------------------------------------------------------------------- small kernels

@njit(**JIT)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(**JIT)
def _to_local(ws, o, x0, x1, x2, x3, x4, x5):
    """World motion [w; v_O] -> body-frame motion [R^T w; R^T (v_O - p x w)], pose at ws[o:o+12]."""
    px = ws[o + 9]
    py = ws[o + 10]
    pz = ws[o + 11]
    c0, c1, c2 = _cross(px, py, pz, x0, x1, x2)
    y0 = x3 - c0
    y1 = x4 - c1
    y2 = x5 - c2
    return (ws[o] * x0 + ws[o + 3] * x1 + ws[o + 6] * x2,
            ws[o + 1] * x0 + ws[o + 4] * x1 + ws[o + 7] * x2,
            ws[o + 2] * x0 + ws[o + 5] * x1 + ws[o + 8] * x2,
            ws[o] * y0 + ws[o + 3] * y1 + ws[o + 6] * y2,
            ws[o + 1] * y0 + ws[o + 4] * y1 + ws[o + 7] * y2,
            ws[o + 2] * y0 + ws[o + 5] * y1 + ws[o + 8] * y2)


@njit(**JIT)
def _force_to_world(ws, o, n0, n1, n2, f0, f1, f2):
    """Body-frame force [n; f] -> world force about the origin [R n + p x R f; R f]."""
    g0 = ws[o] * f0 + ws[o + 1] * f1 + ws[o + 2] * f2
    g1 = ws[o + 3] * f0 + ws[o + 4] * f1 + ws[o + 5] * f2
    g2 = ws[o + 6] * f0 + ws[o + 7] * f1 + ws[o + 8] * f2
    c0, c1, c2 = _cross(ws[o + 9], ws[o + 10], ws[o + 11], g0, g1, g2)
    return (ws[o] * n0 + ws[o + 1] * n1 + ws[o + 2] * n2 + c0,
            ws[o + 3] * n0 + ws[o + 4] * n1 + ws[o + 5] * n2 + c1,
            ws[o + 6] * n0 + ws[o + 7] * n1 + ws[o + 8] * n2 + c2,
            g0, g1, g2)


@njit(**JIT)
def _world_params(ws, o, src, s):
    """World parameters (m, h, I_O about the world origin) of body-frame parameters src[s:s+10]
    for the pose R, p at ws[o:o+12]: h = R h_b + m p,
    I_O = R I_b R^T - (g p^T + p g^T) + 2 (p . g) 1 with g = R h_b + m p / 2 (parallel axes)."""
    r00 = ws[o]
    r01 = ws[o + 1]
    r02 = ws[o + 2]
    r10 = ws[o + 3]
    r11 = ws[o + 4]
    r12 = ws[o + 5]
    r20 = ws[o + 6]
    r21 = ws[o + 7]
    r22 = ws[o + 8]
    dx = ws[o + 9]
    dy = ws[o + 10]
    dz = ws[o + 11]
    m = src[s]
    hx = src[s + 1]
    hy = src[s + 2]
    hz = src[s + 3]
    ixx = src[s + 4]
    ixy = src[s + 5]
    iyy = src[s + 6]
    ixz = src[s + 7]
    iyz = src[s + 8]
    izz = src[s + 9]
    hrx = r00 * hx + r01 * hy + r02 * hz
    hry = r10 * hx + r11 * hy + r12 * hz
    hrz = r20 * hx + r21 * hy + r22 * hz
    t00 = r00 * ixx + r01 * ixy + r02 * ixz
    t01 = r00 * ixy + r01 * iyy + r02 * iyz
    t02 = r00 * ixz + r01 * iyz + r02 * izz
    t10 = r10 * ixx + r11 * ixy + r12 * ixz
    t11 = r10 * ixy + r11 * iyy + r12 * iyz
    t12 = r10 * ixz + r11 * iyz + r12 * izz
    t20 = r20 * ixx + r21 * ixy + r22 * ixz
    t21 = r20 * ixy + r21 * iyy + r22 * iyz
    t22 = r20 * ixz + r21 * iyz + r22 * izz
    i00 = t00 * r00 + t01 * r01 + t02 * r02
    i01 = t00 * r10 + t01 * r11 + t02 * r12
    i02 = t00 * r20 + t01 * r21 + t02 * r22
    i11 = t10 * r10 + t11 * r11 + t12 * r12
    i12 = t10 * r20 + t11 * r21 + t12 * r22
    i22 = t20 * r20 + t21 * r21 + t22 * r22
    hm = 0.5 * m
    gx = hrx + hm * dx
    gy = hry + hm * dy
    gz = hrz + hm * dz
    sg = 2.0 * (dx * gx + dy * gy + dz * gz)
    return (m, hrx + m * dx, hry + m * dy, hrz + m * dz,
            i00 - 2.0 * gx * dx + sg,
            i01 - (gx * dy + dx * gy),
            i11 - 2.0 * gy * dy + sg,
            i02 - (gx * dz + dx * gz),
            i12 - (gy * dz + dy * gz),
            i22 - 2.0 * gz * dz + sg)


@njit(**JIT)
def _inertia_apply(src, s, w0, w1, w2, v0, v1, v2):
    """I x for the spatial inertia with parameters src[s:s+10] (any frame): [I w + h x v; m v - h x w]."""
    m = src[s]
    hx = src[s + 1]
    hy = src[s + 2]
    hz = src[s + 3]
    ixx = src[s + 4]
    ixy = src[s + 5]
    iyy = src[s + 6]
    ixz = src[s + 7]
    iyz = src[s + 8]
    izz = src[s + 9]
    return (ixx * w0 + ixy * w1 + ixz * w2 + (hy * v2 - hz * v1),
            ixy * w0 + iyy * w1 + iyz * w2 + (hz * v0 - hx * v2),
            ixz * w0 + iyz * w1 + izz * w2 + (hx * v1 - hy * v0),
            m * v0 - (hy * w2 - hz * w1),
            m * v1 - (hz * w0 - hx * w2),
            m * v2 - (hx * w1 - hy * w0))


@njit(**JIT)
def _sl_terms(u0, u1, u2, u3, u4, u5, w0, w1, w2, w3, w4, w5):
    """(L - alpha_lin, P) of contract 6 for velocities u, w: P = sym(omega_u omega_w^T)
    as (p00, p11, p22, p01, p02, p12) and l = (omega_u x v_w + omega_w x v_u) / 2."""
    p00 = u0 * w0
    p11 = u1 * w1
    p22 = u2 * w2
    p01 = 0.5 * (u0 * w1 + u1 * w0)
    p02 = 0.5 * (u0 * w2 + u2 * w0)
    p12 = 0.5 * (u1 * w2 + u2 * w1)
    l0 = 0.5 * (u1 * w5 + u5 * w1 - u2 * w4 - u4 * w2)
    l1 = 0.5 * (u2 * w3 + u3 * w2 - u0 * w5 - u5 * w0)
    l2 = 0.5 * (u0 * w4 + u4 * w0 - u1 * w3 - u3 * w1)
    return l0, l1, l2, p00, p11, p22, p01, p02, p12


@njit(**JIT)
def _sl_force(src, s, a0, a1, a2, l0, l1, l2, p00, p11, p22, p01, p02, p12):
    """f = I alpha + (u x* I w + w x* I u) / 2 = Y_b pi for parameters src[s:s+10] (contract 6)."""
    m = src[s]
    hx = src[s + 1]
    hy = src[s + 2]
    hz = src[s + 3]
    ixx = src[s + 4]
    ixy = src[s + 5]
    iyy = src[s + 6]
    ixz = src[s + 7]
    iyz = src[s + 8]
    izz = src[s + 9]
    return (ixx * a0 + ixy * (a1 - p02) - iyy * p12 + ixz * (a2 + p01) + iyz * (p11 - p22) + izz * p12
            + (hy * l2 - hz * l1),
            ixx * p02 + ixy * (a0 + p12) + iyy * a1 + ixz * (p22 - p00) + iyz * (a2 - p01) - izz * p02
            + (hz * l0 - hx * l2),
            -ixx * p01 + ixy * (p00 - p11) + iyy * p01 + ixz * (a0 - p12) + iyz * (a1 + p02) + izz * a2
            + (hx * l1 - hy * l0),
            m * l0 - hx * (p11 + p22) + hy * (p01 - a2) + hz * (a1 + p02),
            m * l1 + hx * (a2 + p01) - hy * (p00 + p22) + hz * (p12 - a0),
            m * l2 + hx * (p02 - a1) + hy * (a0 + p12) - hz * (p00 + p11))


@njit(**JIT)
def _yb_fill(ws, o, a0, a1, a2, l0, l1, l2, p00, p11, p22, p01, p02, p12):
    """The 6 x 10 body regressor Y_b of ``_sl_force`` into ws[o:o+60], column r at ws[o+6r:o+6r+6]."""
    for k in range(60):
        ws[o + k] = 0.0
    # m
    ws[o + 3] = l0
    ws[o + 4] = l1
    ws[o + 5] = l2
    # h_x, h_y, h_z: n = h x L, f = alpha_ang x h + (P - tr P) h
    ws[o + 7] = -l2
    ws[o + 8] = l1
    ws[o + 9] = -(p11 + p22)
    ws[o + 10] = a2 + p01
    ws[o + 11] = p02 - a1
    ws[o + 12] = l2
    ws[o + 14] = -l0
    ws[o + 15] = p01 - a2
    ws[o + 16] = -(p00 + p22)
    ws[o + 17] = a0 + p12
    ws[o + 18] = -l1
    ws[o + 19] = l0
    ws[o + 21] = a1 + p02
    ws[o + 22] = p12 - a0
    ws[o + 23] = -(p00 + p11)
    # I_xx, I_xy, I_yy, I_xz, I_yz, I_zz
    ws[o + 24] = a0
    ws[o + 25] = p02
    ws[o + 26] = -p01
    ws[o + 30] = a1 - p02
    ws[o + 31] = a0 + p12
    ws[o + 32] = p00 - p11
    ws[o + 36] = -p12
    ws[o + 37] = a1
    ws[o + 38] = p01
    ws[o + 42] = a2 + p01
    ws[o + 43] = p22 - p00
    ws[o + 44] = a0 - p12
    ws[o + 48] = p11 - p22
    ws[o + 49] = a2 - p01
    ws[o + 50] = a1 + p02
    ws[o + 54] = p12
    ws[o + 55] = -p02
    ws[o + 56] = a2


@njit(**JIT)
def _yb_times(ws, o, reals, s):
    """Y_b (ws[o:o+60]) times the block reals[s:s+10], skipping zero entries."""
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    f3 = 0.0
    f4 = 0.0
    f5 = 0.0
    for r in range(10):
        c = reals[s + r]
        if c != 0.0:
            k = o + 6 * r
            f0 += c * ws[k]
            f1 += c * ws[k + 1]
            f2 += c * ws[k + 2]
            f3 += c * ws[k + 3]
            f4 += c * ws[k + 4]
            f5 += c * ws[k + 5]
    return f0, f1, f2, f3, f4, f5


@njit(**JIT)
def _dot_s(ws, o, f0, f1, f2, f3, f4, f5):
    return ws[o] * f0 + ws[o + 1] * f1 + ws[o + 2] * f2 + ws[o + 3] * f3 + ws[o + 4] * f4 + ws[o + 5] * f5


@njit(**JIT)
def _motion_cross_s(x0, x1, x2, x3, x4, x5, ws, o):
    """x x S for the motion S = ws[o:o+6]: [w x s_w; w x s_v + v x s_w]."""
    s0 = ws[o]
    s1 = ws[o + 1]
    s2 = ws[o + 2]
    a0, a1, a2 = _cross(x0, x1, x2, s0, s1, s2)
    b0, b1, b2 = _cross(x0, x1, x2, ws[o + 3], ws[o + 4], ws[o + 5])
    c0, c1, c2 = _cross(x3, x4, x5, s0, s1, s2)
    return a0, a1, a2, b0 + c0, b1 + c1, b2 + c2


@njit(**JIT)
def _put6(ws, o, x0, x1, x2, x3, x4, x5):
    """ws[o:o+6] = x."""
    ws[o] = x0
    ws[o + 1] = x1
    ws[o + 2] = x2
    ws[o + 3] = x3
    ws[o + 4] = x4
    ws[o + 5] = x5


@njit(**JIT)
def _add6(x0, x1, x2, x3, x4, x5, y0, y1, y2, y3, y4, y5):
    """x + y for two 6-vectors (a sum of spatial forces)."""
    return x0 + y0, x1 + y1, x2 + y2, x3 + y3, x4 + y4, x5 + y5


@njit(**JIT)
def _advance(ws, o, x, v0, v1, v2, v3, v4, v5):
    """v + S x for the motion S = ws[o:o+6] (a velocity or acceleration across one joint)."""
    return (v0 + ws[o] * x, v1 + ws[o + 1] * x, v2 + ws[o + 2] * x,
            v3 + ws[o + 3] * x, v4 + ws[o + 4] * x, v5 + ws[o + 5] * x)


@njit(**JIT)
def _minus_gravity(reals):
    """-gravity as a spatial acceleration [angular; linear]: the base's alpha_{-1} and a_{-1}."""
    return -reals[3], -reals[4], -reals[5], -reals[0], -reals[1], -reals[2]


@njit(**JIT)
def _add_armature(ints, reals, x, out):
    """out += a * x, a the joints' armature (contract 14); no operation without armature."""
    if ints[6] != 0:
        n = ints[0]
        oarm = 6 + 25 * n + 10 * ints[2]
        for i in range(n):
            out[i] += reals[oarm + i] * x[i]


@njit(**JIT)
def _zero_columns(ints, W):
    for i in range(ints[0]):
        for k in range(ints[1]):
            W[i, k] = 0.0


@njit(**JIT)
def _add_column(ws, W, k, b, f0, f1, f2, f3, f4, f5):
    """W[j, k] += S_j . f for the joints j <= b: a force on body b acts on the joints that carry it."""
    for j in range(b + 1):
        W[j, k] += _dot_s(ws, KS * j + 12, f0, f1, f2, f3, f4, f5)


# ----------------------------------------------------------------------------- kinematics

@njit(**JIT)
def _mat3(a00, a01, a02, a10, a11, a12, a20, a21, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22):
    """The 3 x 3 product A B, both row-major, as 9 values."""
    return (a00 * b00 + a01 * b10 + a02 * b20,
            a00 * b01 + a01 * b11 + a02 * b21,
            a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20,
            a10 * b01 + a11 * b11 + a12 * b21,
            a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20,
            a20 * b01 + a21 * b11 + a22 * b21,
            a20 * b02 + a21 * b12 + a22 * b22)


@njit(**JIT)
def _pre_motion(reals, oj, r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """R_par E for joint placement E = reals[oj:oj+9] (row-major) and the parent's rotation R_par."""
    return _mat3(r00, r01, r02, r10, r11, r12, r20, r21, r22, reals[oj], reals[oj + 1], reals[oj + 2],
                 reals[oj + 3], reals[oj + 4], reals[oj + 5], reals[oj + 6], reals[oj + 7], reals[oj + 8])


@njit(**JIT)
def _revolute(kd, c, s, ax, ay, az, b00, b01, b02, b10, b11, b12, b20, b21, b22):
    """R_pre Rot(a, q) with c = cos q, s = sin q: the x/y/z-aligned axes (kd 0/1/2) in closed
    form, a general axis by Rodrigues' formula."""
    if kd == 2:
        return (c * b00 + s * b01, c * b01 - s * b00, b02,
                c * b10 + s * b11, c * b11 - s * b10, b12,
                c * b20 + s * b21, c * b21 - s * b20, b22)
    if kd == 0:
        return (b00, c * b01 + s * b02, c * b02 - s * b01,
                b10, c * b11 + s * b12, c * b12 - s * b11,
                b20, c * b21 + s * b22, c * b22 - s * b21)
    if kd == 1:
        return (c * b00 - s * b02, b01, c * b02 + s * b00,
                c * b10 - s * b12, b11, c * b12 + s * b10,
                c * b20 - s * b22, b21, c * b22 + s * b20)
    t = 1.0 - c
    g00 = c + t * ax * ax
    g01 = t * ax * ay - s * az
    g02 = t * ax * az + s * ay
    g10 = t * ax * ay + s * az
    g11 = c + t * ay * ay
    g12 = t * ay * az - s * ax
    g20 = t * ax * az - s * ay
    g21 = t * ay * az + s * ax
    g22 = c + t * az * az
    return _mat3(b00, b01, b02, b10, b11, b12, b20, b21, b22, g00, g01, g02, g10, g11, g12, g20, g21, g22)


@njit(**JIT)
def _kin(ints, reals, ws, q, base):
    """Forward kinematics of contract 4 into the region of ws starting at ``base``.  Per joint
    i: the pre-motion pose R_pre = R_par E_i, p_pre = p_par + R_par t_i and the world axis
    z = R_pre a_i; then the joint's motion (revolute: R = R_pre Rot(a_i, q_i), S = [z; p x z];
    prismatic: p = p_pre + z q_i, S = [0; z]); then the world parameters of pi0_i."""
    n = ints[0]
    opi = 6 + 15 * n
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = 0.0
    py = 0.0
    pz = 0.0
    for i in range(n):
        oj = 6 + 15 * i
        o = base + KS * i
        b00, b01, b02, b10, b11, b12, b20, b21, b22 = _pre_motion(reals, oj, r00, r01, r02, r10, r11, r12,
                                                                  r20, r21, r22)
        tx = reals[oj + 9]
        ty = reals[oj + 10]
        tz = reals[oj + 11]
        px = px + r00 * tx + r01 * ty + r02 * tz
        py = py + r10 * tx + r11 * ty + r12 * tz
        pz = pz + r20 * tx + r21 * ty + r22 * tz
        ax = reals[oj + 12]
        ay = reals[oj + 13]
        az = reals[oj + 14]
        zx = b00 * ax + b01 * ay + b02 * az
        zy = b10 * ax + b11 * ay + b12 * az
        zz = b20 * ax + b21 * ay + b22 * az
        if ints[HDR + i] == 0:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = _revolute(
                ints[HDR + n + i], math.cos(q[i]), math.sin(q[i]), ax, ay, az,
                b00, b01, b02, b10, b11, b12, b20, b21, b22)
            m0, m1, m2 = _cross(px, py, pz, zx, zy, zz)
            _put6(ws, o + 12, zx, zy, zz, m0, m1, m2)
        else:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = b00, b01, b02, b10, b11, b12, b20, b21, b22
            px = px + zx * q[i]
            py = py + zy * q[i]
            pz = pz + zz * q[i]
            _put6(ws, o + 12, 0.0, 0.0, 0.0, zx, zy, zz)
        _put6(ws, o, r00, r01, r02, r10, r11, r12)
        _put6(ws, o + 6, r20, r21, r22, px, py, pz)
        if ints[HDR + 2 * n + i] != 0:
            wp = _world_params(ws, o, reals, opi + 10 * i)
            for k in range(10):
                ws[o + 18 + k] = wp[k]


@njit(**JIT)
def chain_kinematics(ints, reals, ws, q):
    """Contract 4: forward kinematics at q into region K of ws."""
    _kin(ints, reals, ws, q, 0)


@njit(**JIT)
def _theta_params(ints, reals, ws, kb, b, theta, t):
    """World parameters of pi_b(theta) = pi0_b + sum_blocks A_b,k theta_k into ws[t:t+10], for the
    poses of the region at kb; ws[t+10:t+20] is scratch."""
    n = ints[0]
    ob = kb + KS * b
    if ints[HDR + 2 * n + b] != 0:
        for k in range(10):
            ws[t + k] = ws[ob + 18 + k]
    else:
        for k in range(10):
            ws[t + k] = 0.0
    optr = HDR + 3 * n
    k0 = ints[optr + b]
    k1 = ints[optr + b + 1]
    if k1 > k0:
        ocol = optr + n + 1
        oval = 6 + 25 * n
        for k in range(10):
            ws[t + 10 + k] = 0.0
        for blk in range(k0, k1):
            th = theta[ints[ocol + blk]]
            if th != 0.0:
                ov = oval + 10 * blk
                for k in range(10):
                    ws[t + 10 + k] += th * reals[ov + k]
        wp = _world_params(ws, ob, ws, t + 10)
        for k in range(10):
            ws[t + k] += wp[k]


# ----------------------------------------------------------------------------- Slotine-Li regressor

@njit(**JIT)
def _sl_forward(ints, reals, ws, dq, v, a):
    """chain_regressor's forward pass: u_i = V(dq), w_i = V(v) and alpha_i of contract 5 into
    Z, 18 values per body (u, w, alpha)."""
    n = ints[0]
    z = 2 * KS * n
    u0, u1, u2, u3, u4, u5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    w0, w1, w2, w3, w4, w5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    al0, al1, al2, al3, al4, al5 = _minus_gravity(reals)
    for i in range(n):
        os_ = KS * i + 12
        qd = dq[i]
        vi = v[i]
        ai = a[i]
        c0, c1, c2, c3, c4, c5 = _motion_cross_s(u0 * vi + w0 * qd, u1 * vi + w1 * qd, u2 * vi + w2 * qd,
                                                 u3 * vi + w3 * qd, u4 * vi + w4 * qd, u5 * vi + w5 * qd,
                                                 ws, os_)
        al0 += ws[os_] * ai + 0.5 * c0
        al1 += ws[os_ + 1] * ai + 0.5 * c1
        al2 += ws[os_ + 2] * ai + 0.5 * c2
        al3 += ws[os_ + 3] * ai + 0.5 * c3
        al4 += ws[os_ + 4] * ai + 0.5 * c4
        al5 += ws[os_ + 5] * ai + 0.5 * c5
        u0, u1, u2, u3, u4, u5 = _advance(ws, os_, qd, u0, u1, u2, u3, u4, u5)
        w0, w1, w2, w3, w4, w5 = _advance(ws, os_, vi, w0, w1, w2, w3, w4, w5)
        o = z + 18 * i
        _put6(ws, o, u0, u1, u2, u3, u4, u5)
        _put6(ws, o + 6, w0, w1, w2, w3, w4, w5)
        _put6(ws, o + 12, al0, al1, al2, al3, al4, al5)


@njit(**JIT)
def _sl_known(ints, reals, ws, a, y0):
    """chain_regressor's backward pass for the known part: y0_i = S_i . sum_{j >= i} f_j with the
    world parameters of pi0 (contract 5), plus the armature's a_i a_i (contract 14)."""
    n = ints[0]
    z = 2 * KS * n
    ohp = HDR + 2 * n
    if ints[4] != 0:
        f0, f1, f2, f3, f4, f5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for i in range(n - 1, -1, -1):
            if ints[ohp + i] != 0:
                o = z + 18 * i
                l0, l1, l2, p00, p11, p22, p01, p02, p12 = _sl_terms(
                    ws[o], ws[o + 1], ws[o + 2], ws[o + 3], ws[o + 4], ws[o + 5],
                    ws[o + 6], ws[o + 7], ws[o + 8], ws[o + 9], ws[o + 10], ws[o + 11])
                g0, g1, g2, g3, g4, g5 = _sl_force(ws, KS * i + 18, ws[o + 12], ws[o + 13], ws[o + 14],
                                                   ws[o + 15] + l0, ws[o + 16] + l1, ws[o + 17] + l2,
                                                   p00, p11, p22, p01, p02, p12)
                f0, f1, f2, f3, f4, f5 = _add6(f0, f1, f2, f3, f4, f5, g0, g1, g2, g3, g4, g5)
            y0[i] = _dot_s(ws, KS * i + 12, f0, f1, f2, f3, f4, f5)
    else:
        for i in range(n):
            y0[i] = 0.0
    _add_armature(ints, reals, a, y0)


@njit(**JIT)
def _sl_columns(ints, reals, ws, Y):
    """chain_regressor's columns: per body with blocks, its velocities and acceleration in the
    body frame, the body regressor Y_b (contract 6), then each block's force, back in the world
    frame, on the joints that carry the body."""
    n = ints[0]
    z = 2 * KS * n
    _zero_columns(ints, Y)
    optr = HDR + 3 * n
    ocol = optr + n + 1
    oval = 6 + 25 * n
    oy = z + 18 * n
    for b in range(n):
        k0 = ints[optr + b]
        k1 = ints[optr + b + 1]
        if k1 == k0:
            continue
        ob = KS * b
        o = z + 18 * b
        x0, x1, x2, x3, x4, x5 = _to_local(ws, ob, ws[o], ws[o + 1], ws[o + 2], ws[o + 3], ws[o + 4], ws[o + 5])
        y_0, y_1, y_2, y_3, y_4, y_5 = _to_local(ws, ob, ws[o + 6], ws[o + 7], ws[o + 8],
                                                 ws[o + 9], ws[o + 10], ws[o + 11])
        b0, b1, b2, b3, b4, b5 = _to_local(ws, ob, ws[o + 12], ws[o + 13], ws[o + 14],
                                           ws[o + 15], ws[o + 16], ws[o + 17])
        l0, l1, l2, p00, p11, p22, p01, p02, p12 = _sl_terms(x0, x1, x2, x3, x4, x5, y_0, y_1, y_2, y_3, y_4, y_5)
        _yb_fill(ws, oy, b0, b1, b2, b3 + l0, b4 + l1, b5 + l2, p00, p11, p22, p01, p02, p12)
        for blk in range(k0, k1):
            g0, g1, g2, g3, g4, g5 = _yb_times(ws, oy, reals, oval + 10 * blk)
            f0, f1, f2, f3, f4, f5 = _force_to_world(ws, ob, g0, g1, g2, g3, g4, g5)
            _add_column(ws, Y, ints[ocol + blk], b, f0, f1, f2, f3, f4, f5)


@njit(**JIT)
def chain_regressor(ints, reals, ws, dq, v, a, Y, y0):
    """Contract 5: Y theta + y0 = M(q) a + C(q, dq) v + g(q) (after chain_kinematics(q)), in
    three passes: forward (velocities, alpha), backward (known part), columns."""
    _sl_forward(ints, reals, ws, dq, v, a)
    _sl_known(ints, reals, ws, a, y0)
    _sl_columns(ints, reals, ws, Y)


# ----------------------------------------------------------------------------- momentum M x

@njit(**JIT)
def chain_momentum(ints, reals, ws, x, W, w0):
    """Contract 7: W theta + w0 = M(q) x (after chain_kinematics(q)): the forward pass of the
    accelerations a_i = sum_{j <= i} S_j x_j, the known part backward, then the columns."""
    n = ints[0]
    z = 2 * KS * n
    a0, a1, a2, a3, a4, a5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        a0, a1, a2, a3, a4, a5 = _advance(ws, KS * i + 12, x[i], a0, a1, a2, a3, a4, a5)
        _put6(ws, z + 6 * i, a0, a1, a2, a3, a4, a5)
    ohp = HDR + 2 * n
    if ints[4] != 0:
        f0, f1, f2, f3, f4, f5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for i in range(n - 1, -1, -1):
            if ints[ohp + i] != 0:
                o = z + 6 * i
                g0, g1, g2, g3, g4, g5 = _inertia_apply(ws, KS * i + 18, ws[o], ws[o + 1], ws[o + 2],
                                                        ws[o + 3], ws[o + 4], ws[o + 5])
                f0, f1, f2, f3, f4, f5 = _add6(f0, f1, f2, f3, f4, f5, g0, g1, g2, g3, g4, g5)
            w0[i] = _dot_s(ws, KS * i + 12, f0, f1, f2, f3, f4, f5)
    else:
        for i in range(n):
            w0[i] = 0.0
    _add_armature(ints, reals, x, w0)
    _zero_columns(ints, W)
    optr = HDR + 3 * n
    ocol = optr + n + 1
    oval = 6 + 25 * n
    oy = z + 6 * n
    for b in range(n):
        k0 = ints[optr + b]
        k1 = ints[optr + b + 1]
        if k1 == k0:
            continue
        ob = KS * b
        o = z + 6 * b
        b0, b1, b2, b3, b4, b5 = _to_local(ws, ob, ws[o], ws[o + 1], ws[o + 2], ws[o + 3], ws[o + 4], ws[o + 5])
        _yb_fill(ws, oy, b0, b1, b2, b3, b4, b5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        for blk in range(k0, k1):
            g0, g1, g2, g3, g4, g5 = _yb_times(ws, oy, reals, oval + 10 * blk)
            f0, f1, f2, f3, f4, f5 = _force_to_world(ws, ob, g0, g1, g2, g3, g4, g5)
            _add_column(ws, W, ints[ocol + blk], b, f0, f1, f2, f3, f4, f5)


# ----------------------------------------------------------------------------- -C^T dq + g

@njit(**JIT)
def _fb_forward(ints, ws, dq):
    """chain_filter_bias's forward pass: u_i = V(dq) and dS_i/dt = u_i x S_i into Z, 12 values
    per body."""
    n = ints[0]
    z = 2 * KS * n
    u0, u1, u2, u3, u4, u5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        os_ = KS * i + 12
        u0, u1, u2, u3, u4, u5 = _advance(ws, os_, dq[i], u0, u1, u2, u3, u4, u5)
        d0, d1, d2, d3, d4, d5 = _motion_cross_s(u0, u1, u2, u3, u4, u5, ws, os_)
        o = z + 12 * i
        _put6(ws, o, u0, u1, u2, u3, u4, u5)
        _put6(ws, o + 6, d0, d1, d2, d3, d4, d5)


@njit(**JIT)
def _fb_known(ints, reals, ws, w20):
    """chain_filter_bias's backward pass for the known part (contract 8): the subtree sums
    G_j = sum_{i >= j} I_i (-gravity) and H_j = sum_{i >= j} I_i u_i of pi0's world inertias,
    w20_j = S_j . G_j - (u_j x S_j) . H_j."""
    n = ints[0]
    z = 2 * KS * n
    ohp = HDR + 2 * n
    if ints[4] == 0:
        for i in range(n):
            w20[i] = 0.0
        return
    g0, g1, g2, g3, g4, g5 = _minus_gravity(reals)
    G0, G1, G2, G3, G4, G5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    H0, H1, H2, H3, H4, H5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n - 1, -1, -1):
        o = z + 12 * i
        if ints[ohp + i] != 0:
            ow = KS * i + 18
            e0, e1, e2, e3, e4, e5 = _inertia_apply(ws, ow, g0, g1, g2, g3, g4, g5)
            G0, G1, G2, G3, G4, G5 = _add6(G0, G1, G2, G3, G4, G5, e0, e1, e2, e3, e4, e5)
            e0, e1, e2, e3, e4, e5 = _inertia_apply(ws, ow, ws[o], ws[o + 1], ws[o + 2],
                                                    ws[o + 3], ws[o + 4], ws[o + 5])
            H0, H1, H2, H3, H4, H5 = _add6(H0, H1, H2, H3, H4, H5, e0, e1, e2, e3, e4, e5)
        w20[i] = _dot_s(ws, KS * i + 12, G0, G1, G2, G3, G4, G5) - _dot_s(ws, o + 6, H0, H1, H2, H3, H4, H5)


@njit(**JIT)
def _fb_columns(ints, reals, ws, W2):
    """chain_filter_bias's columns: per body with blocks, Y_b at -gravity and at u_b in the body
    frame, then each block's two forces, back in the world frame, on the joints that carry it."""
    n = ints[0]
    z = 2 * KS * n
    _zero_columns(ints, W2)
    g0, g1, g2, g3, g4, g5 = _minus_gravity(reals)
    optr = HDR + 3 * n
    ocol = optr + n + 1
    oval = 6 + 25 * n
    oyg = z + 12 * n
    oyu = oyg + 60
    for b in range(n):
        k0 = ints[optr + b]
        k1 = ints[optr + b + 1]
        if k1 == k0:
            continue
        ob = KS * b
        o = z + 12 * b
        b0, b1, b2, b3, b4, b5 = _to_local(ws, ob, g0, g1, g2, g3, g4, g5)
        _yb_fill(ws, oyg, b0, b1, b2, b3, b4, b5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        b0, b1, b2, b3, b4, b5 = _to_local(ws, ob, ws[o], ws[o + 1], ws[o + 2], ws[o + 3], ws[o + 4], ws[o + 5])
        _yb_fill(ws, oyu, b0, b1, b2, b3, b4, b5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        for blk in range(k0, k1):
            k = ints[ocol + blk]
            ov = oval + 10 * blk
            e0, e1, e2, e3, e4, e5 = _yb_times(ws, oyg, reals, ov)
            f0, f1, f2, f3, f4, f5 = _force_to_world(ws, ob, e0, e1, e2, e3, e4, e5)
            e0, e1, e2, e3, e4, e5 = _yb_times(ws, oyu, reals, ov)
            h0, h1, h2, h3, h4, h5 = _force_to_world(ws, ob, e0, e1, e2, e3, e4, e5)
            for j in range(b + 1):
                W2[j, k] += (_dot_s(ws, KS * j + 12, f0, f1, f2, f3, f4, f5)
                             - _dot_s(ws, z + 12 * j + 6, h0, h1, h2, h3, h4, h5))


@njit(**JIT)
def chain_filter_bias(ints, reals, ws, dq, W2, w20):
    """Contract 8: W2 theta + w20 = -C(q, dq)^T dq + g(q) (after chain_kinematics(q)), in three
    passes: forward (u, dS/dt), backward (known part), columns."""
    _fb_forward(ints, ws, dq)
    _fb_known(ints, reals, ws, w20)
    _fb_columns(ints, reals, ws, W2)


# ----------------------------------------------------------------------------- CRBA

@njit(**JIT)
def chain_mass(ints, reals, ws, theta, M):
    """Contract 9: M(q; pi(theta)) (after chain_kinematics(q)), full symmetric n x n."""
    n = ints[0]
    z = 2 * KS * n
    oc = z + 20
    for k in range(10):
        ws[oc + k] = 0.0
    for j in range(n - 1, -1, -1):
        _theta_params(ints, reals, ws, 0, j, theta, z)
        for k in range(10):
            ws[oc + k] += ws[z + k]
        os_ = KS * j + 12
        f0, f1, f2, f3, f4, f5 = _inertia_apply(ws, oc, ws[os_], ws[os_ + 1], ws[os_ + 2],
                                                ws[os_ + 3], ws[os_ + 4], ws[os_ + 5])
        for i in range(j + 1):
            mij = _dot_s(ws, KS * i + 12, f0, f1, f2, f3, f4, f5)
            M[i, j] = mij
            M[j, i] = mij
    if ints[6] != 0:
        oarm = 6 + 25 * n + 10 * ints[2]
        for j in range(n):
            M[j, j] += reals[oarm + j]


# ----------------------------------------------------------------------------- ABA

@njit(**JIT)
def _rigid_inertia(ws, o, oa):
    """The 6 x 6 world spatial inertia [[I_O, [h x]], [[h x]^T, m 1]] (row-major) into
    ws[o:o+36], from the world parameters at ws[oa:oa+10]."""
    m = ws[oa]
    hx = ws[oa + 1]
    hy = ws[oa + 2]
    hz = ws[oa + 3]
    _put6(ws, o, ws[oa + 4], ws[oa + 5], ws[oa + 7], 0.0, -hz, hy)
    _put6(ws, o + 6, ws[oa + 5], ws[oa + 6], ws[oa + 8], hz, 0.0, -hx)
    _put6(ws, o + 12, ws[oa + 7], ws[oa + 8], ws[oa + 9], -hy, hx, 0.0)
    _put6(ws, o + 18, 0.0, hz, -hy, m, 0.0, 0.0)
    _put6(ws, o + 24, -hz, 0.0, hx, 0.0, m, 0.0)
    _put6(ws, o + 30, hy, -hx, 0.0, 0.0, 0.0, m)


@njit(**JIT)
def _aba_rigid(ints, reals, ws, dq, theta):
    """The ABA's first pass: velocities v_i, bias accelerations c_i = (v_{i-1} x S_i) dq_i,
    rigid inertias IA_i of pi(theta) and bias forces pA_i = v_i x* (I_i v_i), per body into
    the ABA scratch (IA 36, pA 6, c 6)."""
    n = ints[0]
    kb = KS * n
    z = 2 * KS * n
    oa = z + ABA_S * n  # 20 scratch values for _theta_params
    v0, v1, v2, v3, v4, v5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        os_ = kb + KS * i + 12
        o = z + ABA_S * i
        qd = dq[i]
        c0, c1, c2, c3, c4, c5 = _motion_cross_s(v0, v1, v2, v3, v4, v5, ws, os_)
        _put6(ws, o + 42, c0 * qd, c1 * qd, c2 * qd, c3 * qd, c4 * qd, c5 * qd)
        v0, v1, v2, v3, v4, v5 = _advance(ws, os_, qd, v0, v1, v2, v3, v4, v5)
        _theta_params(ints, reals, ws, kb, i, theta, oa)
        _rigid_inertia(ws, o, oa)
        h0, h1, h2, h3, h4, h5 = _inertia_apply(ws, oa, v0, v1, v2, v3, v4, v5)
        e0, e1, e2 = _cross(v0, v1, v2, h0, h1, h2)
        d0, d1, d2 = _cross(v3, v4, v5, h3, h4, h5)
        k0, k1, k2 = _cross(v0, v1, v2, h3, h4, h5)
        _put6(ws, o + 36, e0 + d0, e1 + d1, e2 + d2, k0, k1, k2)


@njit(**JIT)
def _aba_articulated(ints, reals, ws, tau):
    """The ABA's second pass, from the tip: U_i = IA_i S_i, D_i = S_i . U_i (+ armature),
    u_i = tau_i - S_i . pA_i, and the articulated inertia and bias force handed to the parent
    (world frame: no transforms between bodies)."""
    n = ints[0]
    kb = KS * n
    z = 2 * KS * n
    ou = z + ABA_S * n + 20
    for i in range(n - 1, -1, -1):
        os_ = kb + KS * i + 12
        o = z + ABA_S * i
        s0 = ws[os_]
        s1 = ws[os_ + 1]
        s2 = ws[os_ + 2]
        s3 = ws[os_ + 3]
        s4 = ws[os_ + 4]
        s5 = ws[os_ + 5]
        for r in range(6):
            rr = o + 6 * r
            ws[ou + r] = (ws[rr] * s0 + ws[rr + 1] * s1 + ws[rr + 2] * s2
                          + ws[rr + 3] * s3 + ws[rr + 4] * s4 + ws[rr + 5] * s5)
        D = s0 * ws[ou] + s1 * ws[ou + 1] + s2 * ws[ou + 2] + s3 * ws[ou + 3] + s4 * ws[ou + 4] + s5 * ws[ou + 5]
        if ints[6] != 0:
            D += reals[6 + 25 * n + 10 * ints[2] + i]
        uu = tau[i] - _dot_s(ws, o + 36, s0, s1, s2, s3, s4, s5)
        _put6(ws, o + 48, ws[ou], ws[ou + 1], ws[ou + 2], ws[ou + 3], ws[ou + 4], ws[ou + 5])
        ws[o + 54] = D
        ws[o + 55] = uu
        if i > 0:
            op = o - ABA_S
            iD = 1.0 / D
            ud = uu * iD
            for r in range(6):
                Ur = ws[ou + r] * iD
                rr = o + 6 * r
                for c in range(6):
                    ws[rr + c] -= Ur * ws[ou + c]
            for r in range(6):
                rr = o + 6 * r
                ws[op + 36 + r] += (ws[o + 36 + r] + ws[ou + r] * ud
                                    + ws[rr] * ws[o + 42] + ws[rr + 1] * ws[o + 43] + ws[rr + 2] * ws[o + 44]
                                    + ws[rr + 3] * ws[o + 45] + ws[rr + 4] * ws[o + 46]
                                    + ws[rr + 5] * ws[o + 47])
                for c in range(6):
                    ws[op + 6 * r + c] += ws[rr + c]


@njit(**JIT)
def _aba_accelerations(ints, reals, ws, ddq):
    """The ABA's third pass, from the base (a_{-1} = -gravity):
    ddq_i = (u_i - U_i . (a_{i-1} + c_i)) / D_i, a_i = a_{i-1} + c_i + S_i ddq_i."""
    n = ints[0]
    kb = KS * n
    z = 2 * KS * n
    a0, a1, a2, a3, a4, a5 = _minus_gravity(reals)
    for i in range(n):
        os_ = kb + KS * i + 12
        o = z + ABA_S * i
        a0 += ws[o + 42]
        a1 += ws[o + 43]
        a2 += ws[o + 44]
        a3 += ws[o + 45]
        a4 += ws[o + 46]
        a5 += ws[o + 47]
        qdd = (ws[o + 55] - _dot_s(ws, o + 48, a0, a1, a2, a3, a4, a5)) / ws[o + 54]
        ddq[i] = qdd
        a0, a1, a2, a3, a4, a5 = _advance(ws, os_, qdd, a0, a1, a2, a3, a4, a5)


@njit(**JIT)
def chain_forward(ints, reals, ws, q, dq, tau, theta, ddq):
    """Contract 10: ddq = M^-1 (tau - C dq - g) for pi(theta) by the world-coordinate ABA
    (Featherstone 2008, 7.3): its own kinematics in region F, then three passes."""
    _kin(ints, reals, ws, q, KS * ints[0])
    _aba_rigid(ints, reals, ws, dq, theta)
    _aba_articulated(ints, reals, ws, tau)
    _aba_accelerations(ints, reals, ws, ddq)
