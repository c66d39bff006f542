"""Computed torque with the nominal model (no adaptation): a baseline.

Contract (docs/method.md, "Baselines"):

1. tau = Sat[Y(q, q̇, q̇r, q̈r) theta_hat + y0 - Kd S - K S/phi]: the law of
   ``kind = "computed_torque"`` (``controllers.ComputedTorque``, the unattainable
   reference with the plant's own theta) with the nominal model theta_hat fixed in its
   place.  k = 0 gives the textbook tau = Y theta_hat + y0 - Kd S.
2. It is the built-in law of eq. (2) with the identity boundary and Gamma = 0, so it is an
   :class:`~hsmc.control.controllers.AdaptiveSMC` with ``boundary = "linear"``, no
   adaptation and no Omega: it runs on both paths (compiled like the built-ins), and this
   module only names it.
"""

from __future__ import annotations

import numpy as np

from ..models.robot import Robot
from .controllers import AdaptiveSMC

__all__ = ["NominalComputedTorque"]


def NominalComputedTorque(model: Robot, *, theta_hat=0.0, **gains) -> AdaptiveSMC:
    """Computed torque with the fixed nominal model ``theta_hat`` (contract 1); ``gains``: lam,
    kd, k, phi, tau_max."""
    return AdaptiveSMC(model, boundary="linear", gamma=0.0, theta_hat0=theta_hat, lower=-np.inf, upper=np.inf,
                       **gains)
