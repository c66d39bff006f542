"""Integral concurrent learning (Chowdhary & Johnson 2010; Parikh, Kamalapurkar & Dixon 2019): a baseline.

Contract (docs/method.md, "Baselines"):

1. The law is adaptive SMC's, tau = Sat[Y theta_hat + y0 - Kd S - K sw(S/phi)].
2. Integral form, no acceleration: over a window [t - D, t] (D = ``window``), with
   tau = d(W1 theta + w10)/dt + W2 theta + w20 (the measured criterion's identity,
   docs/method.md section 6), Yi(t) = W1(t) - W1(t - D) + int W2 and
   Ui(t) = int tau - (w10(t) - w10(t - D) + int w20) satisfy Ui = Yi theta.  int tau is
   exact for the held torque; int W2, int w20 are trapezoidal (first-order hold).
3. A history stack of at most ``stack_size`` pairs (Yi_j, Ui_j), offered a new pair every
   ``record_period``: a pair with |Yi|_F <= ``min_norm`` is ignored; while the stack is not
   full a pair is added if it is new, |Yi - Yi_last|_F^2 >= ``novelty`` |Yi|_F^2; once full
   it replaces the pair whose replacement gives the largest lambda_min(sum Yi_j^T Yi_j),
   if that is larger than the stack's (Chowdhary & Johnson's singular value maximising rule).
4. d(theta_hat)/dt = Proj(Gamma (-Y^T S + k_cl sum_j Yi_j^T (Ui_j - Yi_j theta_hat))), k_cl =
   ``cl_gain``: linear in theta_hat for the held inputs, so solved exactly over the period
   (``_baseline.affine_flow``) and kept in Omega_delta.  With a stack whose
   sum Yi_j^T Yi_j is positive definite, theta_hat converges without persistent excitation.
5. The stack is kept across parameter jumps (no purge): after a jump it holds the old
   plant's data.  The state is a NamedTuple of fresh arrays; the compiled sample is
   ``control._baselines._sample_concurrent``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._errors import ParameterError
from ._baseline import AdaptiveBaseline, affine_flow, applied_torque

__all__ = ["ConcurrentLearning"]


class _State(NamedTuple):
    k: int
    theta: np.ndarray
    ring_w1: np.ndarray  # (m + 1) x n x p: W1 at the last m + 1 samples (slot k mod (m + 1))
    ring_w10: np.ndarray  # (m + 1) x n
    ring_cw2: np.ndarray  # (m + 1) x n x p: int_0^t W2 at those samples
    ring_c0: np.ndarray  # (m + 1) x n: int_0^t (tau - w20) at those samples
    w2: np.ndarray  # W2, w20 of the previous sample (trapezoid)
    w20: np.ndarray
    tau_prev: np.ndarray
    stack_y: np.ndarray  # stack_size x n x p
    stack_u: np.ndarray  # stack_size x n
    count: int


class _Coefficients(NamedTuple):
    m: int  # window in samples
    every: int  # record period in samples


@dataclass(frozen=True)
class ConcurrentLearning(AdaptiveBaseline):
    """Contract 1-4."""

    window: float = 0.1
    stack_size: int = 20
    cl_gain: float = 1.0
    record_period: float = 0.01
    novelty: float = 0.1
    min_norm: float = 1e-6
    kind = "concurrent_learning"

    def __post_init__(self):
        super().__post_init__()
        self.check_robust_gains()
        self.check_adaptation()
        for name, strict in (("window", True), ("record_period", True), ("cl_gain", False), ("novelty", False),
                             ("min_norm", False)):
            v = float(getattr(self, name))
            if not np.isfinite(v) or (v <= 0 if strict else v < 0):
                raise ParameterError(name, f"must be finite and {'>' if strict else '>='} 0 (got {v!r})")
        if isinstance(self.stack_size, bool) or not isinstance(self.stack_size, (int, np.integer)) \
                or self.stack_size < 1:
            raise ParameterError("stack_size", f"must be a whole number >= 1 (got {self.stack_size!r})")

    def _coefficients(self, period):
        m = int(round(self.window / period))
        if m < 1 or abs(m * period - self.window) > 1e-9 * max(1.0, self.window):
            raise ParameterError("window", f"must be a whole number (>= 1) of control periods ({period:g} s; "
                                           f"got {self.window:g})")
        return _Coefficients(m, max(1, int(round(self.record_period / period))))

    def _bundle(self, period):
        c = self.coefficients(period)
        base = {"window": c.m, "every": c.every, "stack_size": int(self.stack_size), "cl_gain": self.cl_gain,
                "novelty": self.novelty, "min_norm": self.min_norm}
        return self.bundle_of(period, self.theta_hat0, self.k, self.phi, self.gamma, self.boundary, base)

    def _start(self, q0, dq0, period):
        n, p, m = self.model.n, self.model.p, self.coefficients(period).m
        w1, w10 = (np.array(x, float) for x in self.model.momentum_regressor(q0, dq0))
        w2, w20 = (np.array(x, float) for x in self.model.bias_regressor(q0, dq0))
        ring_w1, ring_w10 = np.zeros((m + 1, n, p)), np.zeros((m + 1, n))
        ring_w1[0], ring_w10[0] = w1, w10
        return _State(0, self.theta_hat0.copy(), ring_w1, ring_w10, np.zeros((m + 1, n, p)), np.zeros((m + 1, n)),
                      w2, w20, np.zeros(n), np.zeros((self.stack_size, n, p)), np.zeros((self.stack_size, n)), 0)

    def _advance(self, st, obs, sl, period):
        c = self.coefficients(period)
        y, y0 = self.regressor(obs, sl)
        x = sl.s / self.phi
        sw = np.sign(x) if self.boundary == "sign" else np.clip(x, -1.0, 1.0)
        tau = self.saturate(y @ st.theta + y0 - self.kd * sl.s - self.k * sw)
        st = self._integrate(st, obs, period, c.m) if st.k > 0 else st
        stack_y, stack_u, count = st.stack_y, st.stack_u, st.count
        if st.k >= c.m and st.k % c.every == 0:
            yi, ui = self._window_pair(st, c.m)
            stack_y, stack_u, count = self.record(stack_y, stack_u, count, yi, ui)
        used_y, used_u = stack_y[:count], stack_u[:count]
        P = np.diag(self.gamma)
        info = self.cl_gain * np.einsum("jni,jnl->il", used_y, used_y)
        rate = -(y.T @ sl.s) + self.cl_gain * np.einsum("jni,jn->i", used_y, used_u)
        theta = affine_flow(st.theta, P, info, P @ rate, period, self.lower, self.upper, self.delta)
        new = st._replace(k=st.k + 1, theta=theta, tau_prev=tau.copy(), stack_y=stack_y, stack_u=stack_u,
                          count=count)
        return self.output(tau, st.theta, sl), new

    def _integrate(self, st, obs, period, m) -> _State:
        """The ring buffers with sample k (contract 2): W1, w10 and the running integrals."""
        w1, w10 = (np.array(x, float) for x in self.model.momentum_regressor(obs.q, obs.dq))
        w2, w20 = (np.array(x, float) for x in self.model.bias_regressor(obs.q, obs.dq))
        i, j = st.k % (m + 1), (st.k - 1) % (m + 1)
        rings = [np.array(r) for r in (st.ring_w1, st.ring_w10, st.ring_cw2, st.ring_c0)]
        rings[0][i], rings[1][i] = w1, w10
        rings[2][i] = st.ring_cw2[j] + 0.5 * period * (st.w2 + w2)
        rings[3][i] = st.ring_c0[j] + period * applied_torque(obs, st.tau_prev) - 0.5 * period * (st.w20 + w20)
        return st._replace(ring_w1=rings[0], ring_w10=rings[1], ring_cw2=rings[2], ring_c0=rings[3], w2=w2, w20=w20)

    @staticmethod
    def _window_pair(st, m):
        """(Yi, Ui) over the last m samples (contract 2)."""
        i, j = st.k % (m + 1), (st.k - m) % (m + 1)
        yi = st.ring_w1[i] - st.ring_w1[j] + st.ring_cw2[i] - st.ring_cw2[j]
        ui = st.ring_c0[i] - st.ring_c0[j] - (st.ring_w10[i] - st.ring_w10[j])
        return yi, ui

    def record(self, stack_y, stack_u, count, yi, ui):
        """The history stack after offering (Yi, Ui) (contract 3): fresh arrays when it changes."""
        size = float(np.sum(yi * yi))
        if size <= self.min_norm ** 2:
            return stack_y, stack_u, count
        if count < self.stack_size:
            last = stack_y[count - 1] if count else None
            if last is not None and float(np.sum((yi - last) ** 2)) < self.novelty * size:
                return stack_y, stack_u, count
            stack_y, stack_u = stack_y.copy(), stack_u.copy()
            stack_y[count], stack_u[count] = yi, ui
            return stack_y, stack_u, count + 1
        gram = np.einsum("jni,jnl->il", stack_y, stack_y)
        new = yi.T @ yi
        current = float(np.linalg.eigvalsh(gram)[0])
        trial = [float(np.linalg.eigvalsh(gram - stack_y[j].T @ stack_y[j] + new)[0]) for j in range(count)]
        best = int(np.argmax(trial))
        if trial[best] <= current * (1.0 + 1e-9):
            return stack_y, stack_u, count
        stack_y, stack_u = stack_y.copy(), stack_u.copy()
        stack_y[best], stack_u[best] = yi, ui
        return stack_y, stack_u, count
