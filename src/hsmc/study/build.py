"""From a validated config to the objects it names: references, controllers, gains.

The builders sit below the schema (``study.config``), which calls them to check a config
by building it, and below :class:`~hsmc.study.scenario.Scenario`, which builds with them;
they import neither.  Contract:

1. ``REFERENCES[kind](owner, table, n)`` is the reference of a ``[reference]`` table for n
   joints (``owner.base_dir``: where a sampled file's relative path starts;
   ``owner.config.simulation.control_period``: the point-to-point grid).  One builder per
   ``registry.REFERENCE`` name.
2. :func:`build_controller` is the controller of a ``[controller]`` table for a robot and
   the plant's values (theta, q0), with ``gains = "scaled"`` applied
   (:func:`inertia_scale`); a component's bad parameter is a ``ConfigError`` naming the
   whole field (``controller.candidates.k``).  One builder per ``registry.CONTROLLER`` name.
3. :func:`inertia_scale` is each joint's apparent inertia 1 / (M^-1)_jj at q0 for the
   design model (:func:`design_model`: the estimate, else the nominal model, else Omega's
   upper bound: never a zero or non-finite gain); :func:`gain_warnings` says, naming the
   joints, where a design is too fast for the control period or too coupled.
4. :func:`load_sampled_reference` parses a sampled reference's CSV once per file version
   (a small cache, shared by a sweep's scenarios); :func:`point_to_point` builds a
   minimum-jerk reference from its via-points and limits.
"""

from __future__ import annotations

import dataclasses
import io
import threading
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .._errors import ConfigError, ParameterError
from ..control.candidates import CandidateFamily
from ..control.composite_adaptive import CompositeAdaptive
from ..control.concurrent_learning import ConcurrentLearning
from ..control.computed_torque_nominal import NominalComputedTorque
from ..control.controllers import AdaptiveSMC, ComputedTorque, HybridSMC, vector
from ..control.pd_gravity import PDGravity
from ..control.super_twisting import SuperTwisting
from ..control.switching_tuning import SwitchingTuning
from ..control.criteria import MeasuredCriterion, OracleCriterion
from ..control.supervisors import Instantaneous, PreRouted
from ..models.friction_model import JointFrictionModel
from ..registry import CONTROLLER, REFERENCE
from ..sim.references import PrefilteredSquareWave, Sinusoid

__all__ = ["REFERENCES", "CONTROLLERS", "apparent_inertia", "build_controller", "build_criterion", "build_family",
           "build_supervisor", "default_torque_limit", "design_model", "gain_warnings", "inertia_scale", "load_sampled_reference",
           "point_to_point"]


#: sampled references parsed, by file version (load_sampled_reference)
_SAMPLED_CACHE: "OrderedDict[tuple, object]" = OrderedDict()
_SAMPLED_LOCK = threading.Lock()
SAMPLED_CACHE_SIZE = 4  # distinct files (or file versions) kept


def load_sampled_reference(path, n):
    """The SampledTrajectory of a CSV with a header row t, q1, ..., qn (ValueError if not).

    The file is parsed once per version: the result is cached on the file's resolved
    path, size, inode and modification time (and ``n``), so every scenario of a sweep, its
    validation and a resumed sweep share one parse, and an edited file is read again.
    The cached reference's arrays are read-only (it is shared)."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_ino, st.st_mtime_ns, int(n))
    with _SAMPLED_LOCK:  # held while parsing: two threads asking for one file parse it once
        ref = _SAMPLED_CACHE.get(key)
        if ref is None:
            ref = _parse_sampled_csv(path, n)
            _SAMPLED_CACHE[key] = ref
            while len(_SAMPLED_CACHE) > SAMPLED_CACHE_SIZE:
                _SAMPLED_CACHE.popitem(last=False)
        else:
            _SAMPLED_CACHE.move_to_end(key)
    return ref


def _parse_sampled_csv(path, n):
    """Parse the CSV of :func:`load_sampled_reference` (no cache)."""
    from ..sim.references import SampledTrajectory
    with open(path, encoding="utf-8-sig") as fh:  # -sig: a UTF-8 byte-order mark (Excel) is not part of "t"
        first = fh.readline()
        header = [h.strip() for h in first.split(",")]
        want = ["t"] + [f"q{j + 1}" for j in range(n)]
        if not first.strip():
            raise ValueError(f"is empty; it needs a header row {', '.join(want)} and at least 4 data rows")
        missing = [c for c in want if c not in header]
        if missing:
            raise ValueError(f"needs the columns {', '.join(want)} in its header row (missing {', '.join(missing)})")
        rest = fh.read()
    if not rest.strip():
        raise ValueError("has a header row but no data rows (it needs at least 4)")
    try:
        data = np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise ValueError(f"not a numeric CSV after the header ({exc})") from None
    if data.shape[1] != len(header):
        raise ValueError(f"rows have {data.shape[1]} values for {len(header)} header columns")
    if not np.all(np.isfinite(data)):
        raise ValueError("contains non-finite values")
    cols = [header.index(c) for c in want]
    ref = SampledTrajectory(np.ascontiguousarray(data[:, cols[0]]), np.ascontiguousarray(data[:, cols[1:]]))
    ref.t.setflags(write=False)
    ref.q.setflags(write=False)
    return ref


def point_to_point(ref, control_period):
    """The PointToPoint reference of a ``point_to_point`` table (ValueError if infeasible)."""
    from ..sim.references import PointToPoint
    if ref.times is not None:
        return PointToPoint(ref.points, ref.times, ref.vmax, ref.amax)
    if ref.vmax is None and ref.amax is None:
        raise ValueError("give times, or vmax and/or amax to compute them")
    return PointToPoint.from_limits(ref.points, ref.vmax, ref.amax, grid=ref.grid or control_period)


def _positive_definite(m) -> bool:
    if not np.all(np.isfinite(m)):
        return False
    try:
        return bool(np.linalg.eigvalsh(0.5 * (m + m.T)).min() > 1e-12 * max(1.0, float(np.abs(m).max())))
    except np.linalg.LinAlgError:
        return False


def apparent_inertia(m) -> np.ndarray:
    """1 / (M^-1)_jj: the inertia joint j feels when the other joints are free to move."""
    return 1.0 / np.diag(np.linalg.inv(m))


def design_model(robot, q0, theta, lower=None, upper=None):
    """(M(q0), theta used, why) for the gain design: M at ``theta`` (the controller's initial
    estimate) when it is positive definite; else at the robot's nominal parameters (a URDF
    arm's own inertias), else at Omega's upper corner (``upper``), with ``why`` saying so.
    ValueError when none of them gives every joint an inertia."""
    q0 = np.asarray(q0, float)
    tried = []
    candidates = [("the initial estimate", theta)]
    nominal = getattr(robot, "nominal_theta", None)
    if callable(nominal):
        try:
            candidates.append(("the nominal model", nominal()))
        except ValueError:
            pass
    if upper is not None and np.all(np.isfinite(upper)):
        candidates.append(("the largest model of Omega (upper)", upper))
    for label, th in candidates:
        th = np.asarray(np.broadcast_to(np.asarray(th, float), (robot.p,)), float)
        try:
            m = np.asarray(robot.mass_matrix(q0, th), float)
        except ValueError:
            continue
        if _positive_definite(m):
            why = None if not tried else (f"{tried[0]} gives M(q0) without inertia on some joint; the gains are "
                                          f"scaled with {label} (theta = {np.round(th, 6).tolist()})")
            return m, th, why
        tried.append(label)
    raise ValueError("M(q0) is not positive definite for the initial estimate, the nominal model or Omega's upper "
                     "corner: no model gives every joint an inertia to scale the gains by")


def inertia_scale(robot, q0, theta, upper=None) -> np.ndarray:
    """The joints' apparent inertias 1 / (M^-1)_jj at the initial configuration (the model of
    :func:`design_model`): with ``gains = "scaled"`` the config's kd and k are multiplied by
    them, so that the diagonal of M^-1 K_d is exactly kd (1/s) for every joint, whatever
    the coupling between joints.  (Scaling by M_jj instead makes it kd M_jj (M^-1)_jj,
    12 to 64 times kd on coupled, coaxial joints: docs/robots.md.)  Always finite and > 0."""
    m, _, _ = design_model(robot, q0, theta, upper=upper)
    return apparent_inertia(m)


#: the gain design is flagged when max |eig(M^-1 K_d)| T is above this (the sampled loop's
#: S decays by about 1 - eig T per period; near 1 the held torque over-corrects) ...
FAST_GAIN = 0.5
#: ... or when a joint's M_jj (M^-1)_jj is above this (a strongly coupled joint pair)
COUPLED = 4.0


def gain_warnings(robot, q0, theta, kd, period, upper=None, scaled=True, plant_theta=None) -> list:
    """Lines about the gain design at q0: too fast for the control period, or too coupled,
    naming the joints (docs/robots.md "When it goes wrong").  ``kd`` is the linear gain the
    loop sees near S = 0: K_d + K / phi inside the boundary layer; the modes are those of the
    plant, M(q0; ``plant_theta``)^-1 kd (the design model's M when no plant theta is given).
    With ``scaled``, a line also says when the gains were scaled with a fallback model."""
    out = []
    try:
        m, _, why = design_model(robot, q0, theta, upper=upper)
    except ValueError as exc:
        if scaled:
            return [f"controller.gains: {exc}"]
        m, why = None, None
    if why and scaled:
        out.append(f"controller.gains: {why}")
    if plant_theta is not None:
        mp = np.asarray(robot.mass_matrix(np.asarray(q0, float),
                                          np.asarray(np.broadcast_to(plant_theta, (robot.p,)), float)), float)
        m = mp if _positive_definite(mp) else m
    if m is None:
        return out
    names = getattr(robot, "joint_names", None) or [f"q{j + 1}" for j in range(robot.n)]
    kd = np.broadcast_to(np.asarray(kd, float), (robot.n,))
    minv = np.linalg.inv(m)
    eig = np.linalg.eigvals(minv @ np.diag(kd))
    fast = float(np.max(np.abs(eig))) * period
    if fast > FAST_GAIN:
        _, vec = np.linalg.eig(minv @ np.diag(kd))
        j = int(np.argmax(np.abs(vec[:, int(np.argmax(np.abs(eig)))])))
        out.append(f"controller.kd: the gain design is too fast for the control period: max |eig(M^-1 (K_d + K/phi))|"
                   f" T = {fast:.3g} at q0 (> {FAST_GAIN:g}), mostly joint {names[j]!r}; lower kd or k, raise phi, or "
                   f"shorten the control period")
    coupling = np.diag(m) * np.diag(minv)
    for j in np.flatnonzero(coupling > COUPLED):
        c = np.abs(m[j]) / np.sqrt(np.abs(np.diag(m)) * abs(m[j, j]))
        c[j] = 0.0
        k = int(np.argmax(c))
        out.append(f"controller.gains: joint {names[j]!r} is strongly coupled at q0 with joint {names[k]!r} "
                   f"(M_jj (M^-1)_jj = {coupling[j]:.3g} > {COUPLED:g}): per-joint gains act on the pair together; "
                   f"move q0 away from the coupled pose or check the chattering metric")
    return out


def _square(sc, r, n):
    t = lambda x: tuple(x) if isinstance(x, list) else x  # noqa: E731
    return PrefilteredSquareWave(n=n, amplitude=t(r.amplitude), period=t(r.period), wn=t(r.wn), initial=t(r.initial))


def _sinusoid(sc, r, n):
    b = lambda x: tuple(np.broadcast_to(np.asarray(x, float), (n,)).tolist())  # noqa: E731
    return Sinusoid(b(r.amplitude), b(r.omega), b(r.phase), b(r.offset))


def _sampled(sc, r, n):
    f = Path(r.file)
    return load_sampled_reference(f if f.is_absolute() else sc.base_dir / f, n)


def _point_to_point(sc, r, n):
    return point_to_point(r, sc.config.simulation.control_period)


#: one builder per registry.REFERENCE name
REFERENCES = {"square_prefilter": _square, "sinusoid": _sinusoid, "sampled": _sampled,
               "point_to_point": _point_to_point}
@contextmanager
def _field(prefix: str, rename: dict | None = None):
    """A component's ParameterError as a ConfigError naming the whole field (``rename``: the
    config's key where it differs from the object's parameter)."""
    try:
        yield
    except ParameterError as exc:
        raise ConfigError(f"{prefix}.{(rename or {}).get(exc.name, exc.name)}", exc.problem) from None
    except ValueError as exc:  # a component's own check without a parameter name
        raise ConfigError(prefix, str(exc)) from None


def _base(c, robot, gains) -> AdaptiveSMC:
    with _field("controller"):
        return AdaptiveSMC(robot, boundary=c.boundary, gamma=c.gamma, theta_hat0=c.theta_hat0, lower=c.lower,
                           upper=c.upper, delta=c.delta, **gains)


def _hybrid(c, robot, gains) -> HybridSMC:
    base = _base(c, robot, gains)
    with _field("controller.candidates"):
        family = build_family(c, base)
    with _field("controller.supervisor"):
        supervisor = build_supervisor(c.supervisor)
    with _field("controller.criterion"):
        criterion = build_criterion(c, robot.p, getattr(robot, "p_base", robot.p))
    with _field("controller"):
        return HybridSMC(base, family, supervisor, criterion, adapt=c.adapt)


def _computed_torque(c, robot, gains):
    with _field("controller"):
        return ComputedTorque(robot, **gains)


def _smc(c, robot, gains):
    with _field("controller", {"theta_hat0": "theta_hat"}):
        return AdaptiveSMC(robot, boundary=c.boundary, gamma=0.0, theta_hat0=c.theta_hat, lower=-np.inf,
                           upper=np.inf, **gains)


def _pd_gravity(c, robot, gains):
    with _field("controller"):
        return PDGravity(robot, theta_hat=c.theta_hat, **gains)


def _computed_torque_nominal(c, robot, gains):
    with _field("controller", {"theta_hat0": "theta_hat"}):
        return NominalComputedTorque(robot, theta_hat=c.theta_hat, **gains)


def _super_twisting(c, robot, gains):
    with _field("controller"):
        return SuperTwisting(robot, theta_hat=c.theta_hat, **gains)


def _switching_tuning(c, robot, gains):
    n = robot.n
    with _field("controller"):
        own = SimpleNamespace(model=robot, k=vector(gains["k"], n, "k"), phi=vector(gains["phi"], n, "phi"))
    with _field("controller.candidates"):
        family = build_family(c, own)
    with _field("controller"):
        return SwitchingTuning(robot, candidates=family, boundary=c.boundary, gamma=c.gamma, theta_hat0=c.theta_hat0,
                               lower=c.lower, upper=c.upper, delta=c.delta, filter_bandwidth=c.filter_bandwidth,
                               alpha=c.alpha, beta=c.beta, forgetting=c.forgetting, hysteresis=c.hysteresis,
                               dwell=c.dwell, free_running=c.free_running, **gains)


def _composite_adaptive(c, robot, gains):
    with _field("controller"):
        return CompositeAdaptive(robot, boundary=c.boundary, gamma=c.gamma, theta_hat0=c.theta_hat0, lower=c.lower,
                                 upper=c.upper, delta=c.delta, filter_bandwidth=c.filter_bandwidth,
                                 prediction_weight=c.prediction_weight, forgetting=c.forgetting,
                                 gain_bound=c.gain_bound, **gains)


def _concurrent_learning(c, robot, gains):
    with _field("controller"):
        return ConcurrentLearning(robot, boundary=c.boundary, gamma=c.gamma, theta_hat0=c.theta_hat0, lower=c.lower,
                                  upper=c.upper, delta=c.delta, window=c.window, stack_size=c.stack_size,
                                  cl_gain=c.cl_gain, record_period=c.record_period, novelty=c.novelty,
                                  min_norm=c.min_norm, **gains)


#: one builder per registry.CONTROLLER name
CONTROLLERS = {"computed_torque": _computed_torque, "smc": _smc, "adaptive_smc": _base, "hybrid": _hybrid,
               "pd_gravity": _pd_gravity, "computed_torque_nominal": _computed_torque_nominal,
               "super_twisting": _super_twisting, "switching_tuning": _switching_tuning,
               "composite_adaptive": _composite_adaptive, "concurrent_learning": _concurrent_learning}


def design_theta(c, pv):
    """The estimate the gains are designed for: the plant's theta for computed torque, the
    fixed estimate of the laws with one (classical SMC, the baselines' nominal model),
    theta_hat0 otherwise."""
    if c.kind == "computed_torque":
        return pv["theta"]
    return c.theta_hat if hasattr(c, "theta_hat") else c.theta_hat0


def omega_upper(c, p):
    up = getattr(c, "upper", None)
    return None if up is None else np.broadcast_to(np.asarray(up, float), (p,))


def default_torque_limit(robot):
    """The torque limit a config without ``controller.tau_max`` gets: the robot's effort
    limits (its URDF's, ``robot.limits.effort``) where they are finite and > 0, no limit
    (inf) for the other joints and for robots without limits (the paper's arm).  It is the
    outer Sat[.] of eq. (5), so the torque the plant receives from a built-in controller
    stays within the arm's effort limits."""
    lim = getattr(robot, "limits", None)
    if lim is None:
        return np.inf
    effort = np.asarray(lim.effort, dtype=np.float64)
    return np.where(np.isfinite(effort) & (effort > 0.0), effort, np.inf)


def build_controller(cfg, robot, pv: dict):
    """The controller of a validated config for ``robot`` (plant values ``pv``: theta, q0),
    with ``gains = "scaled"`` applied; a component's bad parameter is a ConfigError naming
    the field (``controller.phi``, ``controller.candidates.k``, ...)."""
    c = cfg.controller
    tau_max = default_torque_limit(robot) if c.tau_max is None else c.tau_max
    # the shared gains the kind has (pd_gravity has no k, phi; super-twisting adds k1, k2)
    gains = {g: getattr(c, g) for g in ("lam", "kd", "k", "phi", "k1", "k2") if getattr(c, g, None) is not None}
    gains["tau_max"] = tau_max
    if c.gains == "scaled":
        with _field("controller.gains"):
            scale = inertia_scale(robot, pv["q0"], design_theta(c, pv), upper=omega_upper(c, robot.p))
        for g in ("kd", "k", "k1", "k2"):  # torques per unit of apparent inertia
            if g in gains:
                with _field("controller"):
                    gains[g] = vector(gains[g], robot.n, g) * scale
    if getattr(c, "friction", None) is not None:
        if cfg.plant.engine == "mujoco":
            raise ConfigError("controller.friction", "is not available with plant.engine = \"mujoco\" (the MuJoCo "
                                                     "plant takes theta without friction entries)")
        robot, c = with_model_friction(c, robot)
    return CONTROLLERS[c.kind](c, robot, gains)


def with_model_friction(c, robot):
    """(the model with friction, the controller config with gamma, theta_hat0, lower, upper and
    delta extended by the friction entries) for a config with ``controller.friction``
    (``models.friction_model``): Omega = [0, max] per coefficient, the margin delta x max."""
    f, n = c.friction, robot.n
    terms = [t for t in ("viscous", "coulomb") if t in f.terms.split("+")]
    for t in {"viscous", "coulomb"} - set(terms):
        for name in (f"{t}_max", f"{t}0", f"gamma_{t}"):
            if name in f.model_fields_set:
                raise ConfigError(f"controller.friction.{name}", f"is for a model with {t} friction (terms = "
                                                                f"{f.terms!r})")
    with _field("controller.friction"):
        model = JointFrictionModel(robot, viscous="viscous" in terms, coulomb="coulomb" in terms,
                                   epsilon=f.epsilon)
        tables = {}
        for what in ("max", "0", "gamma"):
            names = [f"{t}_max" if what == "max" else (f"{t}0" if what == "0" else f"gamma_{t}") for t in terms]
            tables[what] = np.concatenate([vector(getattr(f, name), n, name) for name in names])
    for name, i in ((f"{t}_max", j) for j, t in enumerate(terms)):
        if not np.all(tables["max"][i * n:(i + 1) * n] > 0):
            raise ConfigError(f"controller.friction.{name}", "must be > 0 for every joint (Omega = [0, max])")
    for j, t in enumerate(terms):
        sl = slice(j * n, (j + 1) * n)
        if np.any(tables["0"][sl] < 0) or np.any(tables["0"][sl] > tables["max"][sl]):
            raise ConfigError(f"controller.friction.{t}0", f"must lie in [0, {t}_max] for every joint")
        if np.any(tables["gamma"][sl] < 0):
            raise ConfigError(f"controller.friction.gamma_{t}", "must be >= 0 for every joint")
    p0 = robot.p

    def ext(name, tail):
        with _field("controller"):
            return np.concatenate([vector(getattr(c, name), p0, name, "parameter"), tail]).tolist()

    upd = dict(gamma=ext("gamma", tables["gamma"]), theta_hat0=ext("theta_hat0", tables["0"]),
               lower=ext("lower", np.zeros(model.p - p0)), upper=ext("upper", tables["max"]),
               delta=ext("delta", f.delta * tables["max"]))
    return model, c.model_copy(update=upd)
assert set(REFERENCES) == set(REFERENCE.names) and set(CONTROLLERS) == set(CONTROLLER.names)


def build_family(c, base) -> CandidateFamily:
    cc = c.candidates
    n, p = base.model.n, getattr(base.model, "p_base", base.model.p)  # with friction: over the payload
    # candidate gains default to the base controller's own (per joint, scaled if it is)
    k = base.k if cc.k is None else cc.k
    phi = base.phi if cc.phi is None else cc.phi
    if cc.kind == "diagonal":
        fam = CandidateFamily.diagonal(cc.lower, cc.upper, cc.step, p, n, k=k, phi=phi)
    elif cc.kind == "grid":
        fam = CandidateFamily.grid(np.broadcast_to(cc.lower, (p,)), np.broadcast_to(cc.upper, (p,)),
                                   np.broadcast_to(cc.step, (p,)), n, k=k, phi=phi)
    else:
        fam = CandidateFamily.from_list(cc.thetas, n, k=k, phi=phi)
    if p == base.model.p:
        return fam
    # friction in the model: the candidates carry the initial friction estimate, which their
    # resets keep as it is then (control._step contract 2b)
    tail = np.tile(np.asarray(base.theta_hat0[p:], float), (len(fam), 1))
    return CandidateFamily(np.hstack([fam.thetas, tail]), fam.k, fam.phi)

def build_supervisor(s):
    cls = PreRouted if s.algorithm == "alg1" else Instantaneous
    kw = dict(dwell=s.dwell, sigma=s.sigma, dead_zone=s.dead_zone)
    if s.judge is not None:
        kw["judge"] = s.judge
    if s.max_passes is not None:
        kw["max_passes"] = s.max_passes
    if s.algorithm == "alg2":
        kw.update(reevaluate=s.reevaluate, hysteresis=s.hysteresis, hysteresis_floor=s.hysteresis_floor,
                  min_excitation=s.min_excitation, switch_discount=s.switch_discount,
                  detect_forgetting=s.detect_forgetting, detect_ratio=s.detect_ratio)
    return cls(**kw)

def build_criterion(c, p, p_base=None):
    cr = c.criterion
    if cr.kind == "oracle":
        gamma = np.broadcast_to(np.asarray(c.gamma, float), (p,))
        weight = 1.0 / np.where(gamma > 0, gamma, 1.0)
        p_base = p if p_base is None else p_base
        weight[p_base:] = 0.0  # friction in the model: the oracle knows the payload, not the friction
        return OracleCriterion(weight=tuple(weight.tolist()))
    lo = tuple(np.broadcast_to(np.asarray(c.lower, float), (p,)).tolist())
    hi = tuple(np.broadcast_to(np.asarray(c.upper, float), (p,)).tolist())
    return MeasuredCriterion(lo, hi, cr.filter_bandwidth, cr.forgetting, cr.regularization, cr.filter_order,
                             cr.instruments)


def build_nonideal(cfg, robot):
    """The plant's non-idealities of a validated config (``plant.friction``, ``.actuator``,
    ``.timing``, ``.sensors``; ``sim.nonideal``), None when it has none; a bad value is a
    ConfigError naming the field.  Their random parts take ``simulation.noise.seed``."""
    from ..sim.nonideal import Actuator, CommandTiming, Friction, NonIdealities, Sensors
    pc, n, sim = cfg.plant, robot.n, cfg.simulation
    if pc.friction is None and pc.actuator is None and pc.timing is None and pc.sensors is None:
        return None
    fr = act = tm = sn = None
    if pc.friction is not None:
        if pc.engine == "mujoco":
            raise ConfigError("plant.friction", "is hsmc's plant model: with engine = \"mujoco\" give the MJCF's "
                                                "damping and frictionloss instead")
        with _field("plant.friction"):
            fr = _friction(pc.friction, n, Friction)
    if pc.actuator is not None:
        a = pc.actuator
        limit = a.torque_limit
        if isinstance(limit, str):  # "urdf"
            limit = default_torque_limit(robot)
            if np.all(np.isinf(limit)):
                raise ConfigError("plant.actuator.torque_limit", f"\"urdf\": {robot.name} has no effort limits")
        with _field("plant.actuator", rename={"lag": "lag_ms"}):
            act = Actuator(torque_limit=limit, rate_limit=a.rate_limit, lag=a.lag_ms / 1000.0)
    if pc.timing is not None:
        with _field("plant.timing"):
            tm = CommandTiming(pc.timing.delay, pc.timing.drop_rate)
    if pc.sensors is not None:
        s = pc.sensors
        with _field("plant.sensors"):
            sn = Sensors(s.encoder_counts, s.velocity, s.velocity_cutoff, s.torque_noise, s.torque_feedback)
    ni = NonIdealities(fr, act, tm, sn, seed=int(sim.noise.seed))
    with _field("plant.timing"):
        ni.check_run(int(round(sim.duration / sim.control_period)))
    prefix = {"torque_limit": "actuator", "rate_limit": "actuator", "encoder_counts": "sensors",
              "velocity_cutoff": "sensors", "torque_noise": "sensors"}
    try:
        ni.bundle(n, sim.control_period, sim.dt)
    except ParameterError as exc:
        raise ConfigError(f"plant.{prefix.get(exc.name, 'friction')}.{exc.name}", exc.problem) from None
    return ni


def _friction(fc, n, Friction):
    """A Friction from its config table: the preset's fields, each given one replacing it."""
    base = Friction.preset(fc.preset, n) if fc.preset is not None else Friction()
    given = {k: getattr(fc, k) for k in ("viscous", "coulomb", "epsilon", "stribeck", "stribeck_velocity")
             if getattr(fc, k) is not None}
    if fc.preset is None and "epsilon" not in given:
        given["epsilon"] = 0.05
    if fc.sigmoid is not None:
        given["sigmoid"] = tuple(fc.sigmoid)
    out = dataclasses.replace(base, scale=fc.scale, **given)
    out.tables(n)  # lengths against the joints, naming the field
    return out
