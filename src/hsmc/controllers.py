"""Controllers: sampled-data sliding mode laws with explicit state.

Contract of a controller (the simulator relies on nothing else):

1. ``requires_plant_truth``: True only for simulation-only laws (known theta, oracle);
   the simulator then fills ``Observation.theta_true``, else it is None.
2. ``init(q0, dq0, period) -> state``: the state at t = 0, a frozen value.
3. ``step(state, obs, period) -> (ControlOutput, state)``: pure; called once per control
   sample with the plant measured at t_k; the returned torque is held over
   [t_k, t_k + period) (zero-order hold).  Continuous controller states (theta_hat) are
   advanced over that period exactly for the held inputs
   (``_kernels.projection_flow_inplace``).

All laws share eq. (2)/(5): tau = Sat[Y(q, q̇, q̇r, q̈r) theta_hat - Kd S - K sw(S/phi)] with
S = ė + λe, q̇r = q̇d - λe, q̈r = q̈d - λė; they differ in where theta_hat comes from.
Gains are scalars or per-joint vectors; Gamma is a scalar or per-parameter vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from . import _kernels as K
from .candidates import CandidateFamily
from .robots import Robot

__all__ = [
    "Observation", "ControlOutput", "SwitchRecord", "ComputedTorque", "ClassicalSMC",
    "AdaptiveSMC", "HybridSMC", "BOUNDARIES",
]

BOUNDARIES = {"sign": K.BOUNDARY_SIGN, "sat": K.BOUNDARY_SAT, "linear": K.BOUNDARY_LINEAR}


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
    K.sliding_into(obs.q, obs.dq, obs.qd, obs.dqd, obs.ddqd, lam, *out)
    return Sliding(*out)


def _vec(x, n, name) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or {n} values (got shape {a.shape})")
    return a.copy()


@dataclass(frozen=True)
class _SMC:
    """Common gains and the law of eqs. (2)/(5)."""

    model: Robot
    lam: Any = 2.0
    kd: Any = 15.0
    k: Any = 15.0
    phi: Any = 0.7
    boundary: str = "sat"
    tau_max: Any = np.inf
    requires_plant_truth = False

    def __post_init__(self):
        n = self.model.n
        for name in ("lam", "kd", "k", "phi", "tau_max"):
            object.__setattr__(self, name, _vec(getattr(self, name), n, name))
        if self.boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {sorted(BOUNDARIES)}")
        for name in ("lam", "kd", "k", "phi"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be finite")
        if np.any(self.phi <= 0) or np.any(self.lam <= 0) or np.any(self.tau_max <= 0):
            raise ValueError("phi, lam and tau_max must be > 0")
        if np.any(self.k < 0) or np.any(self.kd < 0):
            raise ValueError("k and kd must be >= 0")

    def law(self, y, theta_hat, s, k, phi) -> np.ndarray:
        """Sat[Y theta_hat - Kd S - K sw(S/phi)] (``_kernels.smc_law_into``)."""
        tau = np.empty(self.model.n)
        K.smc_law_into(y, theta_hat, s, self.kd, k, phi, BOUNDARIES[self.boundary], self.tau_max, tau)
        return tau


@dataclass(frozen=True)
class ComputedTorque(_SMC):
    """SIMULATION ONLY: the paper's feedback-linearising regulator with known theta,
    tau = M q̈r + C q̇r + g - Kd S - K S/phi (Section II.A): theta_hat = the plant's theta."""

    boundary: str = "linear"
    requires_plant_truth = True

    def init(self, q0, dq0, period):
        """No state: the law is static."""
        return None

    def step(self, state, obs, period):
        """The torque for sample ``obs`` with theta_hat = the plant's theta (contract: module docstring)."""
        sv = sliding_variables(obs, self.lam)
        y = self.model.regressor(obs.q, obs.dq, sv.dqr, sv.ddqr)
        tau = self.law(y, obs.theta_true, sv.s, self.k, self.phi)
        return ControlOutput(tau, np.array(obs.theta_true), 0, sv.e, sv.s), state


@dataclass(frozen=True)
class AdaptiveState:
    theta_hat: np.ndarray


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

    def __post_init__(self):
        super().__post_init__()
        p = self.model.p
        for name in ("gamma", "theta_hat0", "lower", "upper", "delta"):
            object.__setattr__(self, name, _vec(getattr(self, name), p, name))
        if np.any(np.isnan(self.lower)) or np.any(np.isnan(self.upper)) or not (
                np.all(np.isfinite(self.gamma)) and np.all(np.isfinite(self.theta_hat0)) and np.all(np.isfinite(self.delta))):
            raise ValueError("gamma, theta_hat0, delta must be finite and Omega not NaN")
        if np.any(self.lower > self.upper):
            raise ValueError("Omega needs lower <= upper")
        if np.any(self.delta <= 0) or np.any(self.gamma < 0):
            raise ValueError("delta must be > 0 and gamma >= 0")
        if np.any(self.theta_hat0 < self.lower - self.delta) or np.any(self.theta_hat0 > self.upper + self.delta):
            raise ValueError("theta_hat0 must lie in Omega_delta")

    def init(self, q0, dq0, period):
        """theta_hat(0) = theta_hat0."""
        return AdaptiveState(self.theta_hat0.copy())

    def adapt(self, theta_hat, y, s, period) -> np.ndarray:
        """theta_hat after one period of the projected law with Psi = -Y^T S held."""
        nxt = np.array(theta_hat, dtype=np.float64)
        if np.any(self.gamma > 0):
            rate = np.empty(nxt.size)
            K.adaptation_rate_into(y, s, self.gamma, rate)
            K.projection_flow_inplace(nxt, rate, self.lower, self.upper, self.delta, period)
        return nxt

    def step(self, state, obs, period):
        """tau of eq. (2)/(5) with the current estimate; the state advanced by one period."""
        sv = sliding_variables(obs, self.lam)
        y = self.model.regressor(obs.q, obs.dq, sv.dqr, sv.ddqr)
        tau = self.law(y, state.theta_hat, sv.s, self.k, self.phi)
        out = ControlOutput(tau, state.theta_hat.copy(), 0, sv.e, sv.s)
        return out, AdaptiveState(self.adapt(state.theta_hat, y, sv.s, period))


def ClassicalSMC(model: Robot, *, theta_hat=0.0, **gains) -> AdaptiveSMC:
    """Classical SMC of eq. (2) with a fixed estimate theta_hat (boundary 'sat' or 'sign');
    no adaptation, so no Omega constrains theta_hat (as ``kind = "smc"`` in configs)."""
    gains.setdefault("lower", -np.inf)
    gains.setdefault("upper", np.inf)
    return AdaptiveSMC(model, gamma=0.0, theta_hat0=theta_hat, **gains)


@dataclass(frozen=True)
class HybridState:
    theta_hat: np.ndarray
    index: int  # candidate in the loop, 1-based; 0 = the initial (classical adaptive) controller
    last_decision: int  # control step at which the current dwell started
    tau_prev: np.ndarray
    monitor: Any
    n_switches: int = 0


@dataclass(frozen=True)
class HybridSMC:
    """Multi-model hybrid SMC (Section III): adaptive SMC whose estimate a supervisor
    resets to candidate models theta_i, each with its own K_i and phi_i (eq. 5).

    ``base`` is the initial controller (theta_hat0, K, phi, Gamma, Omega, delta; index 0);
    ``adapt=False`` gives fixed candidate controllers (theta_hat = theta_i, no learning
    once a candidate is in the loop; the initial controller keeps ``base.gamma``).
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

    def __post_init__(self):
        b = self.base
        if self.candidates.thetas.shape[1] != b.model.p or self.candidates.k.shape[1] != b.model.n:
            raise ValueError("candidate family does not match the model's p parameters and n joints")
        p = b.model.p
        for name in ("weight", "lower", "upper"):
            val = getattr(self.criterion, name, None)
            if val is not None and np.size(val) != p:
                raise ValueError(f"criterion {name} must have {p} values, one per parameter (got {np.size(val)})")
        object.__setattr__(self, "thetas", np.vstack([b.theta_hat0, self.candidates.thetas]))
        object.__setattr__(self, "k_table", np.vstack([b.k, self.candidates.k]))
        object.__setattr__(self, "phi_table", np.vstack([b.phi, self.candidates.phi]))

    @property
    def requires_plant_truth(self) -> bool:
        return bool(self.criterion.requires_plant_truth)

    @property
    def model(self) -> Robot:
        return self.base.model

    def init(self, q0, dq0, period):
        """The initial controller (index 0) with theta_hat0, no dwell elapsed, fresh monitor."""
        mon = self.criterion.init(self.model, q0, dq0, period)
        return HybridState(self.base.theta_hat0.copy(), 0, 0, np.zeros(self.model.n), mon)

    def step(self, state, obs, period):
        """One sample of Section III: monitor update, law, resetting check (after the dwell,
        outside the dead zone), possible reset, adaptation over the period."""
        b, m = self.base, self.model
        sv = sliding_variables(obs, b.lam)
        y = m.regressor(obs.q, obs.dq, sv.dqr, sv.ddqr)
        mon = state.monitor
        if obs.k > 0:
            mon = self.criterion.update(mon, m, obs.q, obs.dq, state.tau_prev, period)
        i, theta_hat = state.index, state.theta_hat
        tau = b.law(y, theta_hat, sv.s, self.k_table[i], self.phi_table[i])
        switch, last, n_sw = None, state.last_decision, state.n_switches
        if self.supervisor.due(obs.k, last, sv.s, period):
            # Which law the inequality judges (supervisor.judge, docs/method.md): the
            # torque actually applied ("estimate"), or candidate i's own law tau^i(theta_i)
            # of eq. (5) whatever the estimate has adapted to since ("candidate").  The
            # initial controller (i = 0) is always judged by its estimate.
            tau_i = tau
            if i > 0 and self.supervisor.judge == "candidate":
                tau_i = b.law(y, self.thetas[i], sv.s, self.k_table[i], self.phi_table[i])
            vdot, v = self.criterion.lyapunov(mon, m, obs.q, sv.s, tau_i, y, theta_hat, obs.theta_true)
            if self.supervisor.violated(vdot, v):
                last = obs.k
                target, sc_from, sc_to = self.supervisor.choose(
                    i, self.criterion, mon, theta_hat, self.thetas, obs.theta_true, n_sw)
                if target is not None:
                    switch = SwitchRecord(obs.t, i, target, vdot, v, sc_from, sc_to)
                    n_sw += 1
                    i, theta_hat = target, self.thetas[target].copy()
                    tau = b.law(y, theta_hat, sv.s, self.k_table[i], self.phi_table[i])
        nxt = b.adapt(theta_hat, y, sv.s, period) if self.adapt or i == 0 else theta_hat.copy()
        out = ControlOutput(tau, theta_hat.copy(), i, sv.e, sv.s, switch)
        return out, HybridState(nxt, i, last, tau.copy(), mon, n_sw)


__all__ += ["sliding_variables", "AdaptiveState", "HybridState"]
