"""Resetting criteria: what the supervisor knows about how well a model fits the plant.

A criterion answers two questions at each control sample (docs/method.md):

1. dV/dt and V of V = S^T M S / 2 (eq. 3) for the controller in the loop, which the
   supervisor's resetting inequality dV/dt + sigma V <= 0 tests;
2. a score of how badly a model theta explains the plant (lower is better), which
   Algorithm 2 minimises over the candidates ("the model that best approximates").

3. The measured criterion's monitor (forgotten moments R, b, c of the filtered torque
   prediction, and w, the total weight of its data) is also what Algorithm 2's
   re-evaluation (``Instantaneous(reevaluate=True)``) decides on; its memory 1/rho
   (``forgetting``) then bounds how fast a change of the plant is re-identified, since
   the data before a jump weigh e^{-rho t} in every cost t seconds later.

These objects hold and validate the settings and give the compiled engine its bundle
(``control._step.Criterion``); the monitor's update and the decisions are compiled
once in ``control._step`` from the kernels of ``control._laws``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import ParameterError

from ..registry import CRITERION, INSTRUMENTS
from . import _laws
from . import _step as S

__all__ = ["OracleCriterion", "MeasuredCriterion"]


@dataclass(frozen=True)
class OracleCriterion:
    """SIMULATION ONLY: uses the simulated plant's true theta.

    dV/dt = S^T (tau - Y theta - y0) exactly (eq. 3 along the plant) and the exact
    distance (theta_i - theta)^T Gamma^-1 (theta_i - theta) of each model to the plant
    (the parameter part of the composite Lyapunov function).  It reproduces the paper's
    idealised evaluation; no real controller can run it.
    """

    weight: tuple | None = None  # diag(Gamma^-1); None: identity (the same ranking as any uniform Gamma)
    requires_plant_truth = True
    kind = "oracle"

    def __post_init__(self):
        if self.weight is not None:
            w = np.asarray(self.weight, dtype=float)
            if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ParameterError("weight", f"must be finite values >= 0, one per parameter (got {self.weight!r})")

    def check_size(self, p: int) -> None:
        if self.weight is not None and np.size(self.weight) != p:
            raise ParameterError("weight", f"must have {p} values, one per parameter (got {np.size(self.weight)})")

    def _w(self, p):
        return np.ones(p) if self.weight is None else np.asarray(self.weight, float)

    def bundle(self, period, base) -> S.Criterion:
        p = base.model.p
        self.check_size(p)
        return S.Criterion(CRITERION.code("oracle"), 1.0, 0.0, 0.0, 0.0, 0.0, 1, 1.0, self._w(p).copy(),
                           np.full(p, -np.inf), np.full(p, np.inf), False)


@dataclass(frozen=True)
class MeasuredCriterion:
    """Uses only q, q̇, the applied torque and the reference: runnable on hardware.

    Monitoring signal: each model's exponentially forgotten filtered torque-prediction
    error J(theta) = int e^{-rho (t-s)} |tau_f - Yf theta - yf0|^2 ds, with Yf from
    first-order filters (bandwidth ``filter_bandwidth``) of the momentum and bias
    regressors, so no joint acceleration is needed; J is quadratic in theta (moments R,
    b, c).  Lyapunov trigger: dV/dt and V of eq. (3) with the plant replaced by the
    data's regularised least-squares model theta_est = (R + mu I)^-1 (b + mu theta_hat),
    clipped to Omega = [lower, upper], so with no evidence it falls back to the estimate
    in the loop.  The same moments drive the supervisor's re-evaluation, if on
    (``Instantaneous``): there the forgetting rate rho is the monitor's memory, and the
    measured choice is rho = 5/s (re-identification of Fig. 3's second jump in 0.16 s
    instead of 2.0 s at rho = 1/s, which is kept as the default for the paper's runs).
    ``filter_order`` = 2 filters every signal by (a/(s+a))^2 instead, so that noise in the
    measured q̇ does not enter the regressor unfiltered (docs/method.md §7); 1 (default)
    is the paper's monitor, to the bit.  ``instruments = "reference"`` fits the monitor's
    moments with instruments instead of least squares (``control._step`` contract 2d;
    docs/method.md §7): the same filters of the regressors at the reference (qd, q̇d), which
    measurement noise does not reach, so noise in the measured q and q̇ no longer biases the
    estimate toward zero; "none" (default) is least squares, to the bit.
    """

    lower: tuple
    upper: tuple
    filter_bandwidth: float = 20.0
    forgetting: float = 1.0
    regularization: float = 1e-2
    filter_order: int = 1
    instruments: str = "none"
    requires_plant_truth = False
    kind = "measured"

    def __post_init__(self):
        lo, hi = np.atleast_1d(np.asarray(self.lower, float)), np.atleast_1d(np.asarray(self.upper, float))
        if lo.shape != hi.shape or lo.ndim != 1:
            raise ParameterError("lower", f"lower and upper must have the same length (got {lo.size} and {hi.size})")
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise ParameterError("lower", "Omega = [lower, upper] needs lower <= upper, no NaN")
        for name, cond in (("filter_bandwidth", "> 0"), ("forgetting", ">= 0"), ("regularization", "> 0")):
            v = getattr(self, name)
            ok = np.isfinite(v) and (v >= 0 if cond == ">= 0" else v > 0)
            if not ok:
                raise ParameterError(name, f"must be finite and {cond} (got {v!r})")
        if isinstance(self.filter_order, bool) or self.filter_order not in (1, 2):
            raise ParameterError("filter_order", f"must be 1 or 2 (got {self.filter_order!r})")
        if not isinstance(self.instruments, str) or self.instruments not in INSTRUMENTS:
            raise ParameterError("instruments", f"must be one of {', '.join(map(repr, INSTRUMENTS.names))} "
                                                f"(got {self.instruments!r})")

    def check_size(self, p: int) -> None:
        for name in ("lower", "upper"):
            if np.size(getattr(self, name)) != p:
                raise ParameterError(name, f"must have {p} values, one per parameter "
                                 f"(got {np.size(getattr(self, name))})")

    def coefficients(self, period):
        """(alpha, g0, g1, beta): the filter's exact discretisation and the forgetting factor."""
        alpha, g0, g1 = _laws.foh_coefficients(float(self.filter_bandwidth), float(period))
        return alpha, g0, g1, float(np.exp(-self.forgetting * period))

    def bundle(self, period, base) -> S.Criterion:
        p = base.model.p
        self.check_size(p)
        alpha, g0, g1, beta = self.coefficients(period)
        return S.Criterion(CRITERION.code("measured"), float(self.filter_bandwidth), alpha, g0, g1, beta,
                           int(self.filter_order), float(self.regularization), np.ones(p), np.asarray(self.lower, float).copy(),
                           np.asarray(self.upper, float).copy(), self.instruments == "reference")


def neutral_criterion(p: int) -> S.Criterion:
    """The settings of a controller without a criterion (never read)."""
    return S.Criterion(CRITERION.code("oracle"), 1.0, 0.0, 0.0, 0.0, 0.0, 1, 1.0, np.ones(p), np.full(p, -np.inf),
                       np.full(p, np.inf), False)
