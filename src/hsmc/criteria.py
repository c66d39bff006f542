"""Resetting criteria: what the supervisor knows about how well a model fits the plant.

A criterion answers two questions at each control sample (docs/method.md):

1. ``lyapunov``: dV/dt and V of V = S^T M S / 2 (eq. 3) for the controller in the loop,
   which the supervisor's resetting inequality dV/dt + sigma V <= 0 tests;
2. ``score``: how badly a model theta explains the plant (lower is better), which
   Algorithm 2 minimises over the candidates ("the model that best approximates").

Contract (pure functions; state in, state out):

* ``init(model, q0, dq0, period) -> state``;
* ``update(state, model, q, dq, tau_prev, period) -> state``, once per sample, before
  any decision, with ``tau_prev`` the torque applied over the last period;
* ``lyapunov(state, model, q, s, tau, y, theta_hat, theta_true) -> (vdot, v)``;
* ``score(state, theta, theta_true) -> float`` and ``best(state, thetas, theta_true)
  -> (index, score)`` over rows 1..N of ``thetas`` (row 0 is the initial controller).

``theta_true`` is the plant's parameter vector: the simulator passes it only to
components with ``requires_plant_truth = True`` (else None).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels as K

__all__ = ["OracleCriterion", "MeasuredCriterion", "MonitorState"]


@dataclass(frozen=True)
class OracleCriterion:
    """SIMULATION ONLY: uses the simulated plant's true theta.

    dV/dt = S^T (tau - Y theta) exactly (eq. 3 along the plant) and the exact distance
    (theta_i - theta)^T Gamma^-1 (theta_i - theta) of each model to the plant (the
    parameter part of the composite Lyapunov function).  It reproduces the paper's
    idealised evaluation; no real controller can run it.
    """

    weight: tuple | None = None  # diag(Gamma^-1); None: identity (the same ranking as any uniform Gamma)
    requires_plant_truth = True
    kind = "oracle"

    def init(self, model, q0, dq0, period):
        return None

    def update(self, state, model, q, dq, tau_prev, period):
        return None

    def lyapunov(self, state, model, q, s, tau, y, theta_hat, theta_true):
        m = model.mass_matrix(q, theta_true)
        return K.lyapunov_rate(s, tau, y, theta_true), 0.5 * K.quad_form(m, s)

    def _w(self, p):
        return np.ones(p) if self.weight is None else np.asarray(self.weight, float)

    def score(self, state, theta, theta_true):
        return K.weighted_distance(np.asarray(theta, float), theta_true, self._w(theta_true.size))

    def best(self, state, thetas, theta_true):
        i, v = K.best_candidate_distance(thetas, theta_true, self._w(theta_true.size))
        return int(i), float(v)


@dataclass(frozen=True)
class MonitorState:
    """State of the measured monitor (all float64 arrays; see ``_kernels.monitor_update``)."""

    w1f: np.ndarray
    w2f: np.ndarray
    tauf: np.ndarray
    w1p: np.ndarray
    w2p: np.ndarray
    rmat: np.ndarray
    bvec: np.ndarray
    cval: np.ndarray


@dataclass(frozen=True)
class MeasuredCriterion:
    """Uses only q, q̇, the applied torque and the reference: runnable on hardware.

    Monitoring signal: each model's exponentially forgotten filtered torque-prediction
    error J(theta) = int e^{-rho (t-s)} |tau_f - Yf theta|^2 ds, with Yf from first-order
    filters (bandwidth ``filter_bandwidth``) of the momentum and bias regressors, so
    no joint acceleration is needed; J is quadratic in theta (moments R, b, c).
    Lyapunov trigger: dV/dt and V of eq. (3) with the plant replaced by the data's
    regularised least-squares model theta_est = (R + mu I)^-1 (b + mu theta_hat), clipped
    to Omega, so with no evidence it falls back to the estimate in the loop.
    """

    lower: tuple
    upper: tuple
    filter_bandwidth: float = 20.0
    forgetting: float = 1.0
    regularization: float = 1e-2
    requires_plant_truth = False
    kind = "measured"

    def coefficients(self, period):
        alpha, g0, g1 = K.foh_coefficients(self.filter_bandwidth, period)
        return alpha, g0, g1, float(np.exp(-self.forgetting * period))

    def init(self, model, q0, dq0, period):
        n, p = model.n, model.p
        w1, w2 = model.filter_regressors(np.asarray(q0, float), np.asarray(dq0, float))
        st = MonitorState(np.empty((n, p)), np.empty((n, p)), np.empty(n), np.empty((n, p)),
                          np.empty((n, p)), np.empty((p, p)), np.empty(p), np.empty(1))
        K.monitor_init(w1, st.w1f, st.w2f, st.tauf, st.w1p, st.w2p, w2, st.rmat, st.bvec, st.cval)
        return st

    def update(self, state, model, q, dq, tau_prev, period):
        alpha, g0, g1, beta = self.coefficients(period)
        w1, w2 = model.filter_regressors(q, dq)
        new = MonitorState(*(np.array(getattr(state, f)) for f in state.__dataclass_fields__))
        yf = np.empty_like(w1)
        K.monitor_update(w1, w2, np.asarray(tau_prev, float), self.filter_bandwidth, alpha, g0, g1, beta,
                         period, new.w1f, new.w2f, new.tauf, new.w1p, new.w2p, yf, new.rmat, new.bvec, new.cval)
        return new

    def estimate(self, state, theta_hat):
        """theta_est, the plant as the monitor's data see it (``_kernels.regularized_estimate_into``)."""
        p = state.bvec.size
        out = np.empty(p)
        K.regularized_estimate_into(state.rmat, state.bvec, self.regularization, np.asarray(theta_hat, float),
                                    np.asarray(self.lower, float), np.asarray(self.upper, float),
                                    np.empty((p, p)), np.empty((p, p)), np.empty(p), out)
        return out

    def lyapunov(self, state, model, q, s, tau, y, theta_hat, theta_true):
        th = self.estimate(state, theta_hat)
        m = model.mass_matrix(q, th)
        return K.lyapunov_rate(s, tau, y, th), 0.5 * K.quad_form(m, s)

    def score(self, state, theta, theta_true):
        return K.quadratic_cost(np.asarray(theta, float), state.rmat, state.bvec)

    def best(self, state, thetas, theta_true):
        i, v = K.best_candidate_quadratic(thetas, state.rmat, state.bvec)
        return int(i), float(v)
