"""Scenario configuration: the TOML schema, validated whole before anything runs.

Two stages, each error naming the field (``ConfigError.field``) and what is wrong:

1. pydantic parses types, unknown keys and single-field bounds (dt > 0, phi > 0, ...);
2. :func:`check_consistency` checks what spans fields: vector lengths against the
   robot's n joints and p parameters, Omega (lower <= upper), the control period a whole
   number of integration steps, a positive-definite plant at t = 0 and after each event.

The format is documented in README.md ("Config format") and configs/*.toml.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated, Literal, Union  # noqa: F401  (Literal: pydantic resolves the aliases)

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .._errors import ConfigError, ParameterError
from ..registry import (BOUNDARY, CANDIDATES, CONTROLLER, CRITERION, GAINS, INSTRUMENTS, JUDGE, PATH,
                        PAYLOAD_PARAMETERS, PLANT_ENGINE, REFERENCE, ROBOT, SAFE_ACTION, SUPERVISOR)

__all__ = ["ScenarioConfig", "ConfigError", "load_config", "parse_config", "apply_settings", "read_toml"]

#: limits checked up front, so that whatever ``validate`` accepts ``run`` can run
MAX_SAMPLES = 2.0e8  # control samples per run
MAX_SUBSTEPS = 1.0e5  # integration steps per control sample
MAX_CANDIDATES = 1.0e6
MAX_TRAJECTORY_BYTES = 8 * 2**30  # the logged trajectory of one run

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
Vector = Union[float, list[float]]

# the allowed names of each kind field: the registry's (hsmc.registry)
_Boundary_Sat_Sign = BOUNDARY.literal("sat", "sign")
_Candidates = CANDIDATES.literal()
_Controller_AdaptiveSmc = CONTROLLER.literal("adaptive_smc")
_Controller_ComputedTorque = CONTROLLER.literal("computed_torque")
_Controller_Hybrid = CONTROLLER.literal("hybrid")
_Controller_Smc = CONTROLLER.literal("smc")
_Controller_PdGravity = CONTROLLER.literal("pd_gravity")
_Controller_ComputedTorqueNominal = CONTROLLER.literal("computed_torque_nominal")
_Controller_SuperTwisting = CONTROLLER.literal("super_twisting")
_Controller_SwitchingTuning = CONTROLLER.literal("switching_tuning")
_Controller_CompositeAdaptive = CONTROLLER.literal("composite_adaptive")
_Controller_ConcurrentLearning = CONTROLLER.literal("concurrent_learning")
_Criterion = CRITERION.literal()
_Judge = JUDGE.literal()
_Path = PATH.literal()
_PlantEngine = PLANT_ENGINE.literal()
_Robot = ROBOT.literal()
_PayloadParameters = PAYLOAD_PARAMETERS.literal()
_GainsMode = GAINS.literal()
_Reference_Sampled = REFERENCE.literal("sampled")
_Reference_Sinusoid = REFERENCE.literal("sinusoid")
_Reference_SquarePrefilter = REFERENCE.literal("square_prefilter")
_Reference_PointToPoint = REFERENCE.literal("point_to_point")
_Supervisor = SUPERVISOR.literal()
_SafeAction = SAFE_ACTION.literal()


class _Strict(BaseModel):
    # strict: no silent "5" -> 5.0 or true -> 1.0 (ints are still floats); no inf or nan
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class URDFRobotConfig(_Strict):
    urdf: str  # relative to the config file
    joints: list[str] | None = None  # keep these joints, in chain order; the others are locked at neutral


class ExampleRobotConfig(_Strict):
    example: str  # a robot of example-robot-data by name ("xarm7", "kinova", ...)
    joints: list[str] | None = None  # keep these joints, in chain order; the others are locked at neutral


class PayloadConfig(_Strict):
    frame: str | None = None  # a frame of the URDF; None: the last joint's (the tool flange)
    parameters: _PayloadParameters = "mass"  # mass | mass_com | inertia
    com: Annotated[list[float], Field(min_length=3, max_length=3)] = [0.0, 0.0, 0.0]  # m, in frame (mass only)


class FrictionConfig(_Strict):
    """Joint friction in the plant (sim.nonideal.Friction); a preset's tables, any given field replacing its own."""
    preset: Literal["panda_gaz2019", "ur_residual"] | None = None
    scale: NonNegFloat = 1.0  # every friction torque times this (levels of one model)
    viscous: Vector | None = None  # N m s/rad
    coulomb: Vector | None = None  # N m, with the smooth sign tanh(dq / epsilon)
    epsilon: Vector | None = None  # rad/s, > 0 (default 0.05)
    stribeck: Vector | None = None  # N m, the static excess over coulomb
    stribeck_velocity: Vector | None = None  # rad/s, > 0 (default 0.1)
    sigmoid: list[Vector] | None = None  # [phi1 (N m), phi2 (s/rad), phi3 (rad/s)], Gaz et al. 2019


class ActuatorConfig(_Strict):
    torque_limit: Union[Vector, Literal["urdf"], None] = None  # N m; "urdf": the URDF's effort limits
    rate_limit: Vector | None = None  # N m/s on the command
    lag_ms: NonNegFloat = 0.0  # ms, the first-order actuator's time constant


class TimingConfig(_Strict):
    delay: Annotated[int, Field(ge=0)] = 0  # control periods: the torque of t_k acts from t_{k+d}
    drop_rate: Annotated[float, Field(ge=0, lt=1)] = 0.0  # the share of commands lost (seeded)


class SensorsConfig(_Strict):
    encoder_counts: Union[Annotated[int, Field(ge=1)], list[Annotated[int, Field(ge=1)]], None] = None  # per revolution
    velocity: Literal["measured", "difference"] = "measured"  # "difference": filtered difference of the measured q
    velocity_cutoff: PositiveFloat | None = None  # Hz, the difference's low-pass (None: unfiltered)
    torque_noise: Vector = 0.0  # N m, std, on the torque the measured criterion reads
    torque_feedback: Literal["commanded", "applied"] = "commanded"  # what that torque is


class LoadConfig(_Strict):
    """``[plant.load]``: the plant's actual load when it is not the point mass the model assumes
    (URDF arms with ``payload.parameters = "mass"``): a body of the mass theta (events too),
    its centre of mass at ``com`` and its inertia about it m diag(gyration^2)."""

    com: Annotated[list[float], Field(min_length=3, max_length=3)] | None = None  # m, in the payload's frame
    gyration: Annotated[list[float], Field(min_length=3, max_length=3)] = [0.0, 0.0, 0.0]  # m, radii about the COM


class PlantConfig(_Strict):
    robot: Union[_Robot, URDFRobotConfig, ExampleRobotConfig] = "two_link_planar"
    engine: _PlantEngine = "analytic"  # who integrates the plant: hsmc's compiled dynamics or MuJoCo
    payload: PayloadConfig | None = None  # URDF arms: the unknown load (default: its mass, on the flange)
    links: list[str] | None = None  # URDF arms: or these links' inertial parameters
    theta: Vector | None = None  # the uncertain parameters' true values at t = 0 (None: the robot's own)
    q0: Vector | None = None  # None: the paper's (2, 2) for its arm, zeros for URDF arms
    dq0: Vector | None = None
    # "error": q0 or the reference beyond the URDF's position or velocity limits is refused; "warn": a warning
    limits: Literal["error", "warn"] = "error"
    # real-arm non-idealities (sim.nonideal, docs/nonidealities.md), each off when absent
    friction: FrictionConfig | None = None
    load: LoadConfig | None = None  # an extended load the model takes for a point mass (general path)
    actuator: ActuatorConfig | None = None
    timing: TimingConfig | None = None
    sensors: SensorsConfig | None = None


class SquareReference(_Strict):
    kind: _Reference_SquarePrefilter = "square_prefilter"
    amplitude: Vector = 1.0  # rad, scalar or per joint
    period: Vector = 8.0  # s, > 0
    wn: Vector = 2.0  # rad/s, > 0
    initial: Vector = 0.0


class PointToPointReference(_Strict):
    """Rest-to-rest minimum-jerk segments through joint-space via-points (sim.references.PointToPoint)."""

    kind: _Reference_PointToPoint
    points: list[list[float]]  # K x n, the first is q_d(0)
    times: list[float] | None = None  # K arrival times from 0; None: the shortest meeting vmax, amax
    vmax: Vector | None = None  # rad/s, per joint or scalar
    amax: Vector | None = None  # rad/s^2
    grid: PositiveFloat | None = None  # round computed durations up to this (default: the control period)


class SinusoidReference(_Strict):
    kind: _Reference_Sinusoid
    amplitude: Vector = 1.0
    omega: Vector = 1.0
    phase: Vector = 0.0
    offset: Vector = 0.0


class SampledReference(_Strict):
    kind: _Reference_Sampled
    file: str  # CSV with a header: t, q1, ..., qn; relative to the config file


ReferenceConfig = Annotated[Union[SquareReference, SinusoidReference, SampledReference, PointToPointReference],
                            Field(discriminator="kind")]


class CandidatesConfig(_Strict):
    kind: _Candidates = "diagonal"
    lower: Vector = -10.0
    upper: Vector = 10.0
    step: Vector = 0.5
    thetas: list[list[float]] | None = None
    k: Vector | None = None  # None: the base controller's own (per-joint) K
    phi: Vector | None = None  # None: the base controller's phi


class SupervisorConfig(_Strict):
    algorithm: _Supervisor = "alg2"
    dwell: PositiveFloat = 0.03
    sigma: NonNegFloat = 0.0
    dead_zone: NonNegFloat = 0.02
    judge: _Judge | None = None  # None: alg1 candidate, alg2 estimate
    max_passes: Annotated[int, Field(ge=1)] | None = None  # alg1 only: give up after this many passes
    # alg2 only, not in the paper (docs/method.md §7): re-evaluate the candidates by hysteresis on the
    # monitoring signal whenever the dwell has passed, with no |S| condition
    reevaluate: bool = False
    hysteresis: float = 0.2  # h in [0, 1): switch when E(best) + f^2 < (1 - h) (E(current) + f^2)
    hysteresis_floor: float = 0.0  # f >= 0, an RMS torque
    min_excitation: float = 0.0  # >= 0: RMS torque per unit parameter along the switch (0: no gate)
    switch_discount: float = 0.1  # in (0, 1]: the monitor's memory is multiplied by it at a switch
    detect_forgetting: float = 0.0  # >= 0, 1/s: change detection on a 1/rho_d memory (0: off)
    detect_ratio: float = 3.0  # > 0: a change when that memory's residual > (1 + ratio) x the monitor's


class CriterionConfig(_Strict):
    kind: _Criterion = "measured"
    filter_bandwidth: PositiveFloat = 20.0
    forgetting: NonNegFloat = 1.0
    regularization: PositiveFloat = 1e-2
    filter_order: Literal[1, 2] = 1  # 2: (a/(s+a))^2 filters, noise in q̇ no longer enters the regressor directly
    instruments: INSTRUMENTS.literal() = "none"  # "reference": an instrumental-variable fit (docs/method.md §7)


class _Gains(_Strict):
    gains: _GainsMode = "given"  # "scaled": kd and k are per unit of M_jj(q0) (docs/robots.md)
    lam: Vector = 2.0
    kd: Vector = 15.0
    k: Vector = 15.0
    phi: Vector = 0.7
    tau_max: Vector | None = None  # the outer Sat[.] of eq. (5); None: the URDF's effort limits, else none


class ComputedTorqueConfig(_Gains):
    kind: _Controller_ComputedTorque


class SMCConfig(_Gains):
    kind: _Controller_Smc
    boundary: _Boundary_Sat_Sign = "sat"
    theta_hat: Vector = 0.0


class ModelFrictionConfig(_Strict):
    """``[controller.friction]``: per-joint friction in the controller's model, adapted with
    projection alongside the payload (``models.friction_model``; docs/method.md §11)."""

    terms: Literal["viscous+coulomb", "viscous", "coulomb"] = "viscous+coulomb"
    epsilon: PositiveFloat = 0.05  # rad/s, the smooth sign tanh(dq / epsilon) (the plant's default)
    viscous_max: Vector = 10.0  # N m s/rad, Omega = [0, max] per joint (scalar or per joint)
    coulomb_max: Vector = 10.0  # N m
    viscous0: Vector = 0.0  # the initial estimates
    coulomb0: Vector = 0.0
    gamma_viscous: Vector = 10.0  # adaptation gains
    gamma_coulomb: Vector = 10.0
    delta: PositiveFloat = 0.05  # the projection's margin, as a share of each max


class AdaptiveConfig(_Gains):
    kind: _Controller_AdaptiveSmc
    boundary: _Boundary_Sat_Sign = "sat"
    gamma: Vector = 10.0
    theta_hat0: Vector = 0.0
    lower: Vector = -10.0
    upper: Vector = 10.0
    delta: Vector = 0.5
    friction: ModelFrictionConfig | None = None  # friction in the model (None: the rigid body's parameters only)


class HybridConfig(AdaptiveConfig):
    kind: _Controller_Hybrid  # type: ignore[assignment]
    adapt: bool = True
    candidates: CandidatesConfig = CandidatesConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    criterion: CriterionConfig = CriterionConfig()


# ----- the baselines (docs/method.md "Baselines"; control/pd_gravity.py, ...) -----------------------
class PDGravityConfig(_Strict):
    """PD plus gravity compensation with the nominal model: tau = g(q; theta_hat) - lam kd e - kd ė."""

    kind: _Controller_PdGravity
    gains: _GainsMode = "given"
    lam: Vector = 2.0  # Kp = lam Kd
    kd: Vector = 15.0
    tau_max: Vector | None = None
    theta_hat: Vector = 0.0  # the nominal model


class ComputedTorqueNominalConfig(_Gains):
    """computed_torque's law with the nominal model theta_hat in place of the plant's theta."""

    kind: _Controller_ComputedTorqueNominal
    theta_hat: Vector = 0.0


class SuperTwistingConfig(_Gains):
    """Super-twisting SMC with the nominal model; k1, k2 None: k1 = k / sqrt(phi), k2 = lam k."""

    kind: _Controller_SuperTwisting
    theta_hat: Vector = 0.0
    k1: Vector | None = None  # N m (s/rad)^(1/2)
    k2: Vector | None = None  # N m / s


class SwitchingTuningConfig(_Gains):
    """Narendra & Balakrishnan's switching and tuning over the hybrid's candidate table."""

    kind: _Controller_SwitchingTuning
    boundary: _Boundary_Sat_Sign = "sat"
    gamma: Vector = 10.0  # the adaptive models' (normalised) identification gain
    theta_hat0: Vector = 0.0
    lower: Vector = -10.0
    upper: Vector = 10.0
    delta: Vector = 0.5
    candidates: CandidatesConfig = CandidatesConfig()
    filter_bandwidth: PositiveFloat = 20.0  # rad/s, the measured criterion's filters
    alpha: NonNegFloat = 0.0  # weight of the instantaneous |e_i|^2 in J_i
    beta: NonNegFloat = 1.0  # weight of the forgotten integral
    forgetting: NonNegFloat = 1.0  # 1/s, the integral's forgetting rate
    hysteresis: NonNegFloat = 0.1  # switch when (1 + h) J_best < J_current
    dwell: NonNegFloat = 0.03  # s between switches
    free_running: bool = False  # add an adaptive model that is never re-initialised


class CompositeAdaptiveConfig(AdaptiveConfig):
    """Slotine & Li's composite adaptation: tracking and filtered-torque prediction errors, gain P(t)."""

    kind: _Controller_CompositeAdaptive  # type: ignore[assignment]
    filter_bandwidth: PositiveFloat = 20.0  # rad/s, the measured criterion's filters
    prediction_weight: NonNegFloat = 1.0  # w: 0 is tracking-error adaptation with the gain P(t)
    forgetting: NonNegFloat = 1.0  # 1/s, l0 of the bounded-gain forgetting
    gain_bound: PositiveFloat | None = None  # k0 >= |P(0)| = max(gamma); None: |P(0)|


class ConcurrentLearningConfig(AdaptiveConfig):
    """Integral concurrent learning: adaptive SMC plus a history stack of integrated regressor/torque pairs."""

    kind: _Controller_ConcurrentLearning  # type: ignore[assignment]
    window: PositiveFloat = 0.1  # s, the integration window (a whole number of control periods)
    stack_size: Annotated[int, Field(ge=1, le=10_000)] = 20
    cl_gain: NonNegFloat = 1.0  # k_cl
    record_period: PositiveFloat = 0.01  # s between offers to the stack
    novelty: NonNegFloat = 0.1  # a new pair must differ from the last by this share of its size (squared)
    min_norm: NonNegFloat = 1e-6  # pairs with |Yi|_F below are ignored


ControllerConfig = Annotated[Union[ComputedTorqueConfig, SMCConfig, AdaptiveConfig, HybridConfig, PDGravityConfig,
                                   ComputedTorqueNominalConfig, SuperTwistingConfig, SwitchingTuningConfig,
                                   CompositeAdaptiveConfig, ConcurrentLearningConfig],
                             Field(discriminator="kind")]


class NoiseConfig(_Strict):
    q: Vector = 0.0  # std of the q measurement noise, rad (scalar or per joint)
    dq: Vector = 0.0  # std of the dq measurement noise, rad/s
    seed: Annotated[int, Field(ge=0)] = 0


class SimulationConfig(_Strict):
    duration: PositiveFloat = 40.0
    dt: PositiveFloat = 0.001
    control_period: PositiveFloat = 0.001
    state_bound: PositiveFloat = 1000.0
    path: _Path = "auto"
    noise: NoiseConfig = NoiseConfig()


class EventConfig(_Strict):
    time: NonNegFloat
    theta: Vector


class MetricsConfig(_Strict):
    transient: NonNegFloat = 2.0
    windows: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = {}


class DeployConfig(_Strict):
    """[deploy]: the safety layer of a run on a robot or a rehearsal (hsmc.deploy.SafetyLimits, which
    checks the values; docs/deploy.md).  None: the robot's own limits (its URDF's), where it has them."""

    position_lower: Vector | None = None  # rad
    position_upper: Vector | None = None
    velocity: Vector | None = None  # rad/s
    effort: Vector | None = None  # N m
    position_margin: Vector = 0.05  # rad inside the position limits
    velocity_margin: Vector = 0.1  # rad/s below the velocity limits
    torque_rate: Vector | None = None  # N m/s on the command (None: no limit)
    torque_trip_excess: NonNegFloat = 0.25  # beyond (1 + this) x effort: trip (below: clip)
    rate_trip_excess: NonNegFloat = 1.0
    tracking_error: Vector = 0.5  # rad
    stale_samples: Annotated[int, Field(ge=0)] = 20  # the same q and dq this many samples (0: off)
    min_period_ratio: Annotated[float, Field(gt=0, le=1)] = 0.5  # a step sooner than this x T: early
    max_period_ratio: Annotated[float, Field(gt=1)] = 5.0  # later than this x T: late
    range_q: Vector | None = None  # |q| beyond: a sensor glitch
    range_dq: Vector | None = None
    safe_action: _SafeAction = "damp"
    damping: Vector | None = None  # N m s/rad (None: the controller's kd)
    ramp_time: NonNegFloat = 0.5  # s
    watchdog: PositiveFloat = 0.02  # s without a step
    log_samples: Annotated[int, Field(ge=0)] | None = None  # rows of the controller's log (None: the run's)


class ScenarioConfig(_Strict):
    name: str = "scenario"
    description: str = ""
    plant: PlantConfig = PlantConfig()
    reference: ReferenceConfig = SquareReference()
    controller: ControllerConfig
    simulation: SimulationConfig = SimulationConfig()
    events: list[EventConfig] = []
    metrics: MetricsConfig = MetricsConfig()
    deploy: DeployConfig | None = None  # None: hsmc.deploy's defaults

    def to_data(self, complete: bool = False) -> dict:
        """The config as JSON-able data, its identity (run ids, sweep identities): without a
        [deploy] table, and with the criterion's ``instruments = "none"``, it dumps as it did
        before they existed.  ``complete``: every field, the criterion's ``instruments`` too
        (what overrides are applied to).  No Python serializer runs inside pydantic's (which
        would turn a Ctrl-C there into a PydanticSerializationError)."""
        exclude: dict = {}
        if self.deploy is None:
            exclude["deploy"] = True
        criterion = getattr(self.controller, "criterion", None)
        if not complete and criterion is not None and criterion.instruments == "none":
            exclude["controller"] = {"criterion": {"instruments"}}
        return self.model_dump(mode="json", exclude=exclude or None)


def build_plant_robot(plant: PlantConfig, source=None, base_dir=None):
    """The robot of a ``[plant]`` table (``models.catalog.make_robot``), errors as ConfigError."""
    from ..models.catalog import RobotSpecError, make_robot
    robot = plant.robot if isinstance(plant.robot, str) else plant.robot.model_dump()
    payload = None if plant.payload is None else plant.payload.model_dump()
    try:
        return make_robot(robot, payload=payload, links=plant.links, base_dir=base_dir)
    except RobotSpecError as exc:
        raise ConfigError(f"plant.{exc.field}", exc.problem, source) from None


def build_load_plant(plant: PlantConfig, source=None, base_dir=None):
    """The plant of a ``[plant.load]`` table (the arm with the extended load; the model keeps
    the point mass of ``[plant.payload]``), or None without one; errors as ConfigError."""
    if plant.load is None:
        return None
    from ..models.catalog import RobotSpecError, make_robot
    if plant.robot == "two_link_planar":
        raise ConfigError("plant.load", "is for URDF arms (a payload on a frame)", source)
    if plant.engine == "mujoco":
        raise ConfigError("plant.load", "is hsmc's plant model: not with engine = \"mujoco\"", source)
    payload = (plant.payload or PayloadConfig()).model_dump()
    if plant.links is not None or payload["parameters"] != "mass":
        raise ConfigError("plant.load", "needs an uncertain payload mass (payload.parameters = \"mass\")", source)
    if plant.load.com is not None:
        payload["com"] = list(plant.load.com)
    payload["gyration"] = list(plant.load.gyration)
    try:
        robot = plant.robot if isinstance(plant.robot, str) else plant.robot.model_dump()
        return make_robot(robot, payload=payload, base_dir=base_dir)
    except RobotSpecError as exc:
        field = {"payload.com": "load.com", "payload.gyration": "load.gyration"}.get(exc.field, exc.field)
        raise ConfigError(f"plant.{field}", exc.problem, source) from None


def plant_defaults(robot) -> dict:
    """theta, q0, dq0 of a plant table that leaves them out."""
    if robot.name == "two_link_planar":
        return {"theta": [8.0, 8.0], "q0": [2.0, 2.0], "dq0": [0.0, 0.0]}
    return {"theta": robot.nominal_theta().tolist(), "q0": [0.0] * robot.n, "dq0": [0.0] * robot.n}


def plant_values(cfg, robot) -> dict:
    """The plant's theta, q0, dq0 with the robot's defaults filled in and scalars broadcast
    (theta to p values, q0 and dq0 to n)."""
    d = plant_defaults(robot)
    out = {}
    for k in d:
        v = getattr(cfg.plant, k)
        v = d[k] if v is None else v
        out[k] = [float(v)] * len(d[k]) if not isinstance(v, list) else list(v)
    return out


def _normalised(cfg, robot, pv):
    """The config with the plant's theta, q0, dq0 and the events' theta as full vectors
    (a scalar broadcast, a default filled in): what ``Scenario.to_dict`` shows and sweeps vary."""
    p = robot.p
    events = [ev if isinstance(ev.theta, list) else ev.model_copy(update={"theta": [float(ev.theta)] * p})
              for ev in cfg.events]
    plant = cfg.plant.model_copy(update={k: pv[k] for k in ("theta", "q0", "dq0")})
    return cfg.model_copy(update={"plant": plant, "events": events})


_UNION_MEMBERS = {"float", "int", "str", "bool", "list[float]", "list[list[float]]", "function-after[check(), float]"}


def _loc(loc) -> str:
    parts = []
    for item in loc:
        if isinstance(item, str) and (item in _UNION_MEMBERS or item.startswith(("list[", "function-", "literal[", "constrained-"))
                                      or item in ("URDFRobotConfig", "ExampleRobotConfig")):
            continue  # pydantic names the union member it tried; not a user-visible key
        if isinstance(item, int):
            parts[-1] = f"{parts[-1]}[{item}]" if parts else f"[{item}]"
        elif item in REFERENCE.names + CONTROLLER.names and parts and parts[-1] in ("reference", "controller"):
            continue  # discriminator tags are not user-visible keys
        else:
            parts.append(str(item))
    return ".".join(parts) or "(top level)"


def parse_config(data: dict, source: str | None = None, base_dir: Path | None = None) -> ScenarioConfig:
    """Validate a config dict (as read from TOML); raise :class:`ConfigError`."""
    _check_kind_tables(data, source)
    try:
        cfg = ScenarioConfig.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # in a scalar-or-vector field pydantic reports one error per union member: the
        # first is the scalar's ("should be a valid number"), the clearest for a user
        err = errors[0]
        if isinstance(err.get("input"), list):  # a vector was given: report the vector member's error
            err = next((x for x in errors if any(str(p).startswith("list[") for p in x["loc"])), err)
        msg = err["msg"]
        loc = _loc(err["loc"])
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = f"{loc}.kind"
            tag = err.get("ctx", {}).get("tag")
            msg = (f"unknown kind {tag!r}; expected one of {err['ctx']['expected_tags']}" if tag is not None
                   else "required key is missing")
            raise ConfigError(loc, msg, source) from None
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif "input" in err:
            msg = f"{msg} (got {err['input']!r})"
        raise ConfigError(loc, msg, source) from None
    return check_consistency(cfg, source, base_dir)


def _kind_fields(union, kind):
    """The fields of the member of a tagged union whose ``kind`` is ``kind`` (None: unknown kind)."""
    import typing
    for model in typing.get_args(typing.get_args(union)[0]):
        if kind in typing.get_args(model.model_fields["kind"].annotation):
            return set(model.model_fields)
    return None


def _check_kind_tables(data, source) -> None:
    """A ``kind`` changed without the keys of the old kind removed: one line naming all of them
    and the kinds they belong to (pydantic would report them one at a time)."""
    for section, union in (("controller", ControllerConfig), ("reference", ReferenceConfig)):
        table = data.get(section) if isinstance(data, dict) else None
        if not isinstance(table, dict) or not isinstance(table.get("kind"), str):
            continue
        fields = _kind_fields(union, table["kind"])
        if fields is None:
            continue
        import typing
        others = {}
        for model in typing.get_args(typing.get_args(union)[0]):
            for name in model.model_fields:
                others.setdefault(name, []).extend(typing.get_args(model.model_fields["kind"].annotation))
        stray = [k for k in table if k not in fields and k in others]
        if stray:
            owners = sorted({o for k in stray for o in others[k]})
            raise ConfigError(f"{section}.kind", f"kind = {table['kind']!r} does not take {', '.join(stray)} "
                              f"(keys of kind {' / '.join(map(repr, owners))}); remove them", source)


def read_toml(path) -> dict:
    """The data of a TOML config file (ConfigError for a missing, non-UTF-8 or invalid file)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError("(file)", f"no such config file: {path}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError("(file)", "not a UTF-8 text file", str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", f"not valid TOML: {exc}", str(path)) from None


def parse_setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` of ``--set``: a dotted key (numbers index lists, ``events.0.time``) and a
    TOML value (``[1.0, 2.0]``, ``true``, ``"sign"``; a bare word is a string:
    ``controller.kind=adaptive_smc``).  ConfigError naming ``--set`` if not one."""
    key, sep, value = str(text).partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", f"expected KEY=VALUE with a dotted config key, e.g. plant.theta=[4.0, 4.0] "
                                   f"(got {text!r})")
    if not value:
        raise ConfigError(f"--set {key}", "needs a value after '='")
    try:
        return key, tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        if value.replace("_", "").replace("-", "").isalnum():
            return key, value  # a bare word: a kind or a name
        raise ConfigError(f"--set {key}", f"{value!r} is not a TOML value (a number, [a, b], true, \"text\")") from None


def apply_settings(data: dict, settings) -> dict:
    """``data`` (a config's raw TOML data, changed in place and returned) with each ``--set
    KEY=VALUE`` of ``settings`` applied in order: missing tables are created, a numeric
    part indexes a list (in range), the schema then validates the result as a whole."""
    for text in settings or ():
        key, value = parse_setting(text)
        parts = key.split(".")
        node = data
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            where = ".".join(parts[:i]) or "the top level"
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise ConfigError(f"--set {key}", f"{where} is a list of {len(node)}: index it with 0 .. "
                                                      f"{len(node) - 1} (got {part!r})")
                part = int(part)
            elif not isinstance(node, dict):
                raise ConfigError(f"--set {key}", f"{where} is {node!r}, not a table; set {where} as a whole")
            if last:
                node[part] = value
            else:
                if isinstance(node, dict) and part not in node:
                    node[part] = {}
                node = node[part]
    return data


def load_config(path, settings=()) -> ScenarioConfig:
    """Read and validate a TOML scenario file, with ``--set`` ``settings`` applied
    (:func:`apply_settings`); raise :class:`ConfigError`."""
    path = Path(path)
    data = apply_settings(read_toml(path), settings)
    return parse_config(data, str(path), path.parent)


#: parsed sampled references, by file version: a sweep's scenarios share one parse
def _length(field, value, size, source, what):
    if isinstance(value, list) and len(value) != size:
        raise ConfigError(field, f"must be a scalar or {size} values, one per {what} (got {len(value)})", source)


def check_consistency(cfg: ScenarioConfig, source=None, base_dir=None) -> ScenarioConfig:
    """Cross-field checks of the module docstring (stage 2); returns the config with the
    plant's and the events' vectors in full (``_normalised``)."""
    robot = build_plant_robot(cfg.plant, source, base_dir)
    n, p = robot.n, robot.p
    pl = plant_values(cfg, robot)
    for name, size, what in (("theta", p, "parameter"), ("q0", n, "joint"), ("dq0", n, "joint")):
        if len(pl[name]) != size:
            raise ConfigError(f"plant.{name}", f"must be a scalar or {size} values for {robot.name} "
                              f"(one per {what}; got {len(pl[name])})", source)
    if cfg.plant.engine == "mujoco" and robot.name != "two_link_planar" and cfg.plant.links is not None:
        raise ConfigError("plant.engine", "the MuJoCo plant supports a payload, not uncertain links", source)
    if build_load_plant(cfg.plant, source, base_dir) is not None and cfg.simulation.path == "fast":
        raise ConfigError("simulation.path", "\"fast\" runs one robot for plant and model; [plant.load] runs on "
                          "the general path (\"auto\" or \"general\")", source)
    _check_state_limits(cfg, robot, pl, source)
    try:
        robot.validate_theta(np.asarray(pl["theta"]))
    except ValueError as exc:
        raise ConfigError("plant.theta", f"not a physical plant: {exc}", source) from None
    sim = cfg.simulation
    _check_timing(sim, n, p, source)
    for name in ("q0", "dq0"):
        peak = float(np.max(np.abs(np.asarray(pl[name], float)), initial=0.0))
        if not peak <= sim.state_bound:
            raise ConfigError(f"plant.{name}", f"|{name}| = {peak:g} is beyond simulation.state_bound = "
                              f"{sim.state_bound:g} (the run would stop at once as diverged)", source)
    for name in ("q", "dq"):
        val = getattr(sim.noise, name)
        _length(f"simulation.noise.{name}", val, n, source, "joint")
        if np.any(np.asarray(val) < 0):
            raise ConfigError(f"simulation.noise.{name}", f"a standard deviation must be >= 0 (got {val})", source)
        if np.any(np.asarray(val) > sim.state_bound):
            raise ConfigError(f"simulation.noise.{name}", f"a standard deviation of {np.max(val):g} is beyond "
                              f"simulation.state_bound = {sim.state_bound:g}", source)
    for i, ev in enumerate(cfg.events):
        if isinstance(ev.theta, list) and len(ev.theta) != p:
            raise ConfigError(f"events[{i}].theta", f"must be a scalar or {p} values (got {len(ev.theta)})", source)
        if ev.time > sim.duration:
            raise ConfigError(f"events[{i}].time", f"{ev.time:g} s is after the end of the run ({sim.duration:g} s)", source)
        try:
            robot.validate_theta(np.broadcast_to(np.asarray(ev.theta, float), (p,)))
        except ValueError as exc:
            raise ConfigError(f"events[{i}].theta", f"not a physical plant: {exc}", source) from None
    for name in ("position_lower", "position_upper", "velocity", "effort", "position_margin", "velocity_margin",
                 "torque_rate", "tracking_error", "range_q", "range_dq", "damping"):
        _length(f"deploy.{name}", getattr(cfg.deploy or DeployConfig(), name), n, source, "joint")
    _check_reference(cfg.reference, n, sim, source, base_dir)
    _check_reference_limits(cfg, robot, source, base_dir)
    _check_family_and_supervision(cfg.controller, p, sim, source)
    # build the controller: its objects own their defaults and invariants (control/*), and
    # their errors name the parameter, to which the builder adds the field path
    from .build import build_controller, build_nonideal
    try:
        build_controller(cfg, robot, pl).params(sim.control_period)
        build_nonideal(cfg, robot)
    except ConfigError as exc:
        raise ConfigError(exc.field, exc.problem, source) from None
    except ParameterError as exc:  # a setting that depends on the period (a baseline's window)
        raise ConfigError(f"controller.{exc.name}", exc.problem, source) from None
    for name, (a, b) in cfg.metrics.windows.items():
        if not a < b:
            raise ConfigError(f"metrics.windows.{name}", f"needs start < stop (got [{a:g}, {b:g}])", source)
        if a < 0:
            raise ConfigError(f"metrics.windows.{name}", f"starts before t = 0 (got {a:g})", source)
        # a window beyond the end of a (shortened) run is allowed: its metrics are null
    if cfg.plant.engine == "mujoco":  # what run builds, validate builds: MuJoCo's own model errors
        _check_mujoco(robot, pl, cfg, source)
    return _normalised(cfg, robot, pl)


def _check_mujoco(robot, pl, cfg, source) -> None:
    from ..models import mujoco_plant
    try:
        plant = (mujoco_plant.MujocoTwoLink() if robot.name == "two_link_planar" else
                 mujoco_plant.MujocoArm(robot, urdf_path=getattr(robot, "urdf_path", None)))
        for i, theta in enumerate([pl["theta"]] + [ev.theta for ev in cfg.events]):
            try:
                plant.validate_theta(np.broadcast_to(np.asarray(theta, float), (robot.p,)))
            except ValueError as exc:
                raise ConfigError("plant.theta" if i == 0 else f"events[{i - 1}].theta",
                                  f"the MuJoCo plant cannot hold it: {exc}", source) from None
    except ImportError as exc:
        raise ConfigError("plant.engine", f"the MuJoCo plant needs hsmc[robotics] (mujoco): {exc}", source) from None
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - MuJoCo's own compiler errors are bad input, one line
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError("plant.engine", f"MuJoCo cannot build this plant: {text}", source) from None


def _limits(robot):
    """The robot's joint limits (``robot.limits``: lower, upper, velocity, effort), or None."""
    lim = getattr(robot, "limits", None)
    return lim if lim is not None and hasattr(lim, "lower") else None


def _limit_problem(cfg, field, problem, source, warnings_out=None):
    if cfg.plant.limits == "error":
        raise ConfigError(field, problem + ' (plant.limits = "warn" makes this a warning)', source)
    if warnings_out is not None:
        warnings_out.append(f"{field}: {problem}")


def _joint(robot, j) -> str:
    names = getattr(robot, "joint_names", None)
    return f"joint {j + 1} ({names[j]!r})" if names else f"joint {j + 1}"


def _check_state_limits(cfg, robot, pl, source, warnings_out=None) -> None:
    """q0 within the position limits, q̇0 within the velocity limits (the URDF's)."""
    lim = _limits(robot)
    if lim is None:
        return
    q0, dq0 = np.asarray(pl["q0"], float), np.asarray(pl["dq0"], float)
    for name, x in (("q0", q0), ("dq0", dq0)):
        if not np.all(np.isfinite(x)):
            j = int(np.argmax(~np.isfinite(x)))
            raise ConfigError(f"plant.{name}", f"{_joint(robot, j)} is not finite (got {x[j]!r})", source)
    for j in range(robot.n):
        lo, hi = float(lim.lower[j]), float(lim.upper[j])
        if not lo <= q0[j] <= hi:
            _limit_problem(cfg, "plant.q0", f"{_joint(robot, j)}: q0 = {q0[j]:g} is outside its position limits "
                           f"[{lo:g}, {hi:g}]", source, warnings_out)
        if abs(dq0[j]) > float(lim.velocity[j]):
            _limit_problem(cfg, "plant.dq0", f"{_joint(robot, j)}: |dq0| = {abs(dq0[j]):g} is beyond its velocity "
                           f"limit {float(lim.velocity[j]):g}", source, warnings_out)


def reference_range(cfg, n, base_dir=None):
    """(lowest q_d, highest q_d, largest |q̇_d|) per joint over the whole run: exact for the
    analytic references, from the samples of a sampled file."""
    from .build import load_sampled_reference, point_to_point
    ref, sim = cfg.reference, cfg.simulation
    b = lambda x: np.broadcast_to(np.asarray(x, float), (n,)).astype(float)  # noqa: E731
    if ref.kind == "sinusoid":
        amp, w, off = np.abs(b(ref.amplitude)), np.abs(b(ref.omega)), b(ref.offset)
        return off - amp, off + amp, amp * w
    if ref.kind == "square_prefilter":
        # a critically damped second-order filter of a square wave +-A from q_d(0): no overshoot,
        # the largest speed 2 A wn / e on a full swing (|q_d(0)| + A wn / e on the first)
        amp, x0, wn = np.abs(b(ref.amplitude)), b(ref.initial), np.abs(b(ref.wn))
        swing = np.maximum(2.0 * amp, amp + np.abs(x0))
        return np.minimum(-amp, x0), np.maximum(amp, x0), swing * wn / np.e
    if ref.kind == "point_to_point":
        pts = np.asarray(ref.points, float)
        built = point_to_point(ref, sim.control_period)
        t = np.linspace(0.0, float(built.times[-1]), 4001)
        _, dqd, _ = built.sample(t)
        return pts.min(axis=0), pts.max(axis=0), np.abs(dqd).max(axis=0)
    f = Path(ref.file) if base_dir is None or Path(ref.file).is_absolute() else Path(base_dir) / ref.file
    sampled = load_sampled_reference(f, n)
    N = int(round(sim.duration / sim.control_period))
    t = np.arange(min(N, 200_000)) * (sim.duration / min(N, 200_000))
    qd, dqd, _ = sampled.sample(t)
    return qd.min(axis=0), qd.max(axis=0), np.abs(dqd).max(axis=0)


def _check_reference_limits(cfg, robot, source, base_dir, warnings_out=None) -> None:
    """The reference within the position limits and its speed within the velocity limits."""
    lim = _limits(robot)
    if lim is None or not (np.isfinite(lim.lower).any() or np.isfinite(lim.upper).any()
                           or np.isfinite(lim.velocity).any()):
        return
    lo, hi, vmax = reference_range(cfg, robot.n, base_dir)
    for j in range(robot.n):
        if lo[j] < float(lim.lower[j]) or hi[j] > float(lim.upper[j]):
            _limit_problem(cfg, "reference", f"{_joint(robot, j)}: q_d spans [{lo[j]:.4g}, {hi[j]:.4g}], outside its "
                           f"position limits [{float(lim.lower[j]):.4g}, {float(lim.upper[j]):.4g}]", source,
                           warnings_out)
        if vmax[j] > float(lim.velocity[j]):
            _limit_problem(cfg, "reference", f"{_joint(robot, j)}: |dq_d/dt| reaches {vmax[j]:.4g}, beyond its "
                           f"velocity limit {float(lim.velocity[j]):.4g}", source, warnings_out)


def limit_warnings(cfg, robot, base_dir=None) -> list:
    """With ``plant.limits = "warn"``: the limit problems :func:`check_consistency` let through."""
    if cfg.plant.limits != "warn":
        return []
    out = []
    _check_state_limits(cfg, robot, plant_values(cfg, robot), None, out)
    _check_reference_limits(cfg, robot, None, base_dir, out)
    return out



def _check_timing(sim, n, p, source) -> None:
    """The grid: whole numbers of steps and periods, and sizes a run can hold."""
    ratio = sim.control_period / sim.dt
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ConfigError("simulation.control_period",
                          f"must be a whole number of integration steps dt = {sim.dt:g} (got {sim.control_period:g})", source)
    if sim.duration < sim.control_period:
        raise ConfigError("simulation.duration", "must be at least one control period", source)
    dur = sim.duration / sim.control_period
    if abs(dur - round(dur)) > 1e-9 * dur:
        raise ConfigError("simulation.duration", f"must be a whole number of control periods "
                          f"({sim.control_period:g} s; got {sim.duration:g})", source)
    # whatever validate accepts, run can run: bound the samples, the steps and the memory
    if ratio > MAX_SUBSTEPS:
        raise ConfigError("simulation.dt", f"control_period / dt = {ratio:.3g} integration steps per sample is more "
                          f"than {MAX_SUBSTEPS:g}", source)
    if dur > MAX_SAMPLES:
        raise ConfigError("simulation.duration", f"{dur:.3g} control samples is more than {MAX_SAMPLES:g} "
                          f"(duration / control_period); shorten the run or lengthen the period", source)
    need = dur * (8 * (9 * n + 3 * p + 2) + 16)  # the trajectory's arrays, float64 (sim.results)
    if need > MAX_TRAJECTORY_BYTES:
        raise ConfigError("simulation.duration", f"the trajectory needs about {need / 2**30:.1f} GiB of memory, more "
                          f"than {MAX_TRAJECTORY_BYTES / 2**30:.0f} GiB; shorten the run", source)


def _check_reference(ref, n, sim, source, base_dir) -> None:
    """Per-joint lengths and feasibility of the reference."""
    from .build import load_sampled_reference, point_to_point
    if ref.kind == "sinusoid":
        for name in ("amplitude", "omega", "phase", "offset"):
            _length(f"reference.{name}", getattr(ref, name), n, source, "joint")
    if ref.kind == "square_prefilter":
        for name in ("amplitude", "period", "wn", "initial"):
            _length(f"reference.{name}", getattr(ref, name), n, source, "joint")
        for name in ("period", "wn"):
            if np.any(np.asarray(getattr(ref, name)) <= 0):
                raise ConfigError(f"reference.{name}", f"must be greater than 0 (got {getattr(ref, name)})", source)
    if ref.kind == "point_to_point":
        if len(ref.points) < 2:
            raise ConfigError("reference.points", "needs at least 2 via-points (the first is the start)", source)
        for i, row in enumerate(ref.points):
            if len(row) != n:
                raise ConfigError(f"reference.points[{i}]", f"must have {n} values, one per joint (got {len(row)})",
                                  source)
        for name in ("vmax", "amax"):
            if getattr(ref, name) is not None:
                _length(f"reference.{name}", getattr(ref, name), n, source, "joint")
        try:
            point_to_point(ref, sim.control_period)
        except ValueError as exc:
            msg = str(exc)
            field = next((f for f in ("times", "vmax", "amax", "points") if f in msg), "points")
            raise ConfigError(f"reference.{field}", msg, source) from None
    if ref.kind == "sampled":
        f = Path(ref.file) if base_dir is None or Path(ref.file).is_absolute() else Path(base_dir) / ref.file
        if not f.is_file():
            raise ConfigError("reference.file", f"no such file: {f}", source)
        try:
            sampled = load_sampled_reference(f, n)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ConfigError("reference.file", f"{f}: {exc}", source) from None
        peak = float(np.max(np.abs(sampled.q)))
        if peak > sim.state_bound:
            raise ConfigError("reference.file", f"{f}: q reaches {peak:g} rad, beyond simulation.state_bound = "
                              f"{sim.state_bound:g} (the plant could only follow it by leaving the bound)", source)
        return
    _check_reference_range(ref, n, sim, source)


#: how many grid samples of the reference are checked for float64 overflow, at each end of the run
_REFERENCE_PROBE = 256


def _beyond(field, what, value, sim, source):
    if not value <= sim.state_bound:
        raise ConfigError(field, f"{what} {value:g}, beyond simulation.state_bound = {sim.state_bound:g} (the plant "
                          "could only follow it by leaving the bound)", source)


def _overflow(field, what, value, source, hint="give a smaller value"):
    if not np.isfinite(value):
        raise ConfigError(field, f"{what} overflows float64; {hint}", source)


#: references (with their timing and bound) already found in range: a sweep's scenarios share
#: one reference table, which is then checked once (a pure function of the key)
_RANGE_OK: set = set()


def _check_reference_range(ref, n, sim, source) -> None:
    """Bad input, not a divergence: a reference whose values or derivatives overflow float64
    (e.g. wn = 1e300: q̈_d = wn² (r - q_d)) or that sits beyond the state bound."""
    key = (ref.model_dump_json(), n, sim.duration, sim.control_period, sim.state_bound)
    if key in _RANGE_OK:
        return
    _reference_range(ref, n, sim, source)
    if len(_RANGE_OK) > 1024:
        _RANGE_OK.clear()
    _RANGE_OK.add(key)


def _reference_range(ref, n, sim, source) -> None:
    j = lambda x: np.abs(np.broadcast_to(np.asarray(x, float), (n,)))  # noqa: E731
    with np.errstate(all="ignore"):  # every overflow is reported below, not warned about
        if ref.kind == "square_prefilter":
            amp, x0, wn, per = j(ref.amplitude), j(ref.initial), j(ref.wn), j(ref.period)
            _beyond("reference.amplitude", "the square wave's level |r| =", float(amp.max()), sim, source)
            _beyond("reference.initial", "|q_d(0)| =", float(x0.max()), sim, source)
            # the exact discretisation and q̈_d = wn^2 (r - q_d) - 2 wn q̇_d, at their largest
            _overflow("reference.wn", f"wn = {float(wn.max()):g} rad/s: wn^2 (|r| + |q_d|)",
                      float(np.max(wn * wn * sim.control_period + wn * wn * 2.0 * (amp + x0))), source)
            _overflow("reference.period", f"period = {float(per.min()):g} s: 2 t / period",
                      float(np.max(2.0 * sim.duration / per)), source, "give a longer period")
        elif ref.kind == "sinusoid":
            amp, w, off = j(ref.amplitude), j(ref.omega), j(ref.offset)
            _overflow("reference.omega", f"omega = {float(w.max()):g} rad/s: amplitude omega^2",
                      float(np.max(amp * w * w + w * sim.duration)), source)
            _beyond("reference.amplitude", "|offset| + |amplitude| =", float(np.max(off + amp)), sim, source)
        elif ref.kind == "point_to_point":
            for i, row in enumerate(ref.points):
                _beyond(f"reference.points[{i}]", "the via-point's largest |q| =", float(np.max(np.abs(row))), sim,
                        source)
    _probe_reference(ref, n, sim, source)


def _probe_reference(ref, n, sim, source) -> None:
    """The reference on the first (and, where it can be sampled anywhere, the last) grid
    samples of the run must be finite, computed without a float64 overflow."""
    from .build import REFERENCES
    N = int(round(sim.duration / sim.control_period))
    t = np.arange(min(N, _REFERENCE_PROBE)) * sim.control_period
    grids = [t] if ref.kind == "square_prefilter" else [t, (np.arange(max(N - _REFERENCE_PROBE, 0), N)
                                                           * sim.control_period)]
    owner = SimpleNamespace(config=SimpleNamespace(simulation=sim), base_dir=Path.cwd())  # what a builder reads
    speed_field = {"sinusoid": "reference.omega", "square_prefilter": "reference.wn"}.get(ref.kind, "reference")
    try:
        built = REFERENCES[ref.kind](owner, ref, n)
        with np.errstate(over="raise", invalid="raise"):
            for g in grids:
                qd, dqd, ddqd = built.sample(g)
                for name, arr in (("q_d", qd), ("dq_d", dqd), ("ddq_d", ddqd)):
                    if not np.all(np.isfinite(arr)):
                        raise FloatingPointError(f"{name} is not finite")
                if g.size:
                    _beyond("reference", "|q_d| reaches", float(np.max(np.abs(qd))), sim, source)
                    _beyond(speed_field, "|dq_d/dt| reaches", float(np.max(np.abs(dqd))), sim, source)
    except (FloatingPointError, OverflowError) as exc:
        raise ConfigError("reference", f"its samples overflow float64 ({exc}); give smaller values", source) from None


def _check_family(cc, p, source) -> None:
    """A candidate table's shape and size (the hybrid's and switching and tuning's)."""
    if cc.kind == "list":
        if not cc.thetas:
            raise ConfigError("controller.candidates.thetas", "a 'list' family needs at least one theta", source)
        for i, th in enumerate(cc.thetas):
            if len(th) != p:
                raise ConfigError(f"controller.candidates.thetas[{i}]", f"must have {p} values (got {len(th)})", source)
    else:
        if cc.kind == "diagonal":
            for name in ("lower", "upper", "step"):
                if isinstance(getattr(cc, name), list):
                    raise ConfigError(f"controller.candidates.{name}", "a 'diagonal' family takes a scalar", source)
        else:
            for name in ("lower", "upper", "step"):
                _length(f"controller.candidates.{name}", getattr(cc, name), p, source, "parameter")
        clo, chi, st = (np.broadcast_to(np.asarray(getattr(cc, x), float), (p,)) for x in ("lower", "upper", "step"))
        if np.all(st > 0) and np.all(chi >= clo):
            n_cand = float(np.prod(np.round((chi - clo) / st) + 1)) if cc.kind == "grid" else \
                float(round((cc.upper - cc.lower) / cc.step) + 1)
            if n_cand > MAX_CANDIDATES:
                raise ConfigError("controller.candidates", f"{n_cand:.3g} candidates is more than "
                                  f"{MAX_CANDIDATES:g}", source)


def _check_family_and_supervision(c, p, sim, source) -> None:
    """The candidate family's shape and size and the supervisor's relation to the timing;
    the values themselves are the objects' to check (``build_controller``)."""
    if c.kind == "switching_tuning":  # the hybrid's candidate table, without a supervisor
        _check_family(c.candidates, p, source)
    if c.kind == "hybrid":
        # the family's shape, its size and the supervisor's relation to the timing are the
        # config's own business; every value is checked once, by the objects (below)
        _check_family(c.candidates, p, source)
        if c.supervisor.dwell / sim.control_period > 2**40:
            raise ConfigError("controller.supervisor.dwell", f"{c.supervisor.dwell:g} s is more than 2**40 control "
                              "periods", source)
        if c.supervisor.max_passes is not None and c.supervisor.max_passes > 2**40:
            raise ConfigError("controller.supervisor.max_passes", f"must be at most 2**40 (got {c.supervisor.max_passes})",
                              source)
        sd = SupervisorConfig()
        changed = [k for k in ("reevaluate", "hysteresis", "hysteresis_floor", "min_excitation", "switch_discount")
                   if getattr(c.supervisor, k) != getattr(sd, k)]
        if changed and c.supervisor.algorithm != "alg2":
            raise ConfigError(f"controller.supervisor.{changed[0]}", "applies to algorithm = \"alg2\" only", source)
        if c.supervisor.reevaluate and c.criterion.kind == "oracle":
            raise ConfigError("controller.supervisor.reevaluate", "re-evaluates the measured monitor; it has no effect "
                              "with criterion kind = \"oracle\"", source)
        if c.supervisor.max_passes is not None and c.supervisor.algorithm != "alg1":
            raise ConfigError("controller.supervisor.max_passes", "applies to algorithm = \"alg1\" only", source)
        if c.supervisor.dwell < sim.control_period - 1e-15:
            raise ConfigError("controller.supervisor.dwell", f"must be at least one control period ({sim.control_period:g} s)", source)