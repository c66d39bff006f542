"""Reference trajectories q_d(t) with consistent q̇_d and q̈_d.

A reference is exogenous: it does not depend on the closed loop, so the simulator
samples it once on the control grid (``sample(t) -> (qd, dqd, ddqd)``, each
len(t) x n) and both simulation paths read the same arrays.

* :class:`PrefilteredSquareWave`: the paper's square wave (period 8 s, +-1 rad) through a
  critically damped 2nd-order filter q̈_d = wn^2 (r - q_d) - 2 wn q̇_d (Section II.A),
  discretised exactly (closed-form matrix exponential) for the square wave held between samples,
  which is exact when its edges fall on the grid.  Amplitude, period, wn and initial value
  may each be one value for all joints or one per joint.
* :class:`Sinusoid`: q_d = offset + A sin(w t + phase), analytic derivatives.
* :class:`SampledTrajectory`: user samples of q_d(t), a twice differentiable cubic
  spline through them.
* :class:`PointToPoint`: rest-to-rest motion through joint-space via-points, one quintic
  minimum-jerk segment per pair (Flash & Hogan 1985), optionally checked against (or
  timed from) per-joint velocity and acceleration limits.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from numba import njit

from .._errors import whole_count
from .._jit import JIT, LOOP

__all__ = ["Reference", "PrefilteredSquareWave", "Sinusoid", "SampledTrajectory", "PointToPoint"]


@njit(**JIT)
def square_wave(t, amplitude, period):
    """r(t) = +amplitude on [0, P/2), -amplitude on [P/2, P), ... (edges robust to rounding)."""
    phase = np.floor(t * (2.0 / period) + 1e-9)
    return amplitude if np.fmod(phase, 2.0) == 0.0 else -amplitude


@njit(**LOOP)
def prefiltered_square_columns(t, amplitude, period, phi, gam, x0, wn, j, qd, dqd, ddqd):
    """The square wave through the critically damped prefilter on a uniform grid t, into
    column j of (q_d, q̇_d, q̈_d): x_{k+1} = phi x_k + gam r_k (exact for r held between
    samples) from x_0 = x0, with q̈_d = wn^2 (r - q_d) - 2 wn q̇_d (Section II.A)."""
    x0_, x1_ = x0[0], x0[1]
    for k in range(t.shape[0]):
        r = square_wave(t[k], amplitude, period)
        qd[k, j] = x0_
        dqd[k, j] = x1_
        ddqd[k, j] = wn * wn * (r - x0_) - 2.0 * wn * x1_
        a = phi[0, 0] * x0_ + phi[0, 1] * x1_ + gam[0] * r
        b = phi[1, 0] * x0_ + phi[1, 1] * x1_ + gam[1] * r
        x0_, x1_ = a, b


@njit(**JIT)
def uniform_from_zero(t):
    """Whether t starts at 0 and its steps differ by at most 1e-9 of the first (the check
    of ``PrefilteredSquareWave.sample``, without temporaries)."""
    if t.shape[0] == 0:
        return True
    if abs(t[0]) > 1e-12:
        return False
    if t.shape[0] <= 2:
        return True
    lo = hi = t[1] - t[0]
    for k in range(2, t.shape[0]):
        d = t[k] - t[k - 1]
        lo = min(lo, d)
        hi = max(hi, d)
    return not (hi - lo > 1e-9 * abs(t[1] - t[0]))


class Reference(ABC):
    """Base class: ``n`` joints and ``sample(t)`` returning (qd, dqd, ddqd), each len(t) x n."""

    n: int

    @abstractmethod
    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_d, q̇_d, q̈_d on the times ``t``."""

    def sample_segments(self, period: float, n_samples: int, segment: int):
        """``(k0, (qd, dqd, ddqd))`` for each segment of at most ``segment`` samples of the
        control grid t_k = k ``period``, k = 0 .. n_samples - 1: bit for bit the rows k0 ..
        of ``sample`` on the whole grid, with the memory of one segment (a long run's
        reference in pieces).  This default samples each segment's own times, which is
        right for a reference that is a function of t; a reference with a state (a
        filter) carries it from segment to segment."""
        segment = whole_count("segment", segment)
        for k0 in range(0, int(n_samples), segment):
            k1 = min(k0 + segment, int(n_samples))
            yield k0, self.sample(np.arange(k0, k1) * period)


def _scalar_or_joints(name: str, value, owner: str):
    """``value`` as a float or a tuple of floats (a list or array becomes a tuple); ValueError
    naming the field if it is neither, empty or not finite."""
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else None
    if arr is None or arr.ndim > 1 or (arr.ndim == 1 and arr.size == 0):
        raise ValueError(f"{owner}.{name} must be a number or one number per joint (got {value!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.{name} must be finite (got {value!r})")
    return float(arr) if arr.ndim == 0 else tuple(float(x) for x in arr)


def _resolve_n(owner: str, n, values: dict) -> int:
    """The number of joints: ``n`` if given, else the common length of the per-joint fields,
    else None (all scalars); ValueError naming a field whose length differs."""
    lengths = {k: len(v) for k, v in values.items() if isinstance(v, tuple)}
    if n is None:
        if not lengths:
            return None
        n = next(iter(lengths.values()))
        source = f"the length of {next(iter(lengths))}"
    else:
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"{owner}.n must be a positive integer (got {n!r})")
        n = int(n)
        source = f"n = {n}"
    for k, m in lengths.items():
        if m != n:
            raise ValueError(f"{owner}.{k} has {m} values but the reference has {n} joints ({source}); "
                             f"give one value or {n}")
    return n


@dataclass(frozen=True)
class PrefilteredSquareWave(Reference):
    """Square wave r(t) = +-amplitude (period ``period``, +amplitude first) through the
    critically damped prefilter with natural frequency ``wn`` (the paper: 8 s, 1 rad, 2 rad/s).

    ``initial`` is the filter's initial output q_d(0) (at rest); the paper does not say.
    The grid passed to ``sample`` must be uniform.

    ``amplitude``, ``period``, ``wn`` and ``initial`` are each either one number for every
    joint or a sequence of ``n`` numbers, one per joint (stored as a float or a tuple);
    joint j then gets its own square wave and its own exactly discretised filter, i.e. the
    reference is n independent scalar ones.  ``n`` defaults to the length of the per-joint
    fields, or to 2 (the paper's arm) if all are scalars.  Periods and wn must be > 0.
    """

    n: int | None = None
    amplitude: float | tuple = 1.0
    period: float | tuple = 8.0
    wn: float | tuple = 2.0
    initial: float | tuple = 0.0

    _FIELDS = ("amplitude", "period", "wn", "initial")

    def __post_init__(self):
        owner = type(self).__name__
        vals = {k: _scalar_or_joints(k, getattr(self, k), owner) for k in self._FIELDS}
        for k in ("period", "wn"):
            if np.any(np.asarray(vals[k]) <= 0):
                raise ValueError(f"{owner}.{k} must be > 0 (got {getattr(self, k)!r})")
        n = _resolve_n(owner, self.n, vals)
        for k, v in vals.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "n", 2 if n is None else n)

    def joint_values(self, name: str) -> np.ndarray:
        """The field ``name`` ("amplitude", "period", "wn" or "initial") per joint (n values)."""
        if name not in self._FIELDS:
            raise ValueError(f"no per-joint field {name!r}; expected one of {self._FIELDS}")
        return np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (self.n,)).copy()

    @property
    def uniform(self) -> bool:
        """True if every joint has the same amplitude, period, wn and initial value."""
        return all(len(set(self.joint_values(k).tolist())) == 1 for k in self._FIELDS)

    def square(self, t: np.ndarray) -> np.ndarray:
        """r(t): +amplitude on [0, T/2), -amplitude on [T/2, T), ...; edges robust to rounding.

        A 1-D array (len(t)) if amplitude and period are scalars (one square wave for every
        joint), else len(t) x n, column j joint j's square wave."""
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        if not isinstance(self.amplitude, tuple) and not isinstance(self.period, tuple):
            return np.array([square_wave(float(x), self.amplitude, self.period) for x in ts])
        amp, per = self.joint_values("amplitude"), self.joint_values("period")
        return np.array([[square_wave(float(x), amp[j], per[j]) for j in range(self.n)] for x in ts]).reshape(
            ts.size, self.n)

    @staticmethod
    def _discretisation(h, wn):
        """phi, gam of the exact ZOH discretisation of x' = A x + B r, A = [[0, 1], [-w^2, -2w]],
        B = [0, w^2] (critically damped, closed form of expm): phi = e^{Ah}, gam = int_0^h e^{As} B ds."""
        w = float(wn)
        ewh = np.exp(-w * h)
        phi = ewh * np.array([[1.0 + w * h, h], [-w * w * h, 1.0 - w * h]])
        gam = np.array([1.0 - (1.0 + w * h) * ewh, w * w * h * ewh])
        return phi, gam

    def sample_segments(self, period: float, n_samples: int, segment: int):
        """:meth:`Reference.sample_segments` with the filter's state carried over: each
        segment is filtered with one sample more, whose (q_d, q̇_d) starts the next, so the
        pieces are bit for bit the rows of :meth:`sample` on the whole grid."""
        segment = whole_count("segment", segment)
        state = self._rest()
        for k0 in range(0, int(n_samples), segment):
            k1 = min(k0 + segment, int(n_samples))
            cols, first = self._columns(np.arange(k0, k1 + 1) * period, period, state)
            for key, j in first.items():
                state[key] = np.array([cols[0][-1, j], cols[1][-1, j]])
            yield k0, (cols[0][:-1], cols[1][:-1], cols[2][:-1])

    def _rest(self) -> dict:
        """The filter's initial state (q_d(0) = initial, at rest) per distinct joint setting."""
        return {key: np.array([float(key[3]), 0.0]) for key in self._per_joint()}

    def _per_joint(self) -> list:
        """(amplitude, period, wn, initial) of each joint."""
        return list(zip(*(self.joint_values(k).tolist() for k in self._FIELDS)))

    def _columns(self, t, h, state):
        """(q_d, q̇_d, q̈_d) on the uniform grid t of step h from the filter states ``state``
        (per distinct joint setting), and the first joint of each setting: joints with
        equal settings share one filter run."""
        cols = [np.empty((t.size, self.n)) for _ in range(3)]
        first: dict = {}
        for j, key in enumerate(self._per_joint()):
            if key in first:
                for c in cols:
                    c[:, j] = c[:, first[key]]
                continue
            first[key] = j
            phi, gam = self._discretisation(h, key[2])
            prefiltered_square_columns(t, float(key[0]), float(key[1]), phi, gam, state[key], float(key[2]), j, *cols)
        return cols, first

    def sample(self, t):
        tc = np.ascontiguousarray(np.atleast_1d(np.asarray(t, float)))
        if tc.ndim != 1 or not uniform_from_zero(tc):
            raise ValueError("PrefilteredSquareWave.sample needs a uniform grid starting at t = 0 "
                             "(the filter starts at rest at t = 0)")
        h = tc[1] - tc[0] if tc.size > 1 else 0.0
        cols, _ = self._columns(tc, h, self._rest())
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


@dataclass(frozen=True, eq=False)
class SampledTrajectory(Reference):
    """A user trajectory: samples ``q`` (m x n) at strictly increasing times ``t`` (m),
    through a cubic spline (not-a-knot) so q_d, q̇_d, q̈_d are consistent.

    Compared and hashed by identity (its fields are arrays): a batch whose scenarios share
    one parsed file (``study.build.load_sampled_reference``) samples it once."""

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

    def _spline(self):
        spline = self.__dict__.get("_cubic")
        if spline is None:  # built once: a sweep's runs, or a long run's segments, share it
            from scipy.interpolate import CubicSpline  # imported when a sampled reference is first sampled
            spline = CubicSpline(self.t, self.q, axis=0)
            object.__setattr__(self, "_cubic", spline)
        return spline

    def sample(self, t):
        """Outside [t[0], t[-1]] the end points are held at rest (zero velocity and
        acceleration), so q_d stays consistent with its derivatives."""
        spline = self._spline()
        t = np.asarray(t, float)
        tc = np.clip(t, self.t[0], self.t[-1])
        outside = ((t < self.t[0]) | (t > self.t[-1]))[:, None]
        return spline(tc), np.where(outside, 0.0, spline(tc, 1)), np.where(outside, 0.0, spline(tc, 2))


# ----------------------------------------------------------------------------- point to point

#: peak of s'(tau) and of |s''(tau)| for the minimum-jerk blend s = 10 tau^3 - 15 tau^4 + 6 tau^5
#: (at tau = 1/2 and at tau = 1/2 -+ sqrt(3)/6): peak |q̇| = 15/8 |Δq| / T, |q̈| = 10/sqrt(3) |Δq| / T^2
MINJERK_PEAK_VELOCITY = 15.0 / 8.0
MINJERK_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
_LIMIT_SLACK = 1e-9  # relative: durations computed from the limits meet them despite rounding


def _limit(name: str, value, n: int):
    """None, or the limit per joint (n values > 0, inf allowed) as a float or a tuple."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else np.array([np.nan])
    if arr.ndim > 1 or (arr.ndim == 1 and arr.size != n):
        raise ValueError(f"PointToPoint.{name} must be a number or {n} numbers, one per joint (got {value!r})")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise ValueError(f"PointToPoint.{name} must be > 0 (got {value!r})")
    return float(arr) if arr.ndim == 0 else tuple(float(x) for x in arr)


@dataclass(frozen=True)
class PointToPoint(Reference):
    """Rest-to-rest joint-space motion through via-points, minimum jerk on every segment.

    ``points`` is K x n (K >= 2): the joint positions to pass through, the first being the
    start q_d(0).  ``times`` are the K *absolute* times (s) at which they are reached:
    ``times[0] = 0`` and strictly increasing (segment i runs from times[i-1] to times[i],
    duration T_i = times[i] - times[i-1]).  On each segment

        q_d(t) = p_{i-1} + (p_i - p_{i-1}) s(tau),  tau = (t - times[i-1]) / T_i,
        s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5,

    the minimum-jerk blend of Flash & Hogan (1985): q̇_d and q̈_d are zero at every via-point,
    so q_d is C^2 (the jerk jumps there).  Before t = 0 the first point, after the last time
    the last point is held at rest.  ``sample`` gives the exact analytic derivatives.

    ``vmax`` and ``amax`` (rad/s, rad/s^2 for revolute joints; None: no limit) are one number
    for every joint or n numbers, one per joint.  Every segment's peaks, |q̇_j| = 15/8 |Δq_j| / T
    and |q̈_j| = 10/sqrt(3) |Δq_j| / T^2, are checked against them: a violation is a
    ValueError naming the segment, the joint, the peak and the limit.

    Without ``times`` (None), each segment gets the shortest duration that meets the limits for
    every joint, T = max_j max(15/8 |Δq_j| / vmax_j, sqrt(10/sqrt(3) |Δq_j| / amax_j)) (then at
    least one of ``vmax``, ``amax`` is needed, and consecutive points must differ); see
    :meth:`from_limits`, which can also round the durations up to a time grid.
    """

    points: tuple = ()
    times: tuple | None = None
    vmax: float | tuple | None = None
    amax: float | tuple | None = None

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim == 1:
            pts = pts[:, None]
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] < 1:
            raise ValueError(f"PointToPoint.points must be K x n with K >= 2 via-points (got shape {pts.shape})")
        if not np.all(np.isfinite(pts)):
            raise ValueError("PointToPoint.points must be finite")
        K, n = pts.shape
        vmax, amax = _limit("vmax", self.vmax, n), _limit("amax", self.amax, n)
        dq = np.diff(pts, axis=0)
        if self.times is None:
            times = self._shortest_times(dq, vmax, amax)
        else:
            times = np.asarray(self.times, dtype=float)
            if times.shape != (K,):
                raise ValueError(f"PointToPoint.times must have K = {K} values, one per via-point "
                                 f"(got shape {times.shape})")
            if not np.all(np.isfinite(times)):
                raise ValueError("PointToPoint.times must be finite")
            if times[0] != 0.0:
                raise ValueError(f"PointToPoint.times must start at 0 (the first point is q_d(0); got {times[0]:g})")
            if np.any(np.diff(times) <= 0):
                i = int(np.argmax(np.diff(times) <= 0))
                raise ValueError(f"PointToPoint.times must be strictly increasing (times[{i}] = {times[i]:g}, "
                                 f"times[{i + 1}] = {times[i + 1]:g})")
        object.__setattr__(self, "points", tuple(tuple(float(x) for x in row) for row in pts))
        object.__setattr__(self, "times", tuple(float(x) for x in times))
        object.__setattr__(self, "vmax", vmax)
        object.__setattr__(self, "amax", amax)
        self.check_limits()

    # ----- construction ---------------------------------------------------------------
    @staticmethod
    def _shortest_times(dq: np.ndarray, vmax, amax, grid: float | None = None) -> np.ndarray:
        if vmax is None and amax is None:
            raise ValueError("PointToPoint needs times, or vmax and/or amax to compute the segment durations")
        n = dq.shape[1]
        adq = np.abs(dq)
        T = np.zeros(dq.shape[0])
        if vmax is not None:
            T = np.maximum(T, (MINJERK_PEAK_VELOCITY * adq / np.broadcast_to(vmax, (n,))).max(axis=1))
        if amax is not None:
            T = np.maximum(T, np.sqrt(MINJERK_PEAK_ACCELERATION * adq / np.broadcast_to(amax, (n,))).max(axis=1))
        if np.any(T <= 0):
            i = int(np.argmax(T <= 0))
            raise ValueError(f"PointToPoint segment {i + 1} (points[{i}] -> points[{i + 1}]) has zero duration "
                             "under the limits (the points are equal or the limits infinite); give times")
        if grid is not None:
            T = np.ceil(T / grid * (1.0 - 1e-12)) * grid
        return np.concatenate([[0.0], np.cumsum(T)])

    @classmethod
    def from_limits(cls, points, vmax=None, amax=None, grid: float | None = None) -> "PointToPoint":
        """The fastest minimum-jerk motion through ``points`` within ``vmax`` / ``amax``: each
        segment's duration is the shortest meeting both limits for every joint, rounded up to
        a multiple of ``grid`` (s) if given (e.g. the control period, so that the via-points
        fall on the grid; rounding up only lowers the peaks)."""
        if grid is not None and not (np.isfinite(grid) and grid > 0):
            raise ValueError(f"PointToPoint.from_limits: grid must be > 0 (got {grid!r})")
        pts = np.asarray(points, dtype=float)
        pts = pts[:, None] if pts.ndim == 1 else pts
        if pts.ndim != 2 or pts.shape[0] < 2:
            raise ValueError(f"PointToPoint.points must be K x n with K >= 2 via-points (got shape {pts.shape})")
        n = pts.shape[1]
        times = cls._shortest_times(np.diff(pts, axis=0), _limit("vmax", vmax, n), _limit("amax", amax, n), grid)
        return cls(pts, times, vmax, amax)

    # ----- properties -----------------------------------------------------------------
    @property
    def n(self) -> int:  # type: ignore[override]
        return len(self.points[0])

    @property
    def durations(self) -> np.ndarray:
        """The K - 1 segment durations T_i (s)."""
        return np.diff(np.asarray(self.times))

    @property
    def duration(self) -> float:
        """The time of the last via-point (the motion is at rest afterwards)."""
        return self.times[-1]

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        """Per segment and joint ((K-1) x n): peak |q̇| = 15/8 |Δq| / T and peak |q̈| =
        10/sqrt(3) |Δq| / T^2."""
        adq = np.abs(np.diff(np.asarray(self.points), axis=0))
        T = self.durations[:, None]
        return MINJERK_PEAK_VELOCITY * adq / T, MINJERK_PEAK_ACCELERATION * adq / T ** 2

    def check_limits(self) -> None:
        """ValueError for the first segment and joint whose peak velocity or acceleration
        exceeds ``vmax`` / ``amax`` (a relative slack of 1e-9 absorbs rounding)."""
        peak_v, peak_a = self.peaks()
        for what, peak, lim, unit in (("velocity |dq/dt|", peak_v, self.vmax, "vmax"),
                                      ("acceleration |d2q/dt2|", peak_a, self.amax, "amax")):
            if lim is None:
                continue
            lim = np.broadcast_to(np.asarray(lim, dtype=float), (self.n,))
            bad = peak > lim * (1.0 + _LIMIT_SLACK)
            if bad.any():
                i, j = (int(x) for x in np.argwhere(bad)[0])
                T = self.durations[i]
                raise ValueError(
                    f"PointToPoint segment {i + 1} (points[{i}] -> points[{i + 1}], t = {self.times[i]:g} .. "
                    f"{self.times[i + 1]:g} s, T = {T:g} s): joint {j + 1} peak {what} = {peak[i, j]:.6g} "
                    f"exceeds {unit} = {lim[j]:.6g}; lengthen the segment to T >= "
                    f"{self._min_T(what, i, j, lim[j]):.6g} s")

    def _min_T(self, what: str, i: int, j: int, lim: float) -> float:
        dq = abs(self.points[i + 1][j] - self.points[i][j])
        if what.startswith("velocity"):
            return MINJERK_PEAK_VELOCITY * dq / lim
        return math.sqrt(MINJERK_PEAK_ACCELERATION * dq / lim)

    # ----- sampling -------------------------------------------------------------------
    def sample(self, t):
        t = np.asarray(t, dtype=float)
        pts = np.asarray(self.points)
        times = np.asarray(self.times)
        seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        T = times[seg + 1] - times[seg]
        tau = np.clip((t - times[seg]) / T, 0.0, 1.0)[:, None]
        Ti = T[:, None]
        dq = pts[seg + 1] - pts[seg]
        t2 = tau * tau
        s = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        ds = 30.0 * t2 * (1.0 - tau) ** 2
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
        q = pts[seg] + dq * s
        # exactly the via-points where tau is 0 or 1 (s(1) = 1 in floating point too, but be safe)
        q = np.where(tau >= 1.0, pts[seg + 1], q)
        return q, dq * ds / Ti + 0.0, dq * dds / (Ti * Ti) + 0.0  # + 0.0: no -0.0 at rest
