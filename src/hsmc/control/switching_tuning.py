"""Multiple-model "switching and tuning" adaptive control (Narendra & Balakrishnan 1997): a baseline.

Contract (docs/method.md, "Baselines"):

1. Identification models: index 0 is an adaptive model theta_A re-initialised from the
   winner, 1..N the fixed models at the candidates theta_i of a
   :class:`~hsmc.control.candidates.CandidateFamily` (the hybrid's ``candidates``
   table, with its K_i, phi_i), and with ``free_running`` index N + 1 an adaptive model
   that is never re-initialised.  Each predicts the filtered torque of the measured
   criterion (``control._baseline.filter_update``): e_i = tau_f - Yf theta_i - yf0.
2. Monitoring signals J_i = alpha |e_i|^2 + beta I_i, I_i = int e^{-rho(t-s)} |e_i(s)|^2 ds
   (rectangle rule, I_i <- e^{-rho T} I_i + T |e_i|^2, each with the theta the model had
   at s), from the second sample on (the filters need one period of torque).
3. Hysteresis switching (Morse, Mayne & Goodwin 1992): with sigma the model in the loop
   and b = argmin J_i, switch to b when the dwell has passed and (1 + h) J_b < J_sigma.
   Switching to a fixed model j re-initialises the adaptive model: theta_A = theta_j,
   I_A = I_j.  A switch is logged as a SwitchRecord (scores J_sigma, J_b; vdot, v NaN).
4. The law in the loop is the hybrid's eq. (5) with the selected model:
   tau = Sat[Y theta_sigma + y0 - Kd S - K_sigma sw(S/phi_sigma)] (adaptive models: the
   base K, phi).
5. Tuning of the adaptive models by the normalised gradient of the prediction error,
   d(theta)/dt = Proj(theta, Gamma Yf^T e / (1 + |Yf|^2)), held over the period and
   integrated exactly in Omega_delta (``_laws.projection_flow_inplace``).
6. The state is a NamedTuple of fresh arrays; the compiled sample is ``control._baselines._sample_switching``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .._errors import ParameterError
from ._baseline import (AdaptiveBaseline, FilterState, applied_torque, filter_coefficients, filter_start,
                        filter_update, project, show)
from .candidates import CandidateFamily
from .controllers import SwitchRecord

__all__ = ["SwitchingTuning"]


class _State(NamedTuple):
    k: int
    filters: FilterState
    tau_prev: np.ndarray
    integral: np.ndarray  # I_i, one per model
    theta_a: np.ndarray  # the re-initialised adaptive model
    theta_f: np.ndarray  # the free-running adaptive model (unused without free_running)
    sigma: int  # the model in the loop
    last: int  # the sample of the last switch (dwell)


class _Coefficients(NamedTuple):
    filters: Any
    beta_t: float  # e^{-rho T}
    dwell: int  # samples


@dataclass(frozen=True)
class SwitchingTuning(AdaptiveBaseline):
    """Contract 1-5; gains of the adaptive models' law: k, phi, boundary (as adaptive SMC)."""

    candidates: CandidateFamily = None
    filter_bandwidth: float = 20.0
    alpha: float = 0.0
    beta: float = 1.0
    forgetting: float = 1.0
    hysteresis: float = 0.1
    dwell: float = 0.03
    free_running: bool = False
    kind = "switching_tuning"

    def __post_init__(self):
        super().__post_init__()
        self.check_robust_gains()
        lo, hi = self.check_adaptation(gamma_strict=False)
        self._check_family(lo, hi)
        for name, strict in (("filter_bandwidth", True), ("alpha", False), ("beta", False), ("forgetting", False),
                             ("hysteresis", False), ("dwell", False)):
            v = float(getattr(self, name))
            if not np.isfinite(v) or (v <= 0 if strict else v < 0):
                raise ParameterError(name, f"must be finite and {'>' if strict else '>='} 0 (got {v!r})")
        if self.alpha == 0 and self.beta == 0:
            raise ParameterError("beta", "alpha and beta cannot both be 0 (no monitoring signal)")
        if not isinstance(self.free_running, (bool, np.bool_)):
            raise ParameterError("free_running", f"must be true or false (got {self.free_running!r})")
        th = np.vstack([self.theta_hat0[None, :], self.candidates.thetas])
        kt = np.vstack([self.k[None, :], self.candidates.k])
        pt = np.vstack([self.phi[None, :], self.candidates.phi])
        if self.free_running:
            th, kt, pt = (np.vstack([x, x[:1]]) for x in (th, kt, pt))
        for name, arr in (("_thetas0", th), ("_k_table", kt), ("_phi_table", pt)):
            arr = np.array(arr, dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def _check_family(self, lo, hi):
        c = self.candidates
        if not isinstance(c, CandidateFamily):
            raise TypeError(f"candidates must be an hsmc.CandidateFamily (got {type(c).__name__})")
        if c.thetas.shape[1] != self.model.p or c.k.shape[1] != self.model.n:
            raise ParameterError("candidates", f"needs {self.model.p} parameters and {self.model.n} joints per "
                                               f"candidate (got {c.thetas.shape[1]} and {c.k.shape[1]})")
        out = np.any(c.thetas < lo - 1e-12, axis=1) | np.any(c.thetas > hi + 1e-12, axis=1)
        if np.any(out):
            i = int(np.argmax(out))
            raise ParameterError("candidates", f"every candidate must lie in Omega_delta (candidate {i + 1} = "
                                               f"{show(c.thetas[i])} does not)")

    @property
    def thetas(self) -> np.ndarray:
        """The models at t = 0, one row each (contract 1): theta_hat0, the candidates[, theta_hat0]."""
        return self._thetas0

    def _coefficients(self, period):
        return _Coefficients(filter_coefficients(self.filter_bandwidth, period), float(np.exp(-self.forgetting * period)),
                             int(np.ceil(self.dwell / period - 1e-9)))

    def _bundle(self, period):
        c = self.coefficients(period)
        base = {"alpha": self.alpha, "beta": self.beta, "beta_t": c.beta_t, "fixed": len(self.candidates),
                "free_running": bool(self.free_running), "models": len(self._thetas0)}
        return self.bundle_of(period, self._thetas0, self._k_table, self._phi_table, self.gamma, self.boundary, base,
                              {"dwell_steps": c.dwell, "hysteresis": self.hysteresis}, c.filters)

    def _start(self, q0, dq0, period):
        m = len(self._thetas0)
        return _State(0, filter_start(self.model, q0, dq0), np.zeros(self.model.n), np.zeros(m),
                      self.theta_hat0.copy(), self.theta_hat0.copy(), 0, 0)

    def _models(self, st) -> np.ndarray:
        th = np.array(self._thetas0)
        th[0] = st.theta_a
        if self.free_running:
            th[-1] = st.theta_f
        return th

    def _advance(self, st, obs, sl, period):
        c = self.coefficients(period)
        sigma, last, integral, theta_a, theta_f = st.sigma, st.last, st.integral, st.theta_a, st.theta_f
        filters, switch, yf = st.filters, None, None
        if st.k > 0:
            filters, yf, yf0, tauf = filter_update(self.model, st.filters, obs.q, obs.dq, applied_torque(obs, st.tau_prev),
                                                    c.filters)
            models = self._models(st)
            err = (tauf - yf0)[:, None] - yf @ models.T  # n x M: each model's prediction error
            e2 = np.sum(err * err, axis=0)
            integral = c.beta_t * integral + period * e2
            score = self.alpha * e2 + self.beta * integral
            best = int(np.argmin(score))
            if best != sigma and st.k - last >= c.dwell and (1.0 + self.hysteresis) * score[best] < score[sigma]:
                switch = SwitchRecord(float(obs.t), sigma, best, np.nan, np.nan, float(score[sigma]), float(score[best]))
                sigma, last = best, st.k
                if 1 <= best <= len(self.candidates):  # a fixed model won: re-initialise the adaptive one
                    theta_a, integral = models[best].copy(), integral.copy()
                    integral[0] = integral[best]
        models = self._models(st._replace(theta_a=theta_a, theta_f=theta_f))
        theta_c = models[sigma]
        tau = self._law(obs, sl, theta_c, sigma)
        if yf is not None and np.any(self.gamma > 0):
            theta_a = self._tune(theta_a, yf, yf0, tauf, period)
            if self.free_running:
                theta_f = self._tune(theta_f, yf, yf0, tauf, period)
        out = self.output(tau, theta_c, sl, sigma, switch)
        return out, _State(st.k + 1, filters, tau.copy(), integral, theta_a, theta_f, sigma, last)

    def _law(self, obs, sl, theta, i) -> np.ndarray:
        y, y0 = self.regressor(obs, sl)
        x = sl.s / self._phi_table[i]
        sw = np.sign(x) if self.boundary == "sign" else np.clip(x, -1.0, 1.0)
        return self.saturate(y @ theta + y0 - self.kd * sl.s - self._k_table[i] * sw)

    def _tune(self, theta, yf, yf0, tauf, period) -> np.ndarray:
        e = tauf - yf0 - yf @ theta
        rate = self.gamma * (yf.T @ e) / (1.0 + float(np.sum(yf * yf)))
        return project(theta, rate, self.lower, self.upper, self.delta, period)

