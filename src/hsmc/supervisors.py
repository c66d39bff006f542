"""Supervisors: the switching logic of Section III, with a dwell time.

Both share the resetting inequality dV/dt + sigma V <= 0, checked only outside a dead
zone max_j |S_j| <= dead_zone, and only once ``dwell`` has passed since the last
decision; ``judge`` says which law it is applied to, the torque in the loop
("estimate") or the in-loop candidate's own law ("candidate") (the first dwell is the initial controller's, steps B of Algorithms 1 and 2).
They differ in where they go when the inequality is violated:

* :class:`PreRouted` (Algorithm 1): to the next candidate in order (1, 2, ..., N, 1, ...);
* :class:`Instantaneous` (Algorithm 2): at once to the candidate that best approximates
  the plant by the criterion's score, if it scores better than the estimate now in the
  loop (so resets never increase the criterion: the non-increasing sequence of the
  proof of Theorem 2); otherwise nothing changes and a new dwell starts.

A reset sets theta_hat to theta_i; adaptation (if on) goes on from there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels as K

__all__ = ["PreRouted", "Instantaneous"]

SUPERVISOR_CODES = {"alg1": 1, "alg2": 2}


JUDGES = ("candidate", "estimate")


@dataclass(frozen=True)
class _Supervisor:
    dwell: float = 0.03
    sigma: float = 0.0
    dead_zone: float = 0.02
    judge: str = "estimate"

    def __post_init__(self):
        if self.judge not in JUDGES:
            raise ValueError(f"judge must be one of {JUDGES}")
        if not (np.isfinite(self.dwell) and np.isfinite(self.sigma) and np.isfinite(self.dead_zone)):
            raise ValueError("dwell, sigma and dead_zone must be finite")
        if self.dwell <= 0 or self.sigma < 0 or self.dead_zone < 0:
            raise ValueError("dwell must be > 0, sigma and dead_zone >= 0")

    def due(self, k, last, s, period) -> bool:
        """Whether the inequality is checked at sample k (dwell passed, outside the dead zone)."""
        return bool(K.check_due(k, last, self.dwell_steps(period), s, self.dead_zone))

    def violated(self, vdot, v) -> bool:
        """dV/dt + sigma V > 0."""
        return bool(K.resetting_violated(vdot, v, self.sigma))

    def dwell_steps(self, period: float) -> int:
        """The dwell as a whole number of control periods (at least one)."""
        return max(1, int(round(self.dwell / period)))


@dataclass(frozen=True)
class PreRouted(_Supervisor):
    """Algorithm 1: pre-routed switching through the candidates in order.

    By default the inequality judges candidate i by its own law tau^i(theta_i) (eq. 5):
    the search asks "is this model right?", not "has the estimate adapted well enough?".
    With ``judge="estimate"`` adaptation hides the model error of near candidates: on
    Fig. 1 the search passes i* = 37, wraps around after 41 and locks on 37 only at
    10.4 s after 78 resets (37 resets, locked at 4.2 s, when judged by candidate).

    With ``max_passes = P`` the search gives up after P passes through the family (at most
    P N resets) and leaves the last candidate in the loop, adapting.  The paper has no
    such limit (default None); without it a plant that no candidate fits makes the search
    cycle for ever (docs/reproduction.md: off-grid plants).
    """

    judge: str = "candidate"
    max_passes: int | None = None
    kind = "alg1"

    def __post_init__(self):
        super().__post_init__()
        if self.max_passes is not None and self.max_passes < 1:
            raise ValueError("max_passes must be >= 1 (or None: no limit)")

    def choose(self, index, criterion, cstate, theta_hat, thetas, theta_true, n_resets=0):
        """-> (next index, or None once max_passes passes are used up; NaN scores: none needed)."""
        n = thetas.shape[0] - 1
        target = K.prerouted_target(index, n, n_resets, -1 if self.max_passes is None else self.max_passes * n)
        return (None if target < 0 else int(target)), np.nan, np.nan


@dataclass(frozen=True)
class Instantaneous(_Supervisor):
    """Algorithm 2: instantaneous reset to the best-approximating candidate."""

    kind = "alg2"

    def choose(self, index, criterion, cstate, theta_hat, thetas, theta_true, n_resets=0):
        """-> (new index or None when no candidate improves on theta_hat, scores)."""
        best, best_score = criterion.best(cstate, thetas, theta_true)
        current = criterion.score(cstate, theta_hat, theta_true)
        target = K.instantaneous_target(best, best_score, current)
        return (None if target < 0 else int(target)), current, best_score
