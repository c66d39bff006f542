"""Reference trajectories q_d(t) with consistent q̇_d and q̈_d.

A reference is exogenous: it does not depend on the closed loop, so the simulator
samples it once on the control grid (``sample(t) -> (qd, dqd, ddqd)``, each
len(t) x n) and both simulation paths read the same arrays.

* :class:`PrefilteredSquareWave`: the paper's square wave (period 8 s, +-1 rad) through a
  critically damped 2nd-order filter q̈_d = wn^2 (r - q_d) - 2 wn q̇_d (Section II.A),
  discretised exactly (closed-form matrix exponential) for the square wave held between samples,
  which is exact when its edges fall on the grid.
* :class:`Sinusoid`: q_d = offset + A sin(w t + phase), analytic derivatives.
* :class:`SampledTrajectory`: user samples of q_d(t), a twice differentiable cubic
  spline through them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from numba import njit

from .._jit import JIT, LOOP

__all__ = ["Reference", "PrefilteredSquareWave", "Sinusoid", "SampledTrajectory"]


@njit(**JIT)
def square_wave(t, amplitude, period):
    """r(t) = +amplitude on [0, P/2), -amplitude on [P/2, P), ... (edges robust to rounding)."""
    phase = np.floor(t * (2.0 / period) + 1e-9)
    return amplitude if np.fmod(phase, 2.0) == 0.0 else -amplitude


@njit(**LOOP)
def prefiltered_square_into(t, amplitude, period, phi, gam, x0, wn, out):
    """The square wave through the critically damped prefilter on a uniform grid t:
    x_{k+1} = phi x_k + gam r_k (exact for r held between samples), out[k] = (q_d, q̇_d,
    q̈_d) with q̈_d = wn^2 (r - q_d) - 2 wn q̇_d (Section II.A)."""
    x0_, x1_ = x0[0], x0[1]
    for k in range(t.shape[0]):
        r = square_wave(t[k], amplitude, period)
        out[k, 0] = x0_
        out[k, 1] = x1_
        out[k, 2] = wn * wn * (r - x0_) - 2.0 * wn * x1_
        a = phi[0, 0] * x0_ + phi[0, 1] * x1_ + gam[0] * r
        b = phi[1, 0] * x0_ + phi[1, 1] * x1_ + gam[1] * r
        x0_, x1_ = a, b


class Reference(ABC):
    """Base class: ``n`` joints and ``sample(t)`` returning (qd, dqd, ddqd), each len(t) x n."""

    n: int

    @abstractmethod
    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, q̇_d, q̈_d on the times ``t``."""


@dataclass(frozen=True)
class PrefilteredSquareWave(Reference):
    """Square wave r(t) = +-amplitude (period ``period``, +amplitude first) through the
    critically damped prefilter with natural frequency ``wn`` (the paper: 8 s, 1 rad, 2 rad/s).

    ``initial`` is the filter's initial output q_d(0) (at rest); the paper does not say.
    The grid passed to ``sample`` must be uniform.
    """

    n: int = 2
    amplitude: float = 1.0
    period: float = 8.0
    wn: float = 2.0
    initial: float = 0.0

    def square(self, t: np.ndarray) -> np.ndarray:
        """r(t): +amplitude on [0, T/2), -amplitude on [T/2, T), ...; edges robust to rounding."""
        return np.array([square_wave(float(x), self.amplitude, self.period) for x in np.atleast_1d(t)])

    def sample(self, t):
        t = np.asarray(t, float)
        if t.size and (abs(t[0]) > 1e-12 or (t.size > 2 and np.ptp(np.diff(t)) > 1e-9 * abs(t[1] - t[0]))):
            raise ValueError("PrefilteredSquareWave.sample needs a uniform grid starting at t = 0 "
                             "(the filter starts at rest at t = 0)")
        w = self.wn
        x = np.array([self.initial, 0.0])
        out = np.empty((t.size, 3))
        h = t[1] - t[0] if t.size > 1 else 0.0
        # exact ZOH discretisation of x' = A x + B r, A = [[0, 1], [-w^2, -2w]], B = [0, w^2]
        # (critically damped, closed form of expm): phi = e^{Ah}, gam = int_0^h e^{As} B ds
        ewh = np.exp(-w * h)
        phi = ewh * np.array([[1.0 + w * h, h], [-w * w * h, 1.0 - w * h]])
        gam = np.array([1.0 - (1.0 + w * h) * ewh, w * w * h * ewh])
        prefiltered_square_into(np.ascontiguousarray(t), float(self.amplitude), float(self.period),
                                         phi, gam, x, w, out)
        cols = [np.repeat(out[:, i:i + 1], self.n, axis=1) for i in range(3)]
        return cols[0], cols[1], cols[2]


@dataclass(frozen=True)
class Sinusoid(Reference):
    """q_d,j(t) = offset_j + amplitude_j sin(omega_j t + phase_j)."""

    amplitude: tuple = (1.0, 1.0)
    omega: tuple = (1.0, 1.0)
    phase: tuple = (0.0, 0.0)
    offset: tuple = (0.0, 0.0)

    @property
    def n(self) -> int:  # type: ignore[override]
        return len(self.amplitude)

    def sample(self, t):
        t = np.asarray(t, float)[:, None]
        a, w = np.asarray(self.amplitude), np.asarray(self.omega)
        arg = w * t + np.asarray(self.phase)
        return (np.asarray(self.offset) + a * np.sin(arg), a * w * np.cos(arg), -a * w * w * np.sin(arg))


@dataclass(frozen=True)
class SampledTrajectory(Reference):
    """A user trajectory: samples ``q`` (m x n) at strictly increasing times ``t`` (m),
    through a cubic spline (not-a-knot) so q_d, q̇_d, q̈_d are consistent."""

    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self):
        t = np.asarray(self.t, float)
        q = np.asarray(self.q, float)
        if q.ndim == 1:
            q = q[:, None]
        if t.ndim != 1 or t.size < 4 or q.shape[0] != t.size:
            raise ValueError("SampledTrajectory needs >= 4 times and one row of q per time")
        if np.any(np.diff(t) <= 0):
            raise ValueError("SampledTrajectory times must be strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)

    @property
    def n(self) -> int:  # type: ignore[override]
        return self.q.shape[1]

    def sample(self, t):
        """Outside [t[0], t[-1]] the end points are held at rest (zero velocity and
        acceleration), so q_d stays consistent with its derivatives."""
        spline = CubicSpline(self.t, self.q, axis=0)
        t = np.asarray(t, float)
        tc = np.clip(t, self.t[0], self.t[-1])
        outside = ((t < self.t[0]) | (t > self.t[-1]))[:, None]
        return spline(tc), np.where(outside, 0.0, spline(tc, 1)), np.where(outside, 0.0, spline(tc, 2))
