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
   accumulated.  Inputs are not checked here (the Python class checks them).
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


# ----------------------------------------------------------------------------- kinematics

@njit(**JIT)
def _kin(ints, reals, ws, q, base):
    """Forward kinematics of contract 4 into the region of ws starting at ``base``."""
    n = ints[0]
    ojt = HDR
    okd = HDR + n
    ohp = HDR + 2 * n
    opi = 6 + 15 * n
    # parent pose (world frame for joint 0)
    r00 = 1.0
    r01 = 0.0
    r02 = 0.0
    r10 = 0.0
    r11 = 1.0
    r12 = 0.0
    r20 = 0.0
    r21 = 0.0
    r22 = 1.0
    px = 0.0
    py = 0.0
    pz = 0.0
    for i in range(n):
        oj = 6 + 15 * i
        e00 = reals[oj]
        e01 = reals[oj + 1]
        e02 = reals[oj + 2]
        e10 = reals[oj + 3]
        e11 = reals[oj + 4]
        e12 = reals[oj + 5]
        e20 = reals[oj + 6]
        e21 = reals[oj + 7]
        e22 = reals[oj + 8]
        tx = reals[oj + 9]
        ty = reals[oj + 10]
        tz = reals[oj + 11]
        ax = reals[oj + 12]
        ay = reals[oj + 13]
        az = reals[oj + 14]
        # pre-motion pose: R_pre = R_par E, p_pre = p_par + R_par t
        b00 = r00 * e00 + r01 * e10 + r02 * e20
        b01 = r00 * e01 + r01 * e11 + r02 * e21
        b02 = r00 * e02 + r01 * e12 + r02 * e22
        b10 = r10 * e00 + r11 * e10 + r12 * e20
        b11 = r10 * e01 + r11 * e11 + r12 * e21
        b12 = r10 * e02 + r11 * e12 + r12 * e22
        b20 = r20 * e00 + r21 * e10 + r22 * e20
        b21 = r20 * e01 + r21 * e11 + r22 * e21
        b22 = r20 * e02 + r21 * e12 + r22 * e22
        px = px + r00 * tx + r01 * ty + r02 * tz
        py = py + r10 * tx + r11 * ty + r12 * tz
        pz = pz + r20 * tx + r21 * ty + r22 * tz
        zx = b00 * ax + b01 * ay + b02 * az
        zy = b10 * ax + b11 * ay + b12 * az
        zz = b20 * ax + b21 * ay + b22 * az
        qi = q[i]
        o = base + KS * i
        if ints[ojt + i] == 0:  # revolute: R = R_pre Rot(a, q)
            c = math.cos(qi)
            s = math.sin(qi)
            kd = ints[okd + i]
            if kd == 2:
                r00 = c * b00 + s * b01
                r10 = c * b10 + s * b11
                r20 = c * b20 + s * b21
                r01 = c * b01 - s * b00
                r11 = c * b11 - s * b10
                r21 = c * b21 - s * b20
                r02 = b02
                r12 = b12
                r22 = b22
            elif kd == 0:
                r00 = b00
                r10 = b10
                r20 = b20
                r01 = c * b01 + s * b02
                r11 = c * b11 + s * b12
                r21 = c * b21 + s * b22
                r02 = c * b02 - s * b01
                r12 = c * b12 - s * b11
                r22 = c * b22 - s * b21
            elif kd == 1:
                r02 = c * b02 + s * b00
                r12 = c * b12 + s * b10
                r22 = c * b22 + s * b20
                r00 = c * b00 - s * b02
                r10 = c * b10 - s * b12
                r20 = c * b20 - s * b22
                r01 = b01
                r11 = b11
                r21 = b21
            else:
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
                r00 = b00 * g00 + b01 * g10 + b02 * g20
                r01 = b00 * g01 + b01 * g11 + b02 * g21
                r02 = b00 * g02 + b01 * g12 + b02 * g22
                r10 = b10 * g00 + b11 * g10 + b12 * g20
                r11 = b10 * g01 + b11 * g11 + b12 * g21
                r12 = b10 * g02 + b11 * g12 + b12 * g22
                r20 = b20 * g00 + b21 * g10 + b22 * g20
                r21 = b20 * g01 + b21 * g11 + b22 * g21
                r22 = b20 * g02 + b21 * g12 + b22 * g22
            m0, m1, m2 = _cross(px, py, pz, zx, zy, zz)
            ws[o + 12] = zx
            ws[o + 13] = zy
            ws[o + 14] = zz
            ws[o + 15] = m0
            ws[o + 16] = m1
            ws[o + 17] = m2
        else:  # prismatic: R = R_pre, p = p_pre + z q
            r00 = b00
            r01 = b01
            r02 = b02
            r10 = b10
            r11 = b11
            r12 = b12
            r20 = b20
            r21 = b21
            r22 = b22
            px = px + zx * qi
            py = py + zy * qi
            pz = pz + zz * qi
            ws[o + 12] = 0.0
            ws[o + 13] = 0.0
            ws[o + 14] = 0.0
            ws[o + 15] = zx
            ws[o + 16] = zy
            ws[o + 17] = zz
        ws[o] = r00
        ws[o + 1] = r01
        ws[o + 2] = r02
        ws[o + 3] = r10
        ws[o + 4] = r11
        ws[o + 5] = r12
        ws[o + 6] = r20
        ws[o + 7] = r21
        ws[o + 8] = r22
        ws[o + 9] = px
        ws[o + 10] = py
        ws[o + 11] = pz
        if ints[ohp + i] != 0:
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
def chain_regressor(ints, reals, ws, dq, v, a, Y, y0):
    """Contract 5: Y theta + y0 = M(q) a + C(q, dq) v + g(q) (after chain_kinematics(q))."""
    n = ints[0]
    p = ints[1]
    z = 2 * KS * n
    # forward pass: u = V(dq), w = V(v), alpha (world, at the origin)
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    u3 = 0.0
    u4 = 0.0
    u5 = 0.0
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    w3 = 0.0
    w4 = 0.0
    w5 = 0.0
    al0 = -reals[3]
    al1 = -reals[4]
    al2 = -reals[5]
    al3 = -reals[0]
    al4 = -reals[1]
    al5 = -reals[2]
    for i in range(n):
        os_ = KS * i + 12
        qd = dq[i]
        vi = v[i]
        ai = a[i]
        c0, c1, c2, c3, c4, c5 = _motion_cross_s(u0 * vi + w0 * qd, u1 * vi + w1 * qd, u2 * vi + w2 * qd,
                                                 u3 * vi + w3 * qd, u4 * vi + w4 * qd, u5 * vi + w5 * qd,
                                                 ws, os_)
        s0 = ws[os_]
        s1 = ws[os_ + 1]
        s2 = ws[os_ + 2]
        s3 = ws[os_ + 3]
        s4 = ws[os_ + 4]
        s5 = ws[os_ + 5]
        al0 += s0 * ai + 0.5 * c0
        al1 += s1 * ai + 0.5 * c1
        al2 += s2 * ai + 0.5 * c2
        al3 += s3 * ai + 0.5 * c3
        al4 += s4 * ai + 0.5 * c4
        al5 += s5 * ai + 0.5 * c5
        u0 += s0 * qd
        u1 += s1 * qd
        u2 += s2 * qd
        u3 += s3 * qd
        u4 += s4 * qd
        u5 += s5 * qd
        w0 += s0 * vi
        w1 += s1 * vi
        w2 += s2 * vi
        w3 += s3 * vi
        w4 += s4 * vi
        w5 += s5 * vi
        o = z + 18 * i
        ws[o] = u0
        ws[o + 1] = u1
        ws[o + 2] = u2
        ws[o + 3] = u3
        ws[o + 4] = u4
        ws[o + 5] = u5
        ws[o + 6] = w0
        ws[o + 7] = w1
        ws[o + 8] = w2
        ws[o + 9] = w3
        ws[o + 10] = w4
        ws[o + 11] = w5
        ws[o + 12] = al0
        ws[o + 13] = al1
        ws[o + 14] = al2
        ws[o + 15] = al3
        ws[o + 16] = al4
        ws[o + 17] = al5
    # known part y0 (pi0, world parameters), backward accumulation
    ohp = HDR + 2 * n
    if ints[4] != 0:
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        f3 = 0.0
        f4 = 0.0
        f5 = 0.0
        for i in range(n - 1, -1, -1):
            if ints[ohp + i] != 0:
                o = z + 18 * i
                l0, l1, l2, p00, p11, p22, p01, p02, p12 = _sl_terms(
                    ws[o], ws[o + 1], ws[o + 2], ws[o + 3], ws[o + 4], ws[o + 5],
                    ws[o + 6], ws[o + 7], ws[o + 8], ws[o + 9], ws[o + 10], ws[o + 11])
                g0, g1, g2, g3, g4, g5 = _sl_force(ws, KS * i + 18, ws[o + 12], ws[o + 13], ws[o + 14],
                                                   ws[o + 15] + l0, ws[o + 16] + l1, ws[o + 17] + l2,
                                                   p00, p11, p22, p01, p02, p12)
                f0 += g0
                f1 += g1
                f2 += g2
                f3 += g3
                f4 += g4
                f5 += g5
            y0[i] = _dot_s(ws, KS * i + 12, f0, f1, f2, f3, f4, f5)
    else:
        for i in range(n):
            y0[i] = 0.0
    if ints[6] != 0:
        oarm = 6 + 25 * n + 10 * ints[2]
        for i in range(n):
            y0[i] += reals[oarm + i] * a[i]
    # regressor columns: body frame, block by block
    for i in range(n):
        for k in range(p):
            Y[i, k] = 0.0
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
            k = ints[ocol + blk]
            g0, g1, g2, g3, g4, g5 = _yb_times(ws, oy, reals, oval + 10 * blk)
            f0, f1, f2, f3, f4, f5 = _force_to_world(ws, ob, g0, g1, g2, g3, g4, g5)
            for j in range(b + 1):
                Y[j, k] += _dot_s(ws, KS * j + 12, f0, f1, f2, f3, f4, f5)


# ----------------------------------------------------------------------------- momentum M x

@njit(**JIT)
def chain_momentum(ints, reals, ws, x, W, w0):
    """Contract 7: W theta + w0 = M(q) x (after chain_kinematics(q))."""
    n = ints[0]
    p = ints[1]
    z = 2 * KS * n
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    a4 = 0.0
    a5 = 0.0
    for i in range(n):
        os_ = KS * i + 12
        xi = x[i]
        a0 += ws[os_] * xi
        a1 += ws[os_ + 1] * xi
        a2 += ws[os_ + 2] * xi
        a3 += ws[os_ + 3] * xi
        a4 += ws[os_ + 4] * xi
        a5 += ws[os_ + 5] * xi
        o = z + 6 * i
        ws[o] = a0
        ws[o + 1] = a1
        ws[o + 2] = a2
        ws[o + 3] = a3
        ws[o + 4] = a4
        ws[o + 5] = a5
    ohp = HDR + 2 * n
    if ints[4] != 0:
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        f3 = 0.0
        f4 = 0.0
        f5 = 0.0
        for i in range(n - 1, -1, -1):
            if ints[ohp + i] != 0:
                o = z + 6 * i
                g0, g1, g2, g3, g4, g5 = _inertia_apply(ws, KS * i + 18, ws[o], ws[o + 1], ws[o + 2],
                                                        ws[o + 3], ws[o + 4], ws[o + 5])
                f0 += g0
                f1 += g1
                f2 += g2
                f3 += g3
                f4 += g4
                f5 += g5
            w0[i] = _dot_s(ws, KS * i + 12, f0, f1, f2, f3, f4, f5)
    else:
        for i in range(n):
            w0[i] = 0.0
    if ints[6] != 0:
        oarm = 6 + 25 * n + 10 * ints[2]
        for i in range(n):
            w0[i] += reals[oarm + i] * x[i]
    for i in range(n):
        for k in range(p):
            W[i, k] = 0.0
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
            k = ints[ocol + blk]
            g0, g1, g2, g3, g4, g5 = _yb_times(ws, oy, reals, oval + 10 * blk)
            f0, f1, f2, f3, f4, f5 = _force_to_world(ws, ob, g0, g1, g2, g3, g4, g5)
            for j in range(b + 1):
                W[j, k] += _dot_s(ws, KS * j + 12, f0, f1, f2, f3, f4, f5)


# ----------------------------------------------------------------------------- -C^T dq + g

@njit(**JIT)
def chain_filter_bias(ints, reals, ws, dq, W2, w20):
    """Contract 8: W2 theta + w20 = -C(q, dq)^T dq + g(q) (after chain_kinematics(q))."""
    n = ints[0]
    p = ints[1]
    z = 2 * KS * n
    g0 = -reals[3]
    g1 = -reals[4]
    g2 = -reals[5]
    g3 = -reals[0]
    g4 = -reals[1]
    g5 = -reals[2]
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    u3 = 0.0
    u4 = 0.0
    u5 = 0.0
    for i in range(n):
        os_ = KS * i + 12
        qd = dq[i]
        u0 += ws[os_] * qd
        u1 += ws[os_ + 1] * qd
        u2 += ws[os_ + 2] * qd
        u3 += ws[os_ + 3] * qd
        u4 += ws[os_ + 4] * qd
        u5 += ws[os_ + 5] * qd
        d0, d1, d2, d3, d4, d5 = _motion_cross_s(u0, u1, u2, u3, u4, u5, ws, os_)  # dS_i/dt = u_i x S_i
        o = z + 12 * i
        ws[o] = u0
        ws[o + 1] = u1
        ws[o + 2] = u2
        ws[o + 3] = u3
        ws[o + 4] = u4
        ws[o + 5] = u5
        ws[o + 6] = d0
        ws[o + 7] = d1
        ws[o + 8] = d2
        ws[o + 9] = d3
        ws[o + 10] = d4
        ws[o + 11] = d5
    ohp = HDR + 2 * n
    if ints[4] != 0:
        G0 = 0.0
        G1 = 0.0
        G2 = 0.0
        G3 = 0.0
        G4 = 0.0
        G5 = 0.0
        H0 = 0.0
        H1 = 0.0
        H2 = 0.0
        H3 = 0.0
        H4 = 0.0
        H5 = 0.0
        for i in range(n - 1, -1, -1):
            o = z + 12 * i
            if ints[ohp + i] != 0:
                ow = KS * i + 18
                e0, e1, e2, e3, e4, e5 = _inertia_apply(ws, ow, g0, g1, g2, g3, g4, g5)
                G0 += e0
                G1 += e1
                G2 += e2
                G3 += e3
                G4 += e4
                G5 += e5
                e0, e1, e2, e3, e4, e5 = _inertia_apply(ws, ow, ws[o], ws[o + 1], ws[o + 2],
                                                        ws[o + 3], ws[o + 4], ws[o + 5])
                H0 += e0
                H1 += e1
                H2 += e2
                H3 += e3
                H4 += e4
                H5 += e5
            w20[i] = _dot_s(ws, KS * i + 12, G0, G1, G2, G3, G4, G5) - _dot_s(ws, o + 6, H0, H1, H2, H3, H4, H5)
    else:
        for i in range(n):
            w20[i] = 0.0
    for i in range(n):
        for k in range(p):
            W2[i, k] = 0.0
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
def chain_forward(ints, reals, ws, q, dq, tau, theta, ddq):
    """Contract 10: ddq = M^-1 (tau - C dq - g) for pi(theta); own kinematics in region F."""
    n = ints[0]
    kb = KS * n
    z = 2 * KS * n
    oa = z + ABA_S * n  # 20 scratch values for _theta_params
    _kin(ints, reals, ws, q, kb)
    # pass 1: velocities, bias accelerations c_i = (v_{i-1} x S_i) dq_i, rigid inertias, bias forces
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    v3 = 0.0
    v4 = 0.0
    v5 = 0.0
    for i in range(n):
        os_ = kb + KS * i + 12
        o = z + ABA_S * i
        qd = dq[i]
        c0, c1, c2, c3, c4, c5 = _motion_cross_s(v0, v1, v2, v3, v4, v5, ws, os_)
        ws[o + 42] = c0 * qd
        ws[o + 43] = c1 * qd
        ws[o + 44] = c2 * qd
        ws[o + 45] = c3 * qd
        ws[o + 46] = c4 * qd
        ws[o + 47] = c5 * qd
        v0 += ws[os_] * qd
        v1 += ws[os_ + 1] * qd
        v2 += ws[os_ + 2] * qd
        v3 += ws[os_ + 3] * qd
        v4 += ws[os_ + 4] * qd
        v5 += ws[os_ + 5] * qd
        _theta_params(ints, reals, ws, kb, i, theta, oa)
        m = ws[oa]
        hx = ws[oa + 1]
        hy = ws[oa + 2]
        hz = ws[oa + 3]
        # IA = [[I_O, [h x]], [[h x]^T, m 1]]
        ws[o] = ws[oa + 4]
        ws[o + 1] = ws[oa + 5]
        ws[o + 2] = ws[oa + 7]
        ws[o + 3] = 0.0
        ws[o + 4] = -hz
        ws[o + 5] = hy
        ws[o + 6] = ws[oa + 5]
        ws[o + 7] = ws[oa + 6]
        ws[o + 8] = ws[oa + 8]
        ws[o + 9] = hz
        ws[o + 10] = 0.0
        ws[o + 11] = -hx
        ws[o + 12] = ws[oa + 7]
        ws[o + 13] = ws[oa + 8]
        ws[o + 14] = ws[oa + 9]
        ws[o + 15] = -hy
        ws[o + 16] = hx
        ws[o + 17] = 0.0
        ws[o + 18] = 0.0
        ws[o + 19] = hz
        ws[o + 20] = -hy
        ws[o + 21] = m
        ws[o + 22] = 0.0
        ws[o + 23] = 0.0
        ws[o + 24] = -hz
        ws[o + 25] = 0.0
        ws[o + 26] = hx
        ws[o + 27] = 0.0
        ws[o + 28] = m
        ws[o + 29] = 0.0
        ws[o + 30] = hy
        ws[o + 31] = -hx
        ws[o + 32] = 0.0
        ws[o + 33] = 0.0
        ws[o + 34] = 0.0
        ws[o + 35] = m
        # pA = v x* (I v)
        h0, h1, h2, h3, h4, h5 = _inertia_apply(ws, oa, v0, v1, v2, v3, v4, v5)
        e0, e1, e2 = _cross(v0, v1, v2, h0, h1, h2)
        d0, d1, d2 = _cross(v3, v4, v5, h3, h4, h5)
        k0, k1, k2 = _cross(v0, v1, v2, h3, h4, h5)
        ws[o + 36] = e0 + d0
        ws[o + 37] = e1 + d1
        ws[o + 38] = e2 + d2
        ws[o + 39] = k0
        ws[o + 40] = k1
        ws[o + 41] = k2
    # pass 2: articulated inertias (world frame: no transforms between bodies)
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
            ws[z + ABA_S * n + 20 + r] = (ws[rr] * s0 + ws[rr + 1] * s1 + ws[rr + 2] * s2
                                          + ws[rr + 3] * s3 + ws[rr + 4] * s4 + ws[rr + 5] * s5)
        ou = z + ABA_S * n + 20
        U0 = ws[ou]
        U1 = ws[ou + 1]
        U2 = ws[ou + 2]
        U3 = ws[ou + 3]
        U4 = ws[ou + 4]
        U5 = ws[ou + 5]
        D = s0 * U0 + s1 * U1 + s2 * U2 + s3 * U3 + s4 * U4 + s5 * U5
        if ints[6] != 0:
            D += reals[6 + 25 * n + 10 * ints[2] + i]
        uu = tau[i] - _dot_s(ws, o + 36, s0, s1, s2, s3, s4, s5)
        ws[o + 48] = U0
        ws[o + 49] = U1
        ws[o + 50] = U2
        ws[o + 51] = U3
        ws[o + 52] = U4
        ws[o + 53] = U5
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
    # pass 3: accelerations, a_{-1} = -gravity
    a0 = -reals[3]
    a1 = -reals[4]
    a2 = -reals[5]
    a3 = -reals[0]
    a4 = -reals[1]
    a5 = -reals[2]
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
        a0 += ws[os_] * qdd
        a1 += ws[os_ + 1] * qdd
        a2 += ws[os_ + 2] * qdd
        a3 += ws[os_ + 3] * qdd
        a4 += ws[os_ + 4] * qdd
        a5 += ws[os_ + 5] * qdd
