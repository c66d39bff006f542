"""Composite adaptive control (Slotine & Li 1989, Automatica 25(4)): a baseline.

Contract (docs/method.md, "Baselines"):

1. The law is adaptive SMC's, tau = Sat[Y theta_hat + y0 - Kd S - K sw(S/phi)].
2. The adaptation is driven by the tracking error and by the prediction error of the
   filtered torque, e = Yf theta_hat + yf0 - tau_f (the measured criterion's filters,
   ``control._baseline.filter_update``: no acceleration):
   d(theta_hat)/dt = Proj(-P (Y^T S + w Yf^T e)), w = ``prediction_weight``.
3. The gain P(t) follows bounded-gain forgetting: d(P^-1)/dt = -l(t) P^-1 + w Yf^T Yf,
   l(t) = l0 (1 - |P|_2 / k0), from P(0) = diag(gamma), with k0 = ``gain_bound``
   (None: |P(0)|_2, so P never grows beyond its start).
4. Sampled: with S, Y, Yf, tau_f and P held over the period, the unconstrained flow of 2
   is linear in theta_hat and solved exactly (in the eigenbasis of P^(1/2) Yf^T Yf P^(1/2)); its displacement,
   as a held rate, goes through the smooth projection (``_laws.projection_flow_inplace``),
   so theta_hat stays in Omega_delta.  P^-1 is advanced exactly for l and Yf held.
   The projection acts per component on the composite rate: Section 3's inequality holds
   as stated for a diagonal P (always for p = 1).
5. From the second sample on (the filters need one period of torque); before, tracking only.
6. The state is a NamedTuple of fresh arrays; the compiled sample is ``control._baselines._sample_composite``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .._errors import ParameterError
from ._baseline import (AdaptiveBaseline, FilterState, affine_flow, applied_torque, filter_coefficients,
                        filter_start, filter_update)

__all__ = ["CompositeAdaptive"]


class _State(NamedTuple):
    k: int
    filters: FilterState
    tau_prev: np.ndarray
    theta: np.ndarray
    p_inv: np.ndarray  # P^-1, p x p


@dataclass(frozen=True)
class CompositeAdaptive(AdaptiveBaseline):
    """Contract 1-4; gamma is P(0)'s diagonal."""

    filter_bandwidth: float = 20.0
    prediction_weight: float = 1.0
    forgetting: float = 1.0
    gain_bound: Any = None
    kind = "composite_adaptive"

    def __post_init__(self):
        super().__post_init__()
        self.check_robust_gains()
        self.check_adaptation()
        for name, strict in (("filter_bandwidth", True), ("prediction_weight", False), ("forgetting", False)):
            v = float(getattr(self, name))
            if not np.isfinite(v) or (v <= 0 if strict else v < 0):
                raise ParameterError(name, f"must be finite and {'>' if strict else '>='} 0 (got {v!r})")
        p0 = float(np.max(self.gamma))
        bound = p0 if self.gain_bound is None else float(self.gain_bound)
        if not (np.isfinite(bound) and bound >= p0 * (1 - 1e-12)):
            raise ParameterError("gain_bound", f"must be finite and >= |P(0)| = max(gamma) = {p0:g} (got {bound!r})")
        object.__setattr__(self, "gain_bound", bound)

    def _coefficients(self, period):
        return filter_coefficients(self.filter_bandwidth, period)

    def _bundle(self, period):
        base = {"weight": self.prediction_weight, "forgetting": self.forgetting, "gain_bound": self.gain_bound}
        return self.bundle_of(period, self.theta_hat0, self.k, self.phi, self.gamma, self.boundary, base,
                              filters=self.coefficients(period))

    def _start(self, q0, dq0, period):
        return _State(0, filter_start(self.model, q0, dq0), np.zeros(self.model.n), self.theta_hat0.copy(),
                      np.diag(1.0 / self.gamma))

    def _advance(self, st, obs, sl, period):
        y, y0 = self.regressor(obs, sl)
        x = sl.s / self.phi
        sw = np.sign(x) if self.boundary == "sign" else np.clip(x, -1.0, 1.0)
        tau = self.saturate(y @ st.theta + y0 - self.kd * sl.s - self.k * sw)
        filters, p_inv = st.filters, st.p_inv
        P = np.linalg.inv(p_inv)
        info = np.zeros((self.model.p, self.model.p))
        c = -P @ (y.T @ sl.s)
        if st.k > 0:
            filters, yf, yf0, tauf = filter_update(self.model, st.filters, obs.q, obs.dq, applied_torque(obs, st.tau_prev),
                                                    self.coefficients(period))
            w = self.prediction_weight
            info = w * (yf.T @ yf)
            c = c - w * P @ (yf.T @ (yf0 - tauf))
            p_inv = self._gain_update(p_inv, P, info, period)
        theta = affine_flow(st.theta, P, info, c, period, self.lower, self.upper, self.delta)
        return self.output(tau, st.theta, sl), _State(st.k + 1, filters, tau.copy(), theta, p_inv)

    def _gain_update(self, p_inv, P, info, period) -> np.ndarray:
        """P^-1 after the period: d(P^-1)/dt = -l P^-1 + info with l = l0 (1 - |P|/k0) held (contract 3)."""
        lam = max(0.0, self.forgetting * (1.0 - float(np.linalg.norm(P, 2)) / self.gain_bound))
        if lam * period < 1e-12:
            new = p_inv + period * info
        else:
            decay = np.exp(-lam * period)
            new = decay * p_inv + (1.0 - decay) / lam * info
        return 0.5 * (new + new.T)
