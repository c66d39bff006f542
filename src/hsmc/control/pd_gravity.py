"""PD plus gravity compensation with the nominal model (Takegaki & Arimoto 1981): a baseline.

Contract (docs/method.md, "Baselines"):

1. tau = Sat[g(q; theta_hat) - Kp e - Kd ė] with e = q - q_d, Kp = lam Kd, so that
   tau = Sat[g(q; theta_hat) - Kd S] with the shared S = ė + lam e; theta_hat is the
   nominal model (fixed, ``theta_hat``); g(q; theta) + its known part is
   ``Robot.affine_regressor(q, 0, 0, 0)``.
2. No feedforward of the reference: for a constant q_d and the true model the closed loop
   has its equilibrium at e = 0; with a wrong model at Kp e = g(q; theta_hat) - g(q; theta).
3. Stateless: the state is the empty tuple (); its compiled sample is ``control._baselines._sample_pd``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._baseline import Baseline

__all__ = ["PDGravity"]


@dataclass(frozen=True)
class PDGravity(Baseline):
    """tau = Sat[g(q; theta_hat) - lam Kd e - Kd ė] (contract 1)."""

    theta_hat: Any = 0.0
    kind = "pd_gravity"

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "theta_hat", self.parameters(self.theta_hat, "theta_hat"))
        if not np.all(np.isfinite(self.theta_hat)):
            raise ValueError("theta_hat must be finite")

    @property
    def kp(self) -> np.ndarray:
        """Kp = lam Kd (contract 1)."""
        return self.lam * self.kd

    def gravity(self, q) -> np.ndarray:
        """g(q; theta_hat) with the known part: (Y theta_hat + y0)(q, 0, 0, 0)."""
        z = np.zeros(self.model.n)
        y, y0 = self.model.affine_regressor(np.asarray(q, float), z, z, z)
        return np.asarray(y, float) @ self.theta_hat + np.asarray(y0, float)

    def _start(self, q0, dq0, period):
        return ()

    def _bundle(self, period):
        n = self.model.n
        return self.bundle_of(period, self.theta_hat, np.zeros(n), np.ones(n))

    def _advance(self, state, obs, sl, period):
        tau = self.saturate(self.gravity(obs.q) - self.kp * sl.e - self.kd * sl.de)
        return self.output(tau, self.theta_hat, sl), ()
