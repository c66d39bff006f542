"""Super-twisting sliding mode control (Levant 1993; Moreno & Osorio 2012): a baseline.

Contract (docs/method.md, "Baselines"):

1. Per joint, tau = Sat[Y(q, q̇, q̇r, q̈r) theta_hat + y0 - Kd S - k1 |S|^(1/2) sgn(S) + v],
   v̇ = -k2 sgn(S), with the nominal model theta_hat fixed: the discontinuity of the
   classical law (eq. 2) moves into v̇, so the torque is continuous in time.
2. Sampled: S_k is held over the period, so v is integrated exactly for it,
   v_{k+1} = v_k - k2 T sgn(S_k), and kept within +-tau_max (no wind-up past the torque
   limit; none without a limit).  v(0) = 0.
3. Default gains from the shared K and phi (``SuperTwisting.default_gains``):
   k1 = K / sqrt(phi) (the |S|^(1/2) term equals the boundary-layer SMC's K at |S| = phi),
   k2 = lam K (v can build up the whole budget K within 1/lam, the sliding surface's time
   constant).  A heuristic rule, stated, not a convergence proof for a given plant.
4. The state is v (a fresh array per sample); its compiled sample is ``control._baselines._sample_st``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ParameterError
from ._baseline import Baseline, check_positive

__all__ = ["SuperTwisting"]


@dataclass(frozen=True)
class SuperTwisting(Baseline):
    """Contract 1: k1 (N m (s/rad)^(1/2)), k2 (N m / s), per joint; theta_hat the nominal model."""

    k1: Any = None
    k2: Any = None
    theta_hat: Any = 0.0
    k: Any = 15.0
    phi: Any = 0.7
    kind = "super_twisting"

    def __post_init__(self):
        super().__post_init__()
        self.check_robust_gains(boundary=False)
        d1, d2 = self.default_gains(self.k, self.phi, self.lam)
        for name, default in (("k1", d1), ("k2", d2)):
            val = default if getattr(self, name) is None else getattr(self, name)
            object.__setattr__(self, name, self.joints(val, name))
        check_positive(self, ("k1", "k2"), strict=False)
        object.__setattr__(self, "theta_hat", self.parameters(self.theta_hat, "theta_hat"))
        if not np.all(np.isfinite(self.theta_hat)):
            raise ParameterError("theta_hat", f"must be finite (got {self.theta_hat.tolist()})")

    @staticmethod
    def default_gains(k, phi, lam):
        """(k1, k2) = (K / sqrt(phi), lam K) (contract 3)."""
        k, phi, lam = (np.asarray(x, float) for x in (k, phi, lam))
        return k / np.sqrt(phi), lam * k

    def _start(self, q0, dq0, period):
        return np.zeros(self.model.n)

    def _bundle(self, period):
        return self.bundle_of(period, self.theta_hat, self.k, self.phi, base={"k1": self.k1, "k2": self.k2})

    def _advance(self, v, obs, sl, period):
        y, y0 = self.regressor(obs, sl)
        s = sl.s
        u = y @ self.theta_hat + y0 - self.kd * s - self.k1 * np.sqrt(np.abs(s)) * np.sign(s) + v
        tau = self.saturate(u)
        v_next = np.clip(v - self.k2 * period * np.sign(s), -self.tau_max, self.tau_max)
        return self.output(tau, self.theta_hat, sl), v_next
