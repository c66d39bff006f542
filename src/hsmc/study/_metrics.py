"""Compiled sums behind ``study.metrics``: one pass over a trajectory's arrays."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit import LOOP


@njit(**LOOP)
def trajectory_sums(e, tau, cand, i_after, win, e2_w, abs_w, peak_w):
    """Sums behind hsmc.study.metrics in one pass.

    Returns (sum e^2 per joint, sum |e| per joint, max |e| over rows >= i_after,
    sum tau^T tau, sum |tau_{k+1} - tau_k| per joint, max |tau| per joint, number of
    candidate changes); fills, per window w = rows [win[w, 0], win[w, 1]), e2_w[w] and
    abs_w[w] (per joint) and peak_w[w].
    """
    n_rows, n = e.shape
    e2 = np.zeros(n)
    ab = np.zeros(n)
    dtau = np.zeros(n)
    peak_tau = np.zeros(n)
    peak_after = -np.inf
    effort = 0.0
    switches = 0
    for k in range(n_rows):
        for j in range(n):
            x = e[k, j]
            e2[j] += x * x
            a = abs(x)
            ab[j] += a
            if k >= i_after and a > peak_after:
                peak_after = a
            u = tau[k, j]
            effort += u * u
            if abs(u) > peak_tau[j]:
                peak_tau[j] = abs(u)
            if k > 0:
                dtau[j] += abs(u - tau[k - 1, j])
        if k > 0 and cand[k] != cand[k - 1]:
            switches += 1
    for w in range(win.shape[0]):
        peak_w[w] = -np.inf
        for j in range(n):
            e2_w[w, j] = 0.0
            abs_w[w, j] = 0.0
        for k in range(win[w, 0], win[w, 1]):
            for j in range(n):
                x = e[k, j]
                e2_w[w, j] += x * x
                abs_w[w, j] += abs(x)
                if abs(x) > peak_w[w]:
                    peak_w[w] = abs(x)
    return e2, ab, peak_after, effort, dtau, peak_tau, switches
