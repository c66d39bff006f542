"""Supervisors: the switching logic of Section III, with a dwell time.

Contract:

1. Both share the resetting inequality dV/dt + sigma V <= 0, checked only outside a dead
   zone max_j |S_j| <= dead_zone, and only once ``dwell`` has passed since the last
   decision; ``judge`` says which law it is applied to, the torque in the loop
   ("estimate") or the in-loop candidate's own law ("candidate") (the first dwell is the
   initial controller's, steps B of Algorithms 1 and 2).  They differ in where they go
   when the inequality is violated:

   * :class:`PreRouted` (Algorithm 1): to the next candidate in order (1, 2, ..., N, 1, ...);
   * :class:`Instantaneous` (Algorithm 2): at once to the candidate that best approximates
     the plant by the criterion's score, if it scores better than the estimate now in the
     loop (so resets never increase the criterion: the non-increasing sequence of the
     proof of Theorem 2); otherwise nothing changes and a new dwell starts.

2. A reset sets theta_hat to theta_i; adaptation (if on) goes on from there.
3. :class:`Instantaneous` with ``reevaluate=True`` (not in the paper; off by default, and
   then the paper's Algorithm 2 runs unchanged, to the bit) keeps deciding while the
   data say the model is wrong, with no condition on |S|: with the measured criterion,
   at every sample where the dwell has passed and the inequality did not decide, it
   switches by hysteresis on the monitoring signal (``_laws.hysteresis_target``), and at
   each such switch multiplies the monitor's memory by ``switch_discount``.  With the oracle
   criterion the option has no effect.
4. These objects hold and validate the settings; the decisions are compiled once in
   ``control._step`` (with the kernels ``_laws.check_due``, ``prerouted_target``,
   ``instantaneous_target``, ``hysteresis_target``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import ParameterError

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
                raise ParameterError(name, f"must be a finite number (got {v!r})")
        if self.dwell <= 0:
            raise ParameterError("dwell", f"must be > 0 (got {self.dwell})")
        if self.sigma < 0 or self.dead_zone < 0:
            raise ParameterError("sigma" if self.sigma < 0 else "dead_zone", f"must be >= 0 (got {self.sigma}, {self.dead_zone})")

    def dwell_steps(self, period: float) -> int:
        """The dwell as a whole number of control periods (at least one)."""
        steps = self.dwell / period
        if not steps <= MAX_DWELL_STEPS:
            raise ParameterError("dwell", f"= {self.dwell:g} s is more than {MAX_DWELL_STEPS} control periods")
        return max(1, int(round(steps)))

    def _max_resets(self, n_candidates: int) -> int:
        return -1

    def _reevaluation(self, period: float):
        """(reevaluate, h, floor^2, gate^2, discount, detect, detect_beta, detect_ratio) of the
        compiled bundle; off for Algorithm 1."""
        return False, 0.0, 0.0, 0.0, 1.0, False, 1.0, 0.0

    def bundle(self, period: float, n_candidates: int) -> S.Supervision:
        """The compiled settings (``control._step.Supervision``)."""
        return S.Supervision(SUPERVISOR.code(self.kind), JUDGE.code(self.judge), self.dwell_steps(period),
                             self._max_resets(n_candidates), float(self.sigma), float(self.dead_zone),
                             *self._reevaluation(float(period)))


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
                raise ParameterError("max_passes", f"must be an integer (got {self.max_passes!r})")
            if not 1 <= self.max_passes <= 2**40:
                raise ParameterError("max_passes", f"must be between 1 and 2**40 (or None: no limit; got {self.max_passes})")

    def _max_resets(self, n_candidates):
        return -1 if self.max_passes is None else int(self.max_passes) * int(n_candidates)


@dataclass(frozen=True)
class Instantaneous(_Supervisor):
    """Algorithm 2: instantaneous reset to the best-approximating candidate.

    Re-evaluation (contract 3; docs/method.md).  With J(theta) the measured criterion's
    forgotten filtered torque-prediction cost and w the total weight of its data, E(theta)
    = (J(theta) - J(theta_LS)) / w is the mean square filtered torque a model mispredicts
    beyond the data's own least-squares fit theta_LS.  "Current" is the better (lower J)
    of the candidate in the loop and the adapted estimate.  At a sample where the dwell
    has passed it switches to the best candidate iff

    * the switch is excited: d^T (R / w) d >= min_excitation^2 |d|^2 for d = theta_best -
      theta_current (R: the monitor's information matrix), and
    * E(best) + f^2 < (1 - hysteresis) (E(current) + f^2), f = ``hysteresis_floor``,

    and then multiplies the monitor's moments (R, b, c, w) by ``switch_discount``, so that the
    data before the detected change weigh less against the data to come.

    * ``reevaluate`` (bool, default False): the option;
    * ``hysteresis`` h in [0, 1) (default 0.2): the relative margin; h = 0 chatters
      between neighbours of an off-grid plant under noise (tests/test_measured.py);
    * ``hysteresis_floor`` >= 0 (default 0): the absolute floor, an RMS torque (N m for an arm);
    * ``min_excitation`` >= 0 (default 0: no gate): the RMS torque per unit parameter
      that the data must show along the switch; above what measurement noise alone
      produces at rest (1.0 suits Fig. 3, the UR5 and the Panda with q̇ noise 1e-3 rad/s);
    * ``switch_discount`` in (0, 1] (default 0.1; 1: none);
    * ``detect_forgetting`` rho_d >= 0 (1/s; default 0: off) and ``detect_ratio`` > 0
      (default 3): change detection on two horizons.  At each sample past the dwell, if the
      mean square filtered torque residual of the estimate in the loop over a memory of
      1/rho_d exceeds (1 + detect_ratio) times its mean over the criterion's memory, plus
      f^2, the monitor's moments are discounted as at a switch (no switch): the data after
      a change then decide, whatever the criterion's forgetting (docs/method.md §7).

    The memory 1/rho of the criterion (``MeasuredCriterion.forgetting``) bounds how fast a
    jump is re-identified; rho = 5/s is the measured choice for the option.
    """

    reevaluate: bool = False
    hysteresis: float = 0.2
    hysteresis_floor: float = 0.0
    min_excitation: float = 0.0
    switch_discount: float = 0.1
    detect_forgetting: float = 0.0
    detect_ratio: float = 3.0
    kind = "alg2"

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.reevaluate, (bool, np.bool_)):
            raise ParameterError("reevaluate", f"must be true or false (got {self.reevaluate!r})")
        for name in ("hysteresis", "hysteresis_floor", "min_excitation", "switch_discount", "detect_forgetting",
                     "detect_ratio"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ParameterError(name, f"must be a finite number (got {v!r})")
        if not 0 <= self.hysteresis < 1:
            raise ParameterError("hysteresis", f"must be in [0, 1) (got {self.hysteresis})")
        if self.hysteresis_floor < 0 or self.min_excitation < 0:
            raise ParameterError("hysteresis_floor" if self.hysteresis_floor < 0 else "min_excitation", f"must be >= 0 "
                             f"(got {self.hysteresis_floor}, {self.min_excitation})")
        if not 0 < self.switch_discount <= 1:
            raise ParameterError("switch_discount", f"must be in (0, 1] (got {self.switch_discount})")
        if self.detect_forgetting < 0:
            raise ParameterError("detect_forgetting", f"must be >= 0 (got {self.detect_forgetting})")
        if not self.detect_ratio > 0:
            raise ParameterError("detect_ratio", f"must be > 0 (got {self.detect_ratio})")

    def _reevaluation(self, period: float):
        detect = bool(self.reevaluate) and self.detect_forgetting > 0
        return (bool(self.reevaluate), float(self.hysteresis), float(self.hysteresis_floor) ** 2,
                float(self.min_excitation) ** 2, float(self.switch_discount), detect,
                float(np.exp(-float(self.detect_forgetting) * period)), float(self.detect_ratio))


def neutral_supervision() -> S.Supervision:
    """The settings of a controller without a supervisor (never read)."""
    return S.Supervision(SUPERVISOR.code("alg2"), JUDGE.code("estimate"), 1, -1, 0.0, 0.0, False, 0.0, 0.0, 0.0, 1.0,
                         False, 1.0, 0.0)
