"""Candidate model families (eq. 5): nominal models theta_i on a partition of Omega.

Each candidate i = 1..N (1-based, as in the paper) carries its own nominal parameters
theta_i and its own switching gain K_i and boundary layer phi_i (eq. 5); the linear gain
Kd S and the regressor are common to all candidates (Section III).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from .._errors import ParameterError

__all__ = ["CandidateFamily"]


@dataclass(frozen=True)
class CandidateFamily:
    """N candidates: ``thetas`` (N x p), ``k`` and ``phi`` (N x n)."""

    thetas: np.ndarray
    k: np.ndarray
    phi: np.ndarray

    def __post_init__(self):
        # copies: the family freezes its arrays, never the caller's
        th = np.atleast_2d(np.array(self.thetas, dtype=np.float64, copy=True))
        k = np.array(self.k, dtype=np.float64, copy=True)
        phi = np.array(self.phi, dtype=np.float64, copy=True)
        if th.shape[0] < 1 or th.size == 0:
            raise ParameterError("thetas", "a candidate family needs at least one candidate")
        if k.ndim != 2 or k.shape[0] != th.shape[0] or phi.shape != k.shape:
            raise ParameterError("k", "k and phi must be N x n arrays, one row per candidate")
        for name, arr in (("thetas", th), ("k", k), ("phi", phi)):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(name, "must be finite")
        if np.any(phi <= 0):
            raise ParameterError("phi", f"must be > 0 for every candidate (got min {phi.min():g})")
        if np.any(k < 0):
            raise ParameterError("k", f"must be >= 0 for every candidate (got min {k.min():g})")
        for name, arr in (("thetas", th), ("k", k), ("phi", phi)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.thetas.shape[0]

    def theta(self, i: int) -> np.ndarray:
        """theta_i for the paper's 1-based index i."""
        if not 1 <= i <= len(self):
            raise IndexError(f"candidate index {i} outside 1..{len(self)}")
        return self.thetas[i - 1]

    # ----- builders -------------------------------------------------------------------
    @staticmethod
    def _gains(count, n, k, phi):
        """Broadcast a scalar, a per-joint vector (n) or a per-candidate array (N x n)."""
        out = []
        for name, x in (("k", k), ("phi", phi)):
            a = np.asarray(x, dtype=float)
            if a.ndim == 0:
                a = np.full((count, n), float(a))
            elif a.ndim == 1 and a.size == n:
                a = np.tile(a, (count, 1))
            elif a.shape != (count, n):
                raise ParameterError(name, f"must be a scalar, {n} values (one per joint) or {count} x {n} values "
                                           f"(got shape {a.shape})")
            out.append(a)
        return out[0], out[1]

    @classmethod
    def diagonal(cls, lower: float, upper: float, step: float, p: int, n: int, *, k=15.0, phi=0.7):
        """theta_i = (v_i, ..., v_i), v_i = lower + step (i - 1): the paper's family
        (lower=-10, upper=10, step=0.5 gives 41 candidates, candidate 37 = (8, 8))."""
        if not step > 0:
            raise ParameterError("step", f"must be > 0 (got {step})")
        if not lower <= upper:
            raise ParameterError("lower", f"needs lower <= upper (got {lower}, {upper})")
        count = int(round((upper - lower) / step)) + 1
        if count < 1 or abs(lower + (count - 1) * step - upper) > 1e-9 * max(1.0, abs(upper)):
            raise ParameterError("step", "(upper - lower) must be a whole multiple of step")
        v = lower + step * np.arange(count)
        kk, pp = cls._gains(count, n, k, phi)
        return cls(np.repeat(v[:, None], p, axis=1), kk, pp)

    @classmethod
    def grid(cls, lower, upper, step, n: int, *, k=15.0, phi=0.7):
        """The full tensor grid over the box [lower, upper] with a step per parameter;
        the first parameter varies slowest (lexicographic order)."""
        lower, upper, step = (np.atleast_1d(np.asarray(x, float)) for x in (lower, upper, step))
        if not (lower.shape == upper.shape == step.shape) or lower.ndim != 1:
            raise ParameterError("lower", f"lower, upper and step need one value per parameter each (got "
                                          f"{lower.size}, {upper.size}, {step.size})")
        axes = []
        for lo, hi, st in zip(lower, upper, step):
            if not st > 0:
                raise ParameterError("step", f"must be > 0 for each parameter (got {step.tolist()})")
            if not lo <= hi:
                raise ParameterError("lower", "needs lower <= upper for each parameter")
            count = int(round((hi - lo) / st)) + 1
            if abs(lo + (count - 1) * st - hi) > 1e-9 * max(1.0, abs(hi)):
                raise ParameterError("step", "(upper - lower) must be a whole multiple of step for each parameter")
            axes.append(lo + st * np.arange(count))
        th = np.array(list(itertools.product(*axes)), dtype=float)
        kk, pp = cls._gains(th.shape[0], n, k, phi)
        return cls(th, kk, pp)

    @classmethod
    def from_list(cls, thetas, n: int, *, k=15.0, phi=0.7):
        """An explicit list of nominal models, with common or per-candidate gains."""
        th = np.atleast_2d(np.asarray(thetas, float))
        kk, pp = cls._gains(th.shape[0], n, k, phi)
        return cls(th, kk, pp)

    def index_of(self, theta, tol: float = 1e-9) -> int:
        """The 1-based index of the candidate equal to ``theta`` (ValueError if none)."""
        d = np.max(np.abs(self.thetas - np.asarray(theta, float)), axis=1)
        i = int(np.argmin(d))
        if d[i] > tol:
            raise ValueError(f"no candidate equals {np.asarray(theta).tolist()}")
        return i + 1
