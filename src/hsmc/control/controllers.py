"""Controllers: sampled-data sliding mode laws with explicit state.

Contract of a controller (the simulator relies on nothing else):

1. ``requires_plant_truth``: True only for simulation-only laws (known theta, oracle);
   the simulator then fills ``Observation.theta_true``, else it is None.
2. ``init(q0, dq0, period) -> state``: the state at t = 0, a value the caller may keep.
3. ``step(state, obs, period) -> (ControlOutput, state)``: pure; called once per control
   sample with the plant measured at t_k; the returned torque is held over
   [t_k, t_k + period) (zero-order hold).  Continuous controller states (theta_hat) are
   advanced over that period exactly for the held inputs
   (``control._laws.projection_flow_inplace``).

All built-in laws share eq. (2)/(5): tau = Sat[Y(q, q̇, q̇r, q̈r) theta_hat + y0 - Kd S -
K sw(S/phi)] with S = ė + λe, q̇r = q̇d - λe, q̈r = q̈d - λė (y0: the robot's known part,
zero for the paper's arm); they differ in where theta_hat comes from.  Their ``step``
is one call of the compiled control sample (``control._step``), the same function the
compiled loop runs, with the parameter bundle the object builds once (``params``).
Gains are scalars or per-joint vectors; Gamma is a scalar or per-parameter vector; the
objects validate them (the config layer adds the field path to their messages).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .._errors import ParameterError
from ..models.robot import Robot
from ..registry import BOUNDARY, CONTROLLER
from . import _laws
from . import _step as S
from ._baselines import no_base
from .candidates import CandidateFamily
from .criteria import MeasuredCriterion, OracleCriterion, neutral_criterion
from .supervisors import Instantaneous, PreRouted, neutral_supervision

__all__ = [
    "Observation", "ControlOutput", "SwitchRecord", "ComputedTorque", "ClassicalSMC",
    "AdaptiveSMC", "HybridSMC", "BOUNDARIES", "sliding_variables",
]

BOUNDARIES = BOUNDARY.names


class Observation(NamedTuple):
    """What a controller sees at control sample k (t = k * period)."""

    k: int
    t: float
    q: np.ndarray
    dq: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    ddqd: np.ndarray
    theta_true: np.ndarray | None = None
    #: the torque measured as applied over the last period (a real arm's joint torques, or the
    #: simulated actuator's, ``sim.nonideal``); None: the controller's own last command
    tau_measured: np.ndarray | None = None


class SwitchRecord(NamedTuple):
    """One estimator reset: when, from which candidate to which (0 = initial controller),
    and the criterion values that decided it (scores are NaN where not used)."""

    t: float
    source: int
    target: int
    vdot: float
    v: float
    score_from: float
    score_to: float


class ControlOutput(NamedTuple):
    """The torque to hold and what the logger records for this sample."""

    tau: np.ndarray
    theta_hat: np.ndarray
    candidate: int
    e: np.ndarray
    s: np.ndarray
    switch: SwitchRecord | None = None


class Sliding(NamedTuple):
    e: np.ndarray
    de: np.ndarray
    s: np.ndarray
    dqr: np.ndarray
    ddqr: np.ndarray


def sliding_variables(obs: Observation, lam: np.ndarray) -> Sliding:
    """e, ė, S = ė + λe, q̇r = q̇d - λe, q̈r = q̈d - λė (Section II)."""
    n = obs.q.shape[0]
    out = [np.empty(n) for _ in range(5)]
    _laws.sliding_into(_f(obs.q), _f(obs.dq), _f(obs.qd), _f(obs.dqd), _f(obs.ddqd), _f(lam), *out)
    return Sliding(*out)


def _f(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def vector(x, size, name, what="joint") -> np.ndarray:
    """A scalar broadcast to ``size`` values, or exactly ``size`` values (ValueError naming ``name``)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.full(size, float(a))
    if a.shape != (size,):
        raise ParameterError(name, f"must be a scalar or {size} values, one per {what} (got shape {a.shape})")
    return a.copy()


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


class _Compiled(ABC):
    """The shared machinery of the built-in controllers: the parameter bundle per control
    period (cached) and the step through the compiled control sample."""

    @abstractmethod
    def _bundle(self, period: float) -> S.Params:
        """The controller's compiled parameter bundle for control period ``period``."""

    def params(self, period: float) -> S.Params:
        """The compiled parameter bundle for control period ``period`` (``control._step``)."""
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"the control period must be finite and > 0 (got {period})")
        cache = self.__dict__.setdefault("_params_cache", {})
        if period not in cache:
            cache[period] = _normalised(self._bundle(float(period)))
        return cache[period]

    def _robot_record(self):
        return self.model.compiled()

    def init(self, q0, dq0, period):
        """The state at t = 0 (theta_hat0, the initial controller, a fresh monitor)."""
        m = self.model
        q0, dq0 = _f(q0), _f(dq0)
        _check_joint_vector(q0, m.n, "q0")
        _check_joint_vector(dq0, m.n, "dq0")
        P = self.params(period)
        X = S.new_state(m.n, m.p, P)
        W = S.new_work(m.n, m.p)
        form = self._robot_record()
        if form is not None:
            S.start_py(form.record, form.workspace(), P, X, W, q0, dq0)
        else:
            if bool(S.needs_filters.py_func(P)):
                w1, w10 = m.momentum_regressor(q0, dq0)
                w2, w20 = m.bias_regressor(q0, dq0)
                W.w1[:], W.w10[:], W.w2[:], W.w20[:] = w1, w10, w2, w20
            S.init_state_py(P, X, W)
        return X

    def step(self, state, obs, period):
        """One control sample: the compiled ``control._step.decide`` on a copy of ``state``."""
        m = self.model
        P = self.params(period)
        X = S.copy_state(state)
        W = S.new_work(m.n, m.p)
        if obs.tau_measured is not None:  # what the measured criterion reads as applied (control._step contract 2)
            tm = _f(obs.tau_measured)
            _check_joint_vector(tm, m.n, "observation tau_measured")
            X.tau_prev[:] = tm
        q, dq, qd, dqd, ddqd = (_f(x) for x in (obs.q, obs.dq, obs.qd, obs.dqd, obs.ddqd))
        for name, val in (("q", q), ("dq", dq), ("qd", qd), ("dqd", dqd), ("ddqd", ddqd)):
            _check_joint_vector(val, m.n, f"observation {name}")
        truth = np.zeros(m.p) if obs.theta_true is None else _f(obs.theta_true)
        if truth.shape != (m.p,):
            raise ValueError(f"observation theta_true must have {m.p} values (got shape {truth.shape})")
        tau = np.empty(m.n)
        form = self._robot_record()
        if form is not None:
            rec = S.control_sample_py(form.record, form.workspace(), P, X, W, int(obs.k), q, dq, qd, dqd, ddqd,
                                      truth, tau)
        else:  # a Python robot supplies phase (b) from its methods (control._step contract 1)
            S.sliding_py(P, W, q, dq, qd, dqd, ddqd)
            y, y0 = m.affine_regressor(q, dq, W.dqr, W.ddqr)
            W.y[:], W.y0[:] = y, y0
            if bool(S.needs_filters.py_func(P)):
                w1, w10 = m.momentum_regressor(q, dq)
                w2, w20 = m.bias_regressor(q, dq)
                W.w1[:], W.w10[:], W.w2[:], W.w20[:] = w1, w10, w2, w20
            if bool(S.needs_instruments.py_func(P)):  # contract 2d: the same regressors at the reference
                W.z1[:], W.z2[:] = m.momentum_regressor(qd, dqd)[0], m.bias_regressor(qd, dqd)[0]
            if bool(S.needs_mass_at_s.py_func(P)):
                ws, ws0 = m.momentum_regressor(q, W.s)
                W.wsm[:], W.wsm0[:] = ws, ws0
            rec = S.decide_py(P, X, W, int(obs.k), truth, tau)
        switch = None
        if rec[0]:
            switch = SwitchRecord(float(obs.t), int(rec[1]), int(rec[2]), float(rec[3]), float(rec[4]),
                                  float(rec[5]), float(rec[6]))
        out = ControlOutput(tau, W.th_used.copy(), int(X.counters[0]), W.e.copy(), W.s.copy(), switch)
        return out, X


def _normalised(bundle):
    """Every array of a (nested) bundle as a fresh writable C-contiguous copy, every float a
    Python float: one numba type per bundle shape, so the engine compiles once."""
    if isinstance(bundle, tuple) and hasattr(bundle, "_fields"):
        return type(bundle)(*(_normalised(x) for x in bundle))
    if isinstance(bundle, np.ndarray):
        return np.array(bundle, dtype=np.int64 if bundle.dtype.kind in "iu" else np.float64, order="C", copy=True)
    if isinstance(bundle, (bool, np.bool_)):
        return bool(bundle)
    if isinstance(bundle, (int, np.integer)):
        return int(bundle)
    return float(bundle)


def _show(a):
    """A parameter's value for a message: a scalar when all entries agree."""
    a = np.asarray(a)
    return float(a.flat[0]) if a.size and np.all(a == a.flat[0]) else a.tolist()


def _check_joint_vector(x, n, name):
    if x.shape != (n,):
        raise ValueError(f"{name} must have {n} values, one per joint of the model (got shape {x.shape})")


@dataclass(frozen=True)
class _SMC(_Compiled):
    """Common gains and the law of eqs. (2)/(5)."""

    model: Robot
    lam: Any = 2.0
    kd: Any = 15.0
    k: Any = 15.0
    phi: Any = 0.7
    boundary: str = "sat"
    tau_max: Any = np.inf
    requires_plant_truth = False
    kind = "smc"

    def __post_init__(self):
        if not isinstance(self.model, Robot):
            raise TypeError(f"model must be an hsmc.Robot (got {type(self.model).__name__})")
        n = self.model.n
        for name in ("lam", "kd", "k", "phi", "tau_max"):
            object.__setattr__(self, name, _frozen(vector(getattr(self, name), n, name)))
        if self.boundary not in BOUNDARY:
            raise ParameterError("boundary", f"must be one of {', '.join(BOUNDARY.names)} (got {self.boundary!r})")
        for name in ("lam", "kd", "k", "phi"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ParameterError(name, f"must be finite (got {_show(getattr(self, name))})")
        for name in ("phi", "lam", "tau_max"):
            if np.any(getattr(self, name) <= 0) or np.any(np.isnan(getattr(self, name))):
                raise ParameterError(name, f"must be > 0 (got {_show(getattr(self, name))})")
        for name in ("k", "kd"):
            if np.any(getattr(self, name) < 0):
                raise ParameterError(name, f"must be >= 0 (got {_show(getattr(self, name))})")

    def _law(self, kind: str, gamma, lower, upper, delta, adapt=False) -> S.Law:
        return law_bundle(self, kind, self.boundary, gamma, lower, upper, delta, adapt)

    def law(self, y, theta_hat, s, k, phi, y0=None) -> np.ndarray:
        """Sat[Y theta_hat + y0 - Kd S - K sw(S/phi)] (``control._laws.smc_law_into``)."""
        tau = np.empty(self.model.n)
        y0 = np.zeros(self.model.n) if y0 is None else _f(y0)
        _laws.smc_law_into(_f(y), y0, _f(theta_hat), _f(s), self.kd, _f(k), _f(phi), BOUNDARY.code(self.boundary),
                           self.tau_max, tau)
        return tau


def friction_layout(model) -> tuple:
    """(first friction entry of theta, viscous, Coulomb, eps) of a model with friction
    (``models.friction_model.JointFrictionModel``; ``control._step`` contract 1b), else (p,
    False, False, 1.0): no friction columns."""
    lay = getattr(model, "friction_layout", None)
    if lay is None:
        return int(model.p), False, False, 1.0
    return int(lay[0]), bool(lay[1]), bool(lay[2]), float(lay[3])


def law_bundle(ctrl, kind: str, boundary: str, gamma, lower, upper, delta, adapt=False) -> S.Law:
    """The ``control._step.Law`` of controller ``ctrl`` (its model, lam, kd, tau_max) for law
    ``kind``: the built-ins' and the baselines' (``control._baseline.Baseline.bundle_of``)."""
    gamma = _f(gamma)
    at, viscous, coulomb, eps = friction_layout(ctrl.model)
    return S.Law(CONTROLLER.code(kind), BOUNDARY.code(boundary), ctrl.lam, ctrl.kd, ctrl.tau_max, gamma, _f(lower),
                 _f(upper), _f(delta), bool(adapt), bool(np.any(gamma > 0)), at, viscous, coulomb, eps)


def table_bundle(theta, k, phi) -> S.Table:
    """A ``control._step.Table`` from rows (or one row) of theta, K, phi."""
    return S.Table(_f(np.atleast_2d(theta)), _f(np.atleast_2d(k)), _f(np.atleast_2d(phi)))


@dataclass(frozen=True)
class ComputedTorque(_SMC):
    """SIMULATION ONLY: the paper's feedback-linearising regulator with known theta,
    tau = M q̈r + C q̇r + g - Kd S - K S/phi (Section II.A): theta_hat = the plant's theta."""

    boundary: str = "linear"
    requires_plant_truth = True
    kind = "computed_torque"

    def _bundle(self, period):
        p = self.model.p
        return S.Params(self._law("computed_torque", np.zeros(p), np.full(p, -np.inf), np.full(p, np.inf), np.ones(p)),
                        table_bundle(np.zeros(p), self.k, self.phi), neutral_supervision(),
                        neutral_criterion(p), period, no_base(self.model.n))


@dataclass(frozen=True)
class AdaptiveSMC(_SMC):
    """Adaptive SMC of Section II: tau = Y theta_hat - Kd S - K sat(S/phi),
    d(theta_hat)/dt = Proj(theta_hat, -Gamma Y^T S), theta_hat kept in
    Omega_delta = [lower - delta, upper + delta].  ``gamma = 0`` freezes theta_hat
    (then it is the classical SMC of eq. 2 with a fixed estimate)."""

    gamma: Any = 10.0
    theta_hat0: Any = 0.0
    lower: Any = -10.0
    upper: Any = 10.0
    delta: Any = 0.5
    kind = "adaptive_smc"

    def __post_init__(self):
        super().__post_init__()
        p = self.model.p
        for name in ("gamma", "theta_hat0", "lower", "upper", "delta"):
            object.__setattr__(self, name, _frozen(vector(getattr(self, name), p, name, "parameter")))
        for name in ("gamma", "theta_hat0", "delta"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ParameterError(name, f"must be finite (got {_show(getattr(self, name))})")
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)):
            raise ParameterError("lower", "Omega = [lower, upper] must not be NaN")
        if np.any(self.lower > self.upper):
            raise ParameterError("lower", f"Omega = [lower, upper] needs lower <= upper (got lower "
                                          f"{_show(self.lower)}, upper {_show(self.upper)})")
        if np.any(self.delta <= 0):
            raise ParameterError("delta", f"must be > 0 (got {_show(self.delta)})")
        if np.any(self.gamma < 0):
            raise ParameterError("gamma", f"must be >= 0 (got {_show(self.gamma)})")
        if np.any(self.theta_hat0 < self.lower - self.delta) or np.any(self.theta_hat0 > self.upper + self.delta):
            raise ParameterError("theta_hat0", "must lie in Omega_delta = [lower - delta, upper + delta]")

    def _bundle(self, period):
        return S.Params(self._law("adaptive_smc", self.gamma, self.lower, self.upper, self.delta),
                        table_bundle(self.theta_hat0, self.k, self.phi), neutral_supervision(),
                        neutral_criterion(self.model.p), period, no_base(self.model.n))

    def adapt(self, theta_hat, y, s, period) -> np.ndarray:
        """theta_hat after one period of the projected law with Psi = -Y^T S held."""
        nxt = np.array(theta_hat, dtype=np.float64)
        if np.any(self.gamma > 0):
            rate = np.empty(nxt.size)
            _laws.adaptation_rate_into(_f(y), _f(s), self.gamma, rate)
            _laws.projection_flow_inplace(nxt, rate, self.lower, self.upper, self.delta, float(period))
        return nxt


def ClassicalSMC(model: Robot, *, theta_hat=0.0, **gains) -> AdaptiveSMC:
    """Classical SMC of eq. (2) with a fixed estimate theta_hat (boundary 'sat' or 'sign');
    no adaptation, so no Omega constrains theta_hat (as ``kind = "smc"`` in configs)."""
    gains.setdefault("lower", -np.inf)
    gains.setdefault("upper", np.inf)
    return AdaptiveSMC(model, gamma=0.0, theta_hat0=theta_hat, **gains)


@dataclass(frozen=True)
class HybridSMC(_Compiled):
    """Multi-model hybrid SMC (Section III): adaptive SMC whose estimate a supervisor
    resets to candidate models theta_i, each with its own K_i and phi_i (eq. 5).

    ``base`` is the initial controller (theta_hat0, K, phi, Gamma, Omega, delta; index 0);
    ``adapt=False`` gives fixed candidate controllers (theta_hat = theta_i, no learning
    once a candidate is in the loop; the initial controller keeps ``base.gamma``).
    ``supervisor`` is :class:`PreRouted` (Algorithm 1) or :class:`Instantaneous`
    (Algorithm 2), ``criterion`` :class:`OracleCriterion` or :class:`MeasuredCriterion`:
    the hybrid logic is compiled once (``control._step``) for these; a new switching logic
    is a new controller (docs/architecture.md).
    """

    base: AdaptiveSMC
    candidates: CandidateFamily
    supervisor: Any
    criterion: Any
    adapt: bool = True
    # (N+1) x p / x n tables: row 0 is the initial controller, rows 1..N the candidates
    thetas: np.ndarray = field(init=False, repr=False)
    k_table: np.ndarray = field(init=False, repr=False)
    phi_table: np.ndarray = field(init=False, repr=False)
    kind = "hybrid"

    def __post_init__(self):
        b = self.base
        if type(b) is not AdaptiveSMC:
            raise TypeError(f"base must be an hsmc.AdaptiveSMC (got {type(b).__name__})")
        if not isinstance(self.candidates, CandidateFamily):
            raise TypeError(f"candidates must be an hsmc.CandidateFamily (got {type(self.candidates).__name__})")
        if not isinstance(self.supervisor, (PreRouted, Instantaneous)):
            raise TypeError(f"supervisor must be hsmc.PreRouted or hsmc.Instantaneous "
                            f"(got {type(self.supervisor).__name__})")
        if not isinstance(self.criterion, (OracleCriterion, MeasuredCriterion)):
            raise TypeError(f"criterion must be hsmc.OracleCriterion or hsmc.MeasuredCriterion "
                            f"(got {type(self.criterion).__name__})")
        n, p = b.model.n, b.model.p
        if self.candidates.thetas.shape[1] != p:
            raise ValueError(f"the candidate family has {self.candidates.thetas.shape[1]} parameters per candidate, "
                             f"the model {p}")
        if self.candidates.k.shape[1] != n:
            raise ValueError(f"the candidate family has gains for {self.candidates.k.shape[1]} joints, the model {n}")
        self.criterion.check_size(p)
        if (getattr(self.criterion, "instruments", "none") != "none"
                and getattr(self.supervisor, "detect_forgetting", 0.0) > 0):
            raise ParameterError("criterion.instruments", "change detection (supervisor.detect_forgetting > 0) "
                                 "compares least-squares residuals; not with instruments (detect_forgetting = 0)")
        # a reset puts theta_hat at theta_i, so every candidate must lie in Omega_delta
        th = self.candidates.thetas
        out = np.any(th < b.lower - b.delta - 1e-12, axis=1) | np.any(th > b.upper + b.delta + 1e-12, axis=1)
        if np.any(out):
            i = int(np.argmax(out)) + 1
            raise ParameterError("candidates", f"every candidate must lie in Omega_delta = [lower - delta, upper + delta]"
                                               f" of the base controller (candidate {i} = {th[i - 1].tolist()} does not)")
        object.__setattr__(self, "thetas", _frozen(np.vstack([b.theta_hat0, self.candidates.thetas])))
        object.__setattr__(self, "k_table", _frozen(np.vstack([b.k, self.candidates.k])))
        object.__setattr__(self, "phi_table", _frozen(np.vstack([b.phi, self.candidates.phi])))

    @property
    def requires_plant_truth(self) -> bool:
        return bool(self.criterion.requires_plant_truth)

    @property
    def model(self) -> Robot:
        return self.base.model

    def _bundle(self, period):
        b = self.base
        law = b._law("hybrid", b.gamma, b.lower, b.upper, b.delta, self.adapt)
        table = S.Table(self.thetas, self.k_table, self.phi_table)
        return S.Params(law, table, self.supervisor.bundle(period, len(self.candidates)),
                        self.criterion.bundle(period, b), period, no_base(self.model.n))


__all__ += ["vector"]
