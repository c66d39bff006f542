"""Supervisors: the switching logic of Section III, with a dwell time.

Both share the resetting inequality dV/dt + sigma V <= 0, checked only outside a dead
zone max_j |S_j| <= dead_zone, and only once ``dwell`` has passed since the last
decision; ``judge`` says which law it is applied to, the torque in the loop
("estimate") or the in-loop candidate's own law ("candidate") (the first dwell is the
initial controller's, steps B of Algorithms 1 and 2).  They differ in where they go when
the inequality is violated:

* :class:`PreRouted` (Algorithm 1): to the next candidate in order (1, 2, ..., N, 1, ...);
* :class:`Instantaneous` (Algorithm 2): at once to the candidate that best approximates
  the plant by the criterion's score, if it scores better than the estimate now in the
  loop (so resets never increase the criterion: the non-increasing sequence of the
  proof of Theorem 2); otherwise nothing changes and a new dwell starts.

A reset sets theta_hat to theta_i; adaptation (if on) goes on from there.  These objects
hold and validate the settings; the decisions are compiled once in ``control._step``
(with the kernels ``_laws.check_due``, ``prerouted_target``, ``instantaneous_target``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..registry import JUDGE, SUPERVISOR
from . import _step as S

__all__ = ["PreRouted", "Instantaneous"]

#: the largest dwell, in control periods, that the engine's integer counters take
MAX_DWELL_STEPS = 2**40


@dataclass(frozen=True)
class _Supervisor:
    dwell: float = 0.03
    sigma: float = 0.0
    dead_zone: float = 0.02
    judge: str = "estimate"

    def __post_init__(self):
        JUDGE.code(self.judge)
        for name in ("dwell", "sigma", "dead_zone"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ValueError(f"{name} must be a finite number (got {v!r})")
        if self.dwell <= 0:
            raise ValueError(f"dwell must be > 0 (got {self.dwell})")
        if self.sigma < 0 or self.dead_zone < 0:
            raise ValueError(f"sigma and dead_zone must be >= 0 (got {self.sigma}, {self.dead_zone})")

    def dwell_steps(self, period: float) -> int:
        """The dwell as a whole number of control periods (at least one)."""
        steps = self.dwell / period
        if not steps <= MAX_DWELL_STEPS:
            raise ValueError(f"dwell = {self.dwell:g} s is more than {MAX_DWELL_STEPS} control periods")
        return max(1, int(round(steps)))

    def _max_resets(self, n_candidates: int) -> int:
        return -1

    def bundle(self, period: float, n_candidates: int) -> S.Supervision:
        """The compiled settings (``control._step.Supervision``)."""
        return S.Supervision(SUPERVISOR.code(self.kind), JUDGE.code(self.judge), self.dwell_steps(period),
                             self._max_resets(n_candidates), float(self.sigma), float(self.dead_zone))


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
        if self.max_passes is not None:
            if isinstance(self.max_passes, bool) or not isinstance(self.max_passes, (int, np.integer)):
                raise ValueError(f"max_passes must be an integer (got {self.max_passes!r})")
            if not 1 <= self.max_passes <= 2**40:
                raise ValueError(f"max_passes must be between 1 and 2**40 (or None: no limit; got {self.max_passes})")

    def _max_resets(self, n_candidates):
        return -1 if self.max_passes is None else int(self.max_passes) * int(n_candidates)


@dataclass(frozen=True)
class Instantaneous(_Supervisor):
    """Algorithm 2: instantaneous reset to the best-approximating candidate."""

    kind = "alg2"


def neutral_supervision() -> S.Supervision:
    """The settings of a controller without a supervisor (never read)."""
    return S.Supervision(SUPERVISOR.code("alg2"), JUDGE.code("estimate"), 1, -1, 0.0, 0.0)
