"""The one registry of named choices: every kind string of hsmc and its compiled code.

Config (the allowed values of each ``kind`` field), scenario (which object a name
builds) and the compiled engine (the integer it dispatches on) all read these tables;
no other module spells a kind string or a code.

1. A :class:`Choices` maps names to small integers, in a fixed order (the codes are
   part of the compiled engine's contract, never renumbered).
2. ``CHOICE.code("name")`` gives the code and raises ``ValueError`` naming the valid
   names; ``CHOICE.names`` is the tuple of names (for config literals and messages).
3. Module-level ``*_CODE`` constants are what compiled code compares against (numba
   freezes module globals at compile time).
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Literal

__all__ = ["Choices", "CONTROLLER", "BOUNDARY", "SUPERVISOR", "JUDGE", "CRITERION", "INSTRUMENTS", "REFERENCE", "CANDIDATES",
           "ROBOT_FORM", "PLANT_ENGINE", "ROBOT", "PAYLOAD_PARAMETERS", "PATH", "GAINS", "TRIP", "SAFE_ACTION"]


class Choices:
    """An ordered, immutable name -> code table for one concept."""

    def __init__(self, concept: str, *names: str):
        self.concept = concept
        self.names = tuple(names)
        self._codes = MappingProxyType({name: i for i, name in enumerate(names)})

    def code(self, name: str) -> int:
        """The compiled code of ``name`` (ValueError naming the valid names if unknown)."""
        try:
            return self._codes[name]
        except (KeyError, TypeError):
            raise ValueError(f"unknown {self.concept} {name!r}; expected one of {', '.join(self.names)}") from None

    def name(self, code: int) -> str:
        return self.names[code]

    def literal(self, *subset: str):
        """``typing.Literal`` over all names (or a checked subset): for config fields."""
        for s in subset:
            self.code(s)
        return Literal[subset or self.names]  # type: ignore[valid-type]

    def __contains__(self, name) -> bool:
        return name in self._codes

    def __iter__(self):
        return iter(self.names)

    def __repr__(self) -> str:
        return f"Choices({self.concept!r}, {', '.join(self.names)})"


#: controller laws (eq. 2/5); "smc" is adaptive SMC with Gamma = 0 and no Omega in the engine; after
#: "hybrid", the baselines of docs/method.md "Baselines" (each a numpy law on the general path and a compiled
#: sample in control/_baselines.py; computed_torque_nominal is the built-in law with a fixed estimate):
#: appended, never renumbered
CONTROLLER = Choices("controller kind", "computed_torque", "smc", "adaptive_smc", "hybrid", "pd_gravity",
                     "computed_torque_nominal", "super_twisting", "switching_tuning", "composite_adaptive",
                     "concurrent_learning")
#: switching function sw(S/phi): sgn (eq. 2), sat (boundary layer), identity (Section II.A regulator)
BOUNDARY = Choices("boundary", "sign", "sat", "linear")
#: Algorithm 1 (pre-routed) and Algorithm 2 (instantaneous)
SUPERVISOR = Choices("supervisor algorithm", "alg1", "alg2")
#: which law the resetting inequality judges: the torque in the loop, or the candidate's own
JUDGE = Choices("judge", "estimate", "candidate")
#: resetting criteria: the simulation-only oracle, or the measured monitor
CRITERION = Choices("criterion kind", "oracle", "measured")
#: the measured criterion's fit of its moments: least squares, or instruments at the reference (control._step 2d)
INSTRUMENTS = Choices("criterion instruments", "none", "reference")
#: reference trajectories
REFERENCE = Choices("reference kind", "square_prefilter", "sinusoid", "sampled", "point_to_point")
#: candidate families
CANDIDATES = Choices("candidate family kind", "diagonal", "grid", "list")
#: compiled robot dynamics the engine can run: the analytic arm of eq. (4), a serial chain
ROBOT_FORM = Choices("compiled robot form", "two_link_planar", "serial_chain")
#: who integrates the plant: hsmc's compiled dynamics, or MuJoCo ("hsmc" is the old name of "analytic")
PLANT_ENGINE = Choices("plant engine", "analytic", "mujoco", "hsmc")
#: robots by name (a URDF path is the other way to give one)
ROBOT = Choices("robot", "two_link_planar", "ur5", "panda")
#: what is unknown about a payload
PAYLOAD_PARAMETERS = Choices("payload parameters", "mass", "mass_com", "inertia")
#: how the config's gains are read: as given (N m s/rad ...) or per unit of inertia
GAINS = Choices("gains", "given", "scaled")
#: simulation paths
PATH = Choices("simulation path", "auto", "fast", "general")
#: why the safety layer of a real-time controller took over (hsmc.deploy; code 0: it did not)
TRIP = Choices("trip reason", "none", "nonfinite_input", "measurement_range", "time_backwards", "time_early",
               "time_late", "stale_measurement", "position_limit", "velocity_limit", "tracking_error",
               "nonfinite_output", "torque_limit", "torque_rate", "reference_end", "watchdog", "stopped")
#: what the safety layer does once it took over: hold with damping, or ramp the torque to zero
SAFE_ACTION = Choices("safe action", "damp", "ramp")

# codes for compiled code (numba reads module globals as compile-time constants)
CTRL_COMPUTED_TORQUE = CONTROLLER.code("computed_torque")
CTRL_SMC = CONTROLLER.code("smc")
CTRL_ADAPTIVE = CONTROLLER.code("adaptive_smc")
CTRL_HYBRID = CONTROLLER.code("hybrid")
CTRL_PD_GRAVITY = CONTROLLER.code("pd_gravity")
CTRL_SUPER_TWISTING = CONTROLLER.code("super_twisting")
CTRL_SWITCHING_TUNING = CONTROLLER.code("switching_tuning")
CTRL_COMPOSITE = CONTROLLER.code("composite_adaptive")
CTRL_CONCURRENT = CONTROLLER.code("concurrent_learning")
BOUNDARY_SIGN = BOUNDARY.code("sign")
BOUNDARY_SAT = BOUNDARY.code("sat")
BOUNDARY_LINEAR = BOUNDARY.code("linear")
SUP_ALG1 = SUPERVISOR.code("alg1")
SUP_ALG2 = SUPERVISOR.code("alg2")
JUDGE_ESTIMATE = JUDGE.code("estimate")
JUDGE_CANDIDATE = JUDGE.code("candidate")
CRIT_ORACLE = CRITERION.code("oracle")
CRIT_MEASURED = CRITERION.code("measured")
FORM_TWOLINK = ROBOT_FORM.code("two_link_planar")
FORM_CHAIN = ROBOT_FORM.code("serial_chain")
TRIP_NONE = TRIP.code("none")
TRIP_NONFINITE_INPUT = TRIP.code("nonfinite_input")
TRIP_MEASUREMENT_RANGE = TRIP.code("measurement_range")
TRIP_TIME_BACKWARDS = TRIP.code("time_backwards")
TRIP_TIME_EARLY = TRIP.code("time_early")
TRIP_TIME_LATE = TRIP.code("time_late")
TRIP_STALE = TRIP.code("stale_measurement")
TRIP_POSITION = TRIP.code("position_limit")
TRIP_VELOCITY = TRIP.code("velocity_limit")
TRIP_TRACKING = TRIP.code("tracking_error")
TRIP_NONFINITE_OUTPUT = TRIP.code("nonfinite_output")
TRIP_TORQUE = TRIP.code("torque_limit")
TRIP_TORQUE_RATE = TRIP.code("torque_rate")
TRIP_REFERENCE_END = TRIP.code("reference_end")
TRIP_WATCHDOG = TRIP.code("watchdog")
TRIP_STOPPED = TRIP.code("stopped")
ACTION_DAMP = SAFE_ACTION.code("damp")
ACTION_RAMP = SAFE_ACTION.code("ramp")
