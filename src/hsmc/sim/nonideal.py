"""Real-arm non-idealities of the plant and its sensors: settings in physical units.

A :class:`NonIdealities` gathers :class:`Friction` (in the plant's dynamics), :class:`Actuator`
(torque limit, rate limit, first-order lag), :class:`CommandTiming` (delay, dropped commands)
and :class:`Sensors` (encoder quantization, velocity by filtered difference, the criterion's
torque reading).  Each part is off by default; a run without any is the same to the bit as
a run without this module.  Both simulation paths run the same compiled stages
(``sim._nonideal``, whose contract 2 is their order within a control sample).

Contract:

1. Every setting is checked when the object is made (a ``ParameterError`` naming it): no
   negative friction, eps > 0, a whole delay >= 0, a drop rate in [0, 1), encoder counts
   >= 1, a cut-off > 0 and below the Nyquist frequency 1/(2T) (checked in :meth:`bundle`,
   which knows T), limits > 0.
2. Values are per joint or a scalar for all; a table of the wrong length names the field
   when the joints are known (:meth:`NonIdealities.bundle`).
3. Randomness (dropped commands, torque noise) comes from ``numpy.random.default_rng((seed,
   1))`` and ``((seed, 2))``: seeded, independent of the measurement noise's stream (which
   stays ``default_rng(seed)``), drawn a segment at a time with the whole run's values.
4. Presets: ``Friction.preset("panda_gaz2019", n)``, the sigmoid model identified on the
   Panda by Gaz et al. (2019); ``"ur_residual"``, 20 % of the viscous and Coulomb friction
   identified from motor currents on a UR10e (what is left after UR's own compensation;
   docs/nonidealities.md says where each number comes from).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._errors import ParameterError
from . import _nonideal as NI

__all__ = ["Friction", "Actuator", "CommandTiming", "Sensors", "NonIdealities", "FRICTION_PRESETS",
           "VELOCITY_SOURCES", "TORQUE_FEEDBACK"]

#: Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca (2019), IEEE RA-L 4(4): phi1 (N m), phi2 (s/rad), phi3 (rad/s)
_GAZ = ((0.546, 0.872, 0.641, 1.279, 0.839, 0.303, 0.565),
        (5.12, 9.07, 10.14, 5.59, 8.35, 17.13, 10.34),
        (0.0395, 0.0259, -0.0461, 0.0362, 0.0262, -0.0210, 0.0036))
#: viscous (N m s/rad) and Coulomb (N m) friction identified from motor currents on a UR10e
_UR10E = ((21.3, 20.2, 10.4, 3.6, 2.5, 3.0), (12.5, 13.3, 5.0, 2.0, 2.7, 2.3))
#: the share of the UR10e friction left after UR's own compensation in the "ur_residual" preset
UR_RESIDUAL_SHARE = 0.2
FRICTION_PRESETS = ("panda_gaz2019", "ur_residual")
VELOCITY_SOURCES = ("measured", "difference")
TORQUE_FEEDBACK = ("commanded", "applied")


def _per_joint(name, x, n=None, positive=False, allow_inf=False):
    """x as float64, a scalar or a 1-D table (of n values when n is given); >= 0 (or > 0)."""
    a = _array(name, x)
    if a.ndim > 1:
        raise ParameterError(name, f"must be a scalar or one value per joint (got shape {a.shape})")
    if n is not None and a.ndim == 1 and a.shape != (n,):
        raise ParameterError(name, f"must be a scalar or {n} values, one per joint (got {a.shape[0]})")
    bad = ~np.isfinite(a) if not allow_inf else np.isnan(a)
    if np.any(bad):
        raise ParameterError(name, f"must be finite (got {a.tolist()})")
    if np.any(a <= 0 if positive else a < 0):
        raise ParameterError(name, f"must be {'> 0' if positive else '>= 0'} (got {a.tolist()})")
    return a if n is None else np.broadcast_to(a, (n,)).copy()


def _signed(x, n=None):
    """The sigmoid's phi3 (rad/s, any sign): a scalar or a table (of n values when given), finite."""
    a = _array("sigmoid phi3", x)
    if a.ndim > 1 or (n is not None and a.ndim == 1 and a.shape != (n,)):
        raise ParameterError("sigmoid phi3", f"must be a scalar or one value per joint{f' ({n})' if n else ''} "
                                             f"(got shape {a.shape})")
    if not np.all(np.isfinite(a)):
        raise ParameterError("sigmoid phi3", f"must be finite (got {a.tolist()})")
    return a if n is None else np.broadcast_to(a, (n,)).copy()


def _array(name, x):
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(name, f"must be a number or a table of numbers (got {x!r})") from None


def _number(name, x, minimum=0.0):
    """A real number >= minimum (not a bool), as float: ParameterError naming ``name``."""
    ok = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
    if not ok or not np.isfinite(x) or x < minimum:
        raise ParameterError(name, f"must be a finite number >= {minimum:g} (got {x!r})")
    return float(x)


@dataclass(frozen=True)
class Friction:
    """Joint friction in the plant (``sim._nonideal`` contract 3), per joint or one value for all:
    ``viscous`` F_v (N m s/rad), ``coulomb`` F_c (N m) with the smooth sign tanh(q̇/``epsilon``)
    (rad/s), ``stribeck`` F_s (N m) decaying over ``stribeck_velocity`` v_s (rad/s), and the sigmoid
    model's ``sigmoid = (phi1, phi2, phi3)`` tables (N m, s/rad, rad/s) or None."""

    viscous: object = 0.0
    coulomb: object = 0.0
    epsilon: object = 0.05
    stribeck: object = 0.0
    stribeck_velocity: object = 0.1
    sigmoid: tuple | None = None
    scale: float = 1.0  # every torque above multiplied by this (levels of one preset)

    def __post_init__(self):
        for name in ("viscous", "coulomb", "stribeck"):
            _per_joint(name, getattr(self, name))
        for name in ("epsilon", "stribeck_velocity"):
            _per_joint(name, getattr(self, name), positive=True)
        _number("scale", self.scale)
        if self.sigmoid is not None:
            if not isinstance(self.sigmoid, (tuple, list)) or len(self.sigmoid) != 3:
                raise ParameterError("sigmoid", f"must be three tables (phi1, phi2, phi3) (got {self.sigmoid!r})")
            _per_joint("sigmoid phi1", self.sigmoid[0])
            _per_joint("sigmoid phi2", self.sigmoid[1], positive=True)
            _signed(self.sigmoid[2])

    @classmethod
    def preset(cls, name: str, n: int, scale: float = 1.0, epsilon=0.05) -> "Friction":
        """A named friction model (contract 4) for an arm of n joints."""
        if name == "panda_gaz2019":
            if n != 7:
                raise ParameterError("preset", f"'panda_gaz2019' is the Panda's 7 joints' friction; this arm has {n}")
            return cls(sigmoid=_GAZ, scale=scale)
        if name == "ur_residual":
            if n != 6:
                raise ParameterError("preset", f"'ur_residual' is a UR arm's 6 joints' friction; this arm has {n}")
            fv, fc = (tuple(UR_RESIDUAL_SHARE * x for x in t) for t in _UR10E)
            return cls(viscous=fv, coulomb=fc, epsilon=epsilon, scale=scale)
        raise ParameterError("preset", f"unknown friction preset {name!r}; expected one of {', '.join(FRICTION_PRESETS)}")

    def tables(self, n: int) -> tuple:
        """(fv, fc, eps, fs, vs, s1, s2, s3), each n values, the scale applied."""
        s = float(self.scale)
        fv, fc, fs = (s * _per_joint(k, getattr(self, k), n) for k in ("viscous", "coulomb", "stribeck"))
        eps = _per_joint("epsilon", self.epsilon, n, positive=True)
        vs = _per_joint("stribeck_velocity", self.stribeck_velocity, n, positive=True)
        if self.sigmoid is None:
            s1, s2, s3 = np.zeros(n), np.ones(n), np.zeros(n)
        else:
            s1 = s * _per_joint("sigmoid phi1", self.sigmoid[0], n)
            s2 = _per_joint("sigmoid phi2", self.sigmoid[1], n, positive=True)
            s3 = _signed(self.sigmoid[2], n)
        return fv, fc, eps, fs, vs, s1, s2, s3

    def torque(self, dq, n: int | None = None) -> np.ndarray:
        """The friction torque at joint velocities ``dq`` (the plant's, by the compiled kernel)."""
        dq = np.ascontiguousarray(dq, dtype=np.float64)
        if dq.ndim != 1 or (n is not None and dq.shape != (n,)):
            raise ValueError(f"dq must be one velocity per joint{f' ({n})' if n is not None else ''} "
                             f"(got shape {dq.shape})")
        st = NonIdealities(friction=self).bundle(dq.shape[0], 1.0, 1.0)
        out = np.empty(dq.shape[0])
        NI.friction_py(st, dq, out)
        return out

    def stiffness(self, n: int) -> np.ndarray:
        """The largest slope d tau_f / d q̇ per joint (N m s/rad): what limits the integration step."""
        fv, fc, eps, fs, vs, s1, s2, s3 = self.tables(n)
        return fv + (fc + fs) / eps + s1 * s2 / 4.0


@dataclass(frozen=True)
class Actuator:
    """``torque_limit`` (N m, the plant-side saturation), ``rate_limit`` (N m/s on the command),
    ``lag`` (s, the time constant of a first-order actuator); None / 0: off."""

    torque_limit: object = None
    rate_limit: object = None
    lag: float = 0.0

    def __post_init__(self):
        if self.torque_limit is not None:
            _per_joint("torque_limit", self.torque_limit, positive=True, allow_inf=True)
        if self.rate_limit is not None:
            _per_joint("rate_limit", self.rate_limit, positive=True, allow_inf=True)
        _number("lag", self.lag)


@dataclass(frozen=True)
class CommandTiming:
    """``delay``: the torque computed at t_k acts from t_{k+d} (d control periods, whole, >= 0);
    ``drop_rate``: the share of commands lost (the actuator keeps the last one received)."""

    delay: int = 0
    drop_rate: float = 0.0

    def __post_init__(self):
        if _number("delay", self.delay) != int(self.delay):
            raise ParameterError("delay", f"must be a whole number of control periods >= 0 (got {self.delay!r})")
        if not (_number("drop_rate", self.drop_rate) < 1):
            raise ParameterError("drop_rate", f"must be in [0, 1) (got {self.drop_rate!r})")


@dataclass(frozen=True)
class Sensors:
    """``encoder_counts`` per revolution (None: exact q); ``velocity`` "measured" (q̇ with its
    noise) or "difference" (filtered backward difference of the measured q, ``velocity_cutoff`` Hz,
    None: unfiltered); ``torque_noise`` (N m, std) on the torque the measured criterion reads as
    applied, which is the command (``torque_feedback = "commanded"``) or the actuator's output
    (``"applied"``)."""

    encoder_counts: object = None
    velocity: str = "measured"
    velocity_cutoff: float | None = None
    torque_noise: object = 0.0
    torque_feedback: str = "commanded"

    def __post_init__(self):
        if self.encoder_counts is not None:
            _per_joint("encoder_counts", self.encoder_counts, positive=True)
            if np.any(np.asarray(self.encoder_counts, float) < 1):
                raise ParameterError("encoder_counts", f"must be >= 1 count per revolution (got {self.encoder_counts!r})")
        if self.velocity not in VELOCITY_SOURCES:
            raise ParameterError("velocity", f"must be one of {', '.join(VELOCITY_SOURCES)} (got {self.velocity!r})")
        if self.velocity_cutoff is not None and not _number("velocity_cutoff", self.velocity_cutoff) > 0:
            raise ParameterError("velocity_cutoff", f"must be > 0 Hz (got {self.velocity_cutoff!r})")
        _per_joint("torque_noise", self.torque_noise)
        if self.torque_feedback not in TORQUE_FEEDBACK:
            raise ParameterError("torque_feedback",
                                 f"must be one of {', '.join(TORQUE_FEEDBACK)} (got {self.torque_feedback!r})")


@dataclass(frozen=True)
class NonIdealities:
    """The run's non-idealities (each None: off) and the ``seed`` of their random parts."""

    friction: Friction | None = None
    actuator: Actuator | None = None
    timing: CommandTiming | None = None
    sensors: Sensors | None = None
    seed: int = 0
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def active(self) -> bool:
        return any(x is not None for x in (self.friction, self.actuator, self.timing, self.sensors))

    def bundle(self, n: int, period: float, dt: float) -> NI.Stage:
        """The compiled constants for n joints, control period T and integration step dt
        (ParameterError naming the field: a table of the wrong length, a cut-off above Nyquist)."""
        key = (n, float(period), float(dt))
        if key not in self._cache:
            self._cache[key] = self._bundle(n, float(period), float(dt))
        return self._cache[key]

    def _bundle(self, n, T, dt) -> NI.Stage:
        fr = self.friction
        fric = fr.tables(n) if fr is not None else (np.zeros(n), np.zeros(n), np.ones(n), np.zeros(n), np.ones(n),
                                                    np.zeros(n), np.ones(n), np.zeros(n))
        a = self.actuator or Actuator()
        lim = np.full(n, np.inf) if a.torque_limit is None else _per_joint("torque_limit", a.torque_limit, n, True, True)
        rate = np.full(n, np.inf) if a.rate_limit is None else _per_joint("rate_limit", a.rate_limit, n, True, True)
        alpha = float(np.exp(-dt / a.lag)) if a.lag > 0 else 0.0
        lag_mean = float((1.0 - alpha) * a.lag / dt) if a.lag > 0 else 0.0
        tm = self.timing or CommandTiming()
        sn = self.sensors or Sensors()
        quant = (np.zeros(n) if sn.encoder_counts is None
                 else 2.0 * np.pi / _per_joint("encoder_counts", sn.encoder_counts, n, positive=True))
        diff_a = 0.0
        if sn.velocity_cutoff is not None:
            if sn.velocity != "difference":
                raise ParameterError("velocity_cutoff", "needs velocity = \"difference\" (the filter of the difference)")
            if sn.velocity_cutoff >= 0.5 / T:
                raise ParameterError("velocity_cutoff", f"must be below the Nyquist frequency 1/(2T) = {0.5 / T:g} Hz "
                                                        f"(got {sn.velocity_cutoff:g} Hz)")
            diff_a = float(np.exp(-2.0 * np.pi * sn.velocity_cutoff * T))
        noise = np.broadcast_to(_per_joint("torque_noise", sn.torque_noise, n), (n,))
        actuate = self.actuator is not None or self.timing is not None
        return NI.Stage(self.active, fr is not None, *(np.ascontiguousarray(x, np.float64) for x in fric),
                        actuate, int(tm.delay), bool(np.any(np.isfinite(rate))), rate * T,
                        bool(np.any(np.isfinite(lim))), lim, a.lag > 0, alpha, lag_mean,
                        sn.encoder_counts is not None, quant, sn.velocity == "difference", diff_a, float(T),
                        bool(np.any(noise > 0)) or sn.torque_feedback == "applied", sn.torque_feedback == "applied")

    def new_carry(self, n: int) -> NI.Carry:
        d = int((self.timing or CommandTiming()).delay)
        z = lambda *shape: np.zeros(shape)  # noqa: E731
        return NI.Carry(z(d + 1, n), z(n), z(n), z(n), z(n), z(n), z(n), z(n), z(2, n), z(2, n), z(9, n))

    def logged(self) -> tuple:
        """Which extra signals a trajectory carries: (tau_applied, tau_friction, q_meas/dq_meas)."""
        return (self.actuator is not None or self.timing is not None, self.friction is not None,
                self.sensors is not None)

    def extra_signals(self) -> tuple:
        """The names of the trajectory's extra signals, in column order (:data:`EXTRA_SIGNALS`)."""
        applied, fric, meas = self.logged()
        return tuple(name for name, on in zip(EXTRA_SIGNALS, (applied, fric, meas, meas)) if on)

    def feed_segments(self, n_samples: int, n: int, segment: int, log: bool = True):
        """``(k0, Feed)`` per segment of at most ``segment`` samples (contract 3), with the
        log arrays of the logged signals (``log``: 0 rows for all when False)."""
        drop_rate = (self.timing or CommandTiming()).drop_rate
        sn = self.sensors or Sensors()
        sigma = np.broadcast_to(_per_joint("torque_noise", sn.torque_noise, n), (n,))
        r_drop = np.random.default_rng((int(self.seed), 1))
        r_tau = np.random.default_rng((int(self.seed), 2))
        applied, fric, meas = self.logged() if log else (False, False, False)
        for k0 in range(0, int(n_samples), int(segment)):
            rows = min(int(segment), int(n_samples) - k0)
            drop = r_drop.random(rows) < drop_rate if drop_rate > 0 else np.zeros(0, np.bool_)
            noise = r_tau.standard_normal((rows, n)) * sigma if np.any(sigma > 0) else np.zeros((0, n))
            z = lambda on: np.full((rows if on else 0, n), np.nan)  # noqa: E731
            yield k0, NI.Feed(drop, noise, z(applied), z(fric), z(meas), z(meas))

    def check_run(self, n_samples: int) -> None:
        """A delay of at least the run's samples acts never: ParameterError naming it."""
        d = int((self.timing or CommandTiming()).delay)
        if d >= n_samples:
            raise ParameterError("delay", f"of {d} control periods is not shorter than the run ({n_samples} periods)")


#: the extra trajectory columns of each logged signal (``Trajectory.extras``)
EXTRA_SIGNALS = ("tau_applied", "tau_friction", "q_meas", "dq_meas")


def extras_of(feed: NI.Feed, rows: slice) -> dict:
    """The logged extra signals of a call (those with rows), for ``Trajectory.extras``."""
    out = {}
    for name in EXTRA_SIGNALS:
        a = getattr(feed, name)
        if a.shape[0]:
            out[name] = a[rows]
    return out
