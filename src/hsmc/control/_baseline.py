"""Shared pieces of the baseline controllers (issue 16 item 3).

The baselines (``control/pd_gravity.py``, ``control/super_twisting.py``,
``control/switching_tuning.py``, ...) are controllers of the contract of
``control/controllers.py``, each with two forms of one law: a readable numpy law on the
robot model's methods (``Robot.affine_regressor``, ``momentum_regressor``,
``bias_regressor``), which the general path runs, and its compiled sample
(``control._baselines``), which the compiled loop runs.  Contract:

1. :class:`Baseline` is a frozen dataclass holding the robot model and the gains every
   law shares (lam, kd, tau_max: scalars or per joint, validated once, the errors naming
   the parameter); ``requires_plant_truth`` is False; ``init`` and ``step`` are the
   controller contract on the numpy law, ``step`` pure (the state is an immutable
   NamedTuple of fresh arrays).  A subclass implements ``_start(q0, dq0, period)``,
   ``_advance(state, obs, sl, period)`` and ``_bundle(period)``.
2. ``coefficients(period)`` checks the control period and returns the numpy law's
   period-dependent coefficients (``_coefficients``; cached per period).  ``params(period)``
   is the compiled bundle (``control._step.Params``, with the baseline's ``Base``; cached),
   built from them: what config validation and the compiled path call, as for the built-ins.
3. ``compiled_reason`` is None: ``sim.compiled.unsupported_reason`` runs them compiled
   when the robot has a compiled form.  The two forms agree to 1e-9
   (tests/test_baselines_compiled.py).
4. :class:`FilterState` / :func:`filter_start` / :func:`filter_update` are the measured
   criterion's first-order filters (docs/method.md section 6, ``_laws.monitor_update``)
   in numpy: the filtered regressor Yf and known part yf0 with tau_f = Yf theta + yf0
   for the true plant, with no joint acceleration.
5. :func:`project` and :func:`affine_flow` advance an estimate over one period with its
   inputs held, exactly, and keep it in Omega_delta (the smooth projection of
   docs/method.md section 3, ``_laws.projection_flow_inplace``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .._errors import ParameterError
from ..models.robot import Robot
from . import _laws
from . import _step as S
from ._baselines import no_base
from .controllers import ControlOutput, Observation, _normalised, law_bundle, sliding_variables, table_bundle, vector
from .criteria import neutral_criterion
from .supervisors import neutral_supervision

__all__ = ["Baseline", "FilterState", "affine_flow", "filter_start", "filter_update", "filter_coefficients", "project",
           "show"]



def show(a):
    """A parameter's value for a message: a scalar when all entries agree."""
    a = np.asarray(a)
    return float(a.flat[0]) if a.size and np.all(a == a.flat[0]) else a.tolist()


def frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def check_positive(obj, names, strict=True, what="joint"):
    """Each named attribute finite and > 0 (``strict``) or >= 0; ParameterError naming it."""
    for name in names:
        v = getattr(obj, name)
        bad = ~np.isfinite(v) | ((v <= 0) if strict else (v < 0))
        if np.any(bad):
            raise ParameterError(name, f"must be finite and {'>' if strict else '>='} 0 (got {show(v)})")


@dataclass(frozen=True)
class Baseline(ABC):
    """The shared gains of the baselines (contract 1): lam (1/s), kd (N m s/rad), tau_max (N m)."""

    model: Robot
    lam: Any = 2.0
    kd: Any = 15.0
    tau_max: Any = np.inf
    requires_plant_truth = False
    kind = "baseline"
    compiled_reason = None  # contract 3

    def __post_init__(self):
        if not isinstance(self.model, Robot):
            raise TypeError(f"model must be an hsmc.Robot (got {type(self.model).__name__})")
        n = self.model.n
        for name in ("lam", "kd", "tau_max"):
            object.__setattr__(self, name, frozen(vector(getattr(self, name), n, name)))
        check_positive(self, ("lam",))
        check_positive(self, ("kd",), strict=False)
        if np.any(np.isnan(self.tau_max)) or np.any(self.tau_max <= 0):
            raise ParameterError("tau_max", f"must be > 0 (got {show(self.tau_max)})")

    def joints(self, x, name):
        return frozen(vector(x, self.model.n, name))

    def check_robust_gains(self, boundary: bool = True) -> None:
        """k (N m, >= 0) and phi (rad/s, > 0) per joint, and (``boundary``) the boundary sat or sign."""
        for name in ("k", "phi"):
            object.__setattr__(self, name, self.joints(getattr(self, name), name))
        check_positive(self, ("phi",))
        check_positive(self, ("k",), strict=False)
        if boundary and self.boundary not in ("sat", "sign"):
            raise ParameterError("boundary", f"must be sat or sign (got {self.boundary!r})")

    def check_adaptation(self, gamma_strict: bool = True) -> tuple:
        """gamma, theta_hat0, Omega = [lower, upper] and delta per parameter, theta_hat0 in
        Omega_delta; returns Omega_delta's (low, high)."""
        for name in ("gamma", "theta_hat0", "lower", "upper", "delta"):
            object.__setattr__(self, name, self.parameters(getattr(self, name), name))
        check_positive(self, ("gamma",), strict=gamma_strict)
        check_positive(self, ("delta",))
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)) or np.any(self.lower > self.upper):
            raise ParameterError("lower", "Omega = [lower, upper] needs lower <= upper, no NaN")
        lo, hi = self.lower - self.delta, self.upper + self.delta
        if not np.all(np.isfinite(self.theta_hat0)) or np.any(self.theta_hat0 < lo) or np.any(self.theta_hat0 > hi):
            raise ParameterError("theta_hat0", "must lie in Omega_delta = [lower - delta, upper + delta]")
        return lo, hi

    def parameters(self, x, name):
        return frozen(vector(x, self.model.p, name, "parameter"))

    # ----- the controller contract ------------------------------------------------
    def coefficients(self, period: float):
        """The numpy law's coefficients for the period (contract 2); ValueError for a bad period."""
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"the control period must be finite and > 0 (got {period})")
        cache = self.__dict__.setdefault("_coefficients_cache", {})
        if period not in cache:
            cache[period] = self._coefficients(float(period))
        return cache[period]

    def params(self, period: float) -> S.Params:
        """The compiled bundle for the period (contract 2), after :meth:`coefficients` checked it."""
        self.coefficients(period)
        cache = self.__dict__.setdefault("_params_cache", {})
        if period not in cache:
            cache[period] = _normalised(self._bundle(float(period)))
        return cache[period]

    def _coefficients(self, period):
        return period

    @abstractmethod
    def _bundle(self, period) -> S.Params:
        """The compiled bundle (``control._baselines``, contract 1)."""

    def bundle_of(self, period, thetas, k, phi, gamma=None, boundary="sat", base=(), sup=(), filters=None):
        """A ``control._step.Params`` for the baseline's compiled sample: the law's kind and
        shared gains, Gamma and Omega_delta when it adapts, the table (row 0 the estimate at
        t = 0), ``base`` / ``sup`` the fields of its ``Base`` / ``Supervision`` that differ
        from a built-in's, ``filters`` the FilterCoefficients of its a/(s + a)."""
        n, p = self.model.n, self.model.p
        adapts = gamma is not None
        gamma = np.zeros(p) if gamma is None else np.asarray(gamma, float)
        lower, upper, delta = ((self.lower, self.upper, self.delta) if adapts else
                               (np.full(p, -np.inf), np.full(p, np.inf), np.ones(p)))
        law = law_bundle(self, self.kind, boundary, gamma, lower, upper, delta)
        table = table_bundle(thetas, k, phi)
        crit = neutral_criterion(p)
        if filters is not None:
            crit = crit._replace(bandwidth=filters.a, alpha=filters.alpha, g0=filters.g0, g1=filters.g1)
        return S.Params(law, table, _typed(neutral_supervision(), sup), crit, period, _typed(no_base(n), base))

    def init(self, q0, dq0, period):
        q0, dq0 = _vec(q0), _vec(dq0)
        for name, x in (("q0", q0), ("dq0", dq0)):
            _check(x, self.model.n, name)
        self.params(period)
        return self._start(q0, dq0, float(period))

    def step(self, state, obs: Observation, period):
        """One control sample (pure): the torque to hold over [t_k, t_k + period) and the new state."""
        n = self.model.n
        for name in ("q", "dq", "qd", "dqd", "ddqd"):
            _check(_vec(getattr(obs, name)), n, f"observation {name}")
        sl = sliding_variables(obs, self.lam)
        return self._advance(state, obs, sl, float(period))

    @abstractmethod
    def _start(self, q0, dq0, period):
        """The state at t = 0."""

    @abstractmethod
    def _advance(self, state, obs, sl, period) -> tuple[ControlOutput, Any]:
        """(output, new state) at this sample, from the sliding variables ``sl``."""

    # ----- helpers ----------------------------------------------------------------
    def saturate(self, u) -> np.ndarray:
        """Sat[u]: each joint clipped to +-tau_max (the outer Sat of eq. (5))."""
        return np.clip(u, -self.tau_max, self.tau_max)

    def output(self, tau, theta_hat, sl, candidate=0, switch=None) -> ControlOutput:
        return ControlOutput(np.asarray(tau, dtype=np.float64), np.array(theta_hat, dtype=np.float64), int(candidate),
                             sl.e.copy(), sl.s.copy(), switch)

    def regressor(self, obs, sl):
        """(Y, y0) at (q, q̇, q̇r, q̈r): Y theta + y0 = M q̈r + C q̇r + g."""
        y, y0 = self.model.affine_regressor(_vec(obs.q), _vec(obs.dq), sl.dqr, sl.ddqr)
        return np.asarray(y, dtype=np.float64), np.asarray(y0, dtype=np.float64)


def _typed(bundle, fields):
    """``bundle`` with ``fields`` replaced, each of its field's type (one numba type per bundle)."""
    out = {}
    for name, v in dict(fields).items():
        like = getattr(bundle, name)
        out[name] = np.asarray(v, dtype=like.dtype) if isinstance(like, np.ndarray) else type(like)(v)
    return bundle._replace(**out)


def _vec(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def _check(x, n, name):
    if x.shape != (n,):
        raise ValueError(f"{name} must have {n} values, one per joint of the model (got shape {x.shape})")


def project(theta, rate, lower, upper, delta, period) -> np.ndarray:
    """theta after ``period`` of the smooth projection of rate (held), exactly: a fresh array
    in Omega_delta (``_laws.projection_flow_inplace``, docs/method.md section 3)."""
    out = np.array(theta, dtype=np.float64)
    _laws.projection_flow_inplace(out, _vec(rate), _vec(lower), _vec(upper), _vec(delta), float(period))
    return out


def affine_flow(theta, P, info, c, period, lower, upper, delta) -> np.ndarray:
    """theta after ``period`` of theta' = -P info theta + c (P symmetric positive definite, info
    symmetric positive semidefinite, all held), exactly, then through the smooth projection
    (its displacement as a held rate, :func:`project`): a fresh array in Omega_delta.

    With P = L L^T and L^T info L = V diag(mu) V^T, u = V^T L^-1 theta decouples into
    u_i' = -mu_i u_i + d_i, d = V^T L^-1 c, solved in closed form (mu_i = 0: u_i + T d_i)."""
    theta = _vec(theta)
    if not np.any(info):  # no term in theta: the rate c is held
        return project(theta, c, lower, upper, delta, period)
    L = np.linalg.cholesky(0.5 * (P + P.T))
    mu, V = np.linalg.eigh(L.T @ info @ L)
    mu = np.maximum(mu, 0.0)
    to_u = V.T @ np.linalg.inv(L)
    u, d = to_u @ theta, to_u @ c
    x = mu * period
    gain = np.where(x > 1e-12, -np.expm1(-x) / np.where(x > 1e-12, mu, 1.0), period)
    free = L @ V @ (np.exp(-x) * u + gain * d)
    return project(theta, (free - theta) / period, lower, upper, delta, period)


# ----- the measured criterion's filters, in numpy (contract 4) --------------------------
class FilterCoefficients(NamedTuple):
    a: float
    alpha: float
    g0: float
    g1: float


def filter_coefficients(bandwidth: float, period: float) -> FilterCoefficients:
    """The exact discretisation of a/(s + a) (``_laws.foh_coefficients``)."""
    alpha, g0, g1 = _laws.foh_coefficients(float(bandwidth), float(period))
    return FilterCoefficients(float(bandwidth), float(alpha), float(g0), float(g1))


class FilterState(NamedTuple):
    """W1_f, W2_f (n x p), W1, W2 of the previous sample, w10_f, w20_f, w10, w20 (n), tau_f (n)."""

    w1f: np.ndarray
    w2f: np.ndarray
    w1: np.ndarray
    w2: np.ndarray
    w10f: np.ndarray
    w20f: np.ndarray
    w10: np.ndarray
    w20: np.ndarray
    tauf: np.ndarray


def _filter_regressors(model, q, dq):
    w1, w10 = model.momentum_regressor(q, dq)
    w2, w20 = model.bias_regressor(q, dq)
    return tuple(np.array(x, dtype=np.float64) for x in (w1, w2, w10, w20))


def filter_start(model, q0, dq0) -> FilterState:
    """The filters at t = 0 (``_laws.monitor_init``): W1_f = W1(0), the rest zero, so the
    derivative filter of p = W1 theta + w10 starts at zero."""
    w1, w2, w10, w20 = _filter_regressors(model, _vec(q0), _vec(dq0))
    return FilterState(w1.copy(), np.zeros_like(w2), w1, w2, w10.copy(), np.zeros_like(w20), w10, w20,
                       np.zeros(model.n))


@dataclass(frozen=True)
class AdaptiveBaseline(Baseline):
    """The adaptive baselines' shared gains (composite, concurrent learning, switching and
    tuning): the robust term k (N m), phi (rad/s), boundary, and the adaptation gamma,
    theta_hat0, Omega = [lower, upper], delta (per parameter); checked by
    :meth:`check_robust_gains` and :meth:`check_adaptation`."""

    k: Any = 15.0
    phi: Any = 0.7
    boundary: str = "sat"
    gamma: Any = 10.0
    theta_hat0: Any = 0.0
    lower: Any = -10.0
    upper: Any = 10.0
    delta: Any = 0.5


def applied_torque(obs, tau_prev) -> np.ndarray:
    """The torque applied over the last period as the controller knows it: the measured one
    (``Observation.tau_measured``: a real arm's, or the simulated actuator's) when given, else
    its own last command (the built-in controllers' rule, ``control.controllers``)."""
    return tau_prev if getattr(obs, "tau_measured", None) is None else np.asarray(obs.tau_measured, dtype=np.float64)


def filter_update(model, fs: FilterState, q, dq, tau_prev, c: FilterCoefficients):
    """(new state, Yf, yf0, tau_f) one sample on (``_laws.monitor_update``): tau held over the
    last period (ZOH), W1 and W2 linear between samples (FOH); Yf = a (W1 - W1_f) + W2_f,
    yf0 = a (w10 - w10_f) + w20_f, so tau_f = Yf theta + yf0 for the true plant."""
    w1, w2, w10, w20 = _filter_regressors(model, _vec(q), _vec(dq))
    a, al, g0, g1 = c
    w1f = al * fs.w1f + g0 * fs.w1 + g1 * w1
    w2f = al * fs.w2f + g0 * fs.w2 + g1 * w2
    w10f = al * fs.w10f + g0 * fs.w10 + g1 * w10
    w20f = al * fs.w20f + g0 * fs.w20 + g1 * w20
    tauf = al * fs.tauf + (g0 + g1) * _vec(tau_prev)
    yf = a * (w1 - w1f) + w2f
    yf0 = a * (w10 - w10f) + w20f
    return FilterState(w1f, w2f, w1, w2, w10f, w20f, w10, w20, tauf), yf, yf0, tauf
