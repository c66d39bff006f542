"""Compiled sums behind ``study.metrics``: one pass over a trajectory's arrays, or over
its pieces one after the other (the sums carried from piece to piece)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .._jit import LOOP

#: rows of the per-joint sums: sum e^2, sum |e|, sum |tau_{k+1} - tau_k|, max |tau|, last tau
E2, AB, DTAU, PEAK_TAU, LAST_TAU = range(5)
#: the scalar sums: max |e| over rows >= i_after, sum tau^T tau, candidate changes, last candidate, rows seen
PEAK_AFTER, EFFORT, CHANGES, LAST_CAND, ROWS = range(5)


def new_sums(n: int, windows: int):
    """(per joint 5 x n, scalars 5, per window windows x (2 n + 1)) before any row."""
    joint = np.zeros((5, n))
    scalar = np.zeros(5)
    scalar[PEAK_AFTER] = -np.inf
    win = np.zeros((windows, 2 * n + 1))
    win[:, 2 * n] = -np.inf
    return joint, scalar, win


@njit(**LOOP)
def trajectory_sums(e, tau, cand, k0, i_after, win, joint, scalar, win_sums):
    """Add rows k0 .. k0 + len(e) - 1 of a run to the sums (``new_sums``).

    ``joint`` rows E2, AB, DTAU, PEAK_TAU per joint (and LAST_TAU, the last row's tau);
    ``scalar`` PEAK_AFTER (max |e| over run rows >= i_after), EFFORT (sum tau^T tau),
    CHANGES (candidate changes), LAST_CAND, ROWS; per window w = run rows [win[w, 0],
    win[w, 1]), ``win_sums[w]``: sum e^2 per joint, sum |e| per joint, max |e|.  Every sum
    runs over the rows in order, so a run added piece by piece gives the same numbers as
    the run added whole, to the bit.
    """
    n_rows, n = e.shape
    seen = scalar[ROWS] > 0
    peak_after = scalar[PEAK_AFTER]
    effort = scalar[EFFORT]
    changes = scalar[CHANGES]
    for k in range(n_rows):
        first = k == 0 and not seen
        for j in range(n):
            x = e[k, j]
            joint[E2, j] += x * x
            a = abs(x)
            joint[AB, j] += a
            if k0 + k >= i_after and a > peak_after:
                peak_after = a
            u = tau[k, j]
            effort += u * u
            if abs(u) > joint[PEAK_TAU, j]:
                joint[PEAK_TAU, j] = abs(u)
            if not first:
                joint[DTAU, j] += abs(u - (tau[k - 1, j] if k > 0 else joint[LAST_TAU, j]))
        if not first and cand[k] != (cand[k - 1] if k > 0 else scalar[LAST_CAND]):
            changes += 1
    if n_rows:
        for j in range(n):
            joint[LAST_TAU, j] = tau[n_rows - 1, j]
        scalar[LAST_CAND] = cand[n_rows - 1]
    scalar[PEAK_AFTER] = peak_after
    scalar[EFFORT] = effort
    scalar[CHANGES] = changes
    scalar[ROWS] += n_rows
    for w in range(win.shape[0]):
        for k in range(max(win[w, 0], k0), min(win[w, 1], k0 + n_rows)):
            for j in range(n):
                x = e[k - k0, j]
                win_sums[w, j] += x * x
                win_sums[w, n + j] += abs(x)
                if abs(x) > win_sums[w, 2 * n]:
                    win_sums[w, 2 * n] = abs(x)
    return n_rows
