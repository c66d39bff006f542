"""Scenario: one closed-loop experiment, built from a validated config.

The CLI and notebooks share this one path::

    sc = hsmc.Scenario.from_toml("configs/fig3_alg2.toml")
    traj = sc.run()                 # fast compiled path when every piece has one
    metrics = sc.metrics(traj)

``Scenario.components()`` returns the Python objects (robot, reference, controller,
timing, events), so any piece can be replaced and the scenario run on the general path
with :func:`hsmc.simulate`.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._errors import whole_count
from ..sim.results import Trajectory
from ..sim.simulator import DivergenceError, MeasurementNoise, ParameterJump, Timing
from ..registry import PATH
from .build import (REFERENCES, apparent_inertia, build_controller, design_model, gain_warnings,  # noqa: F401
                    inertia_scale)
from .build import build_nonideal, design_theta, omega_upper
from ..models.friction_model import JointFrictionModel
from .config import (ConfigError, ScenarioConfig, build_load_plant, build_plant_robot, load_config, parse_config,
                     plant_values)
from .metrics import compute_metrics

__all__ = ["Scenario", "Components", "StreamedRun", "inertia_scale", "apparent_inertia", "design_model",
           "gain_warnings", "SEGMENT_ROWS", "PLOT_MAX_ROWS"]

#: control samples per piece when a run is streamed (``Scenario.stream``): about 14 MB of a
#: 6-joint arm's trajectory at a time
SEGMENT_ROWS = 65536
#: a streamed run longer than this many samples is plotted from its min/max envelope
PLOT_MAX_ROWS = 100_000


class StreamedRun(NamedTuple):
    """What :meth:`Scenario.stream` returns: the run's ``metrics`` (``Scenario.metrics``'s
    dict), the ``plot`` trajectory (the run, or its envelope of 2 rows per ``bucket``
    samples when ``bucket`` > 0), ``rows`` written."""

    metrics: dict
    plot: Trajectory
    rows: int
    bucket: int

    @property
    def diverged(self) -> bool:
        return self.plot.diverged



def _mujoco_plant(robot):
    """A fresh MuJoCo plant per run (one MjData each: not shared between threads)."""
    from ..models import mujoco_plant
    if robot.name == "two_link_planar":
        return mujoco_plant.MujocoTwoLink()
    return mujoco_plant.MujocoArm(robot, urdf_path=getattr(robot, "urdf_path", None))


def _plain(x):
    """An override value as config data: numpy arrays and tuples as lists, numpy scalars as
    Python numbers, recursively (dict values too)."""
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    return x


@dataclass(frozen=True)
class Components:
    robot: object
    theta: np.ndarray
    q0: np.ndarray
    dq0: np.ndarray
    reference: object
    controller: object
    timing: Timing
    events: tuple
    state_bound: float
    noise: MeasurementNoise | None = None
    nonideal: object = None  # sim.nonideal.NonIdealities, or None: an ideal plant and sensors


class Scenario:
    """A validated scenario; immutable (``with_overrides`` returns a new one)."""

    def __init__(self, config: ScenarioConfig, base_dir: Path | None = None, replaced: dict | None = None):
        self.config = config
        self.base_dir = Path(base_dir) if base_dir else Path.cwd()
        self._replaced = dict(replaced or {})
        self.source = None  # the TOML file it was read from (from_toml)
        self.settings = ()  # the --set settings applied to it

    @classmethod
    def from_toml(cls, path, settings=()) -> "Scenario":
        """The scenario of a TOML config file, with ``settings`` (``"KEY=VALUE"`` strings, as
        ``hsmc run --set``) applied to the file's data before it is validated."""
        path = Path(path)
        sc = cls(load_config(path, settings), path.parent)
        sc.source, sc.settings = path, tuple(settings or ())
        return sc

    @classmethod
    def from_dict(cls, data: dict, base_dir=None) -> "Scenario":
        return cls(parse_config(copy.deepcopy(data), None, base_dir), base_dir)

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def replaced_components(self) -> tuple:
        """Names of the components replaced by :meth:`with_components` (empty: config only)."""
        return tuple(sorted(self._replaced))

    def to_dict(self, complete: bool = False) -> dict:
        """The validated config as plain data (JSON/TOML-ready), defaults filled in; the form
        run ids hash (``ScenarioConfig.to_data``), or with ``complete`` every field."""
        return self.config.to_data(complete)

    def with_components(self, **components) -> "Scenario":
        """A new scenario whose built components are replaced by the given objects, e.g.
        ``sc.with_components(controller=MyController(...))`` or ``robot=MyRobot()``
        (keys: the fields of :class:`Components`).  Timing, events and metrics still come
        from the config; a replaced piece without a compiled form runs on the general path."""
        unknown = set(components) - set(Components.__dataclass_fields__)
        if unknown:
            raise TypeError(f"unknown component(s) {sorted(unknown)}; known: {list(Components.__dataclass_fields__)}")
        return Scenario(self.config, self.base_dir, {**self._replaced, **components})

    def with_overrides(self, overrides: dict) -> "Scenario":
        """A new scenario with dotted keys replaced, validated, e.g. ``{"plant.theta": [4, 4]}``.

        A numeric part indexes a list: ``{"plant.theta.0": 4}``, ``{"events.1.time": 20}``.
        Values may be numpy arrays, tuples and numpy scalars (``np.int64``, ``np.float64``):
        they are taken as the lists and Python numbers they hold.  A key that is not in the
        config, or an index out of range, is a ConfigError naming the key."""
        data = self.to_dict(complete=True)
        for key, value in overrides.items():
            if not isinstance(key, str) or not key or any(not part for part in key.split(".")):
                raise ConfigError(str(key), "an override key is a dotted config path, e.g. plant.theta.0")
            node = data
            parts = key.split(".")
            for i, part in enumerate(parts):
                where = ".".join(parts[:i]) or "the top level"
                last = i == len(parts) - 1
                if isinstance(node, list):
                    if not part.isdigit():
                        raise ConfigError(key, f"{where} is a list: index it with a number (got {part!r})")
                    if int(part) >= len(node):
                        raise ConfigError(key, f"index {part} is out of range: {where} has {len(node)} entries")
                    part = int(part)
                elif isinstance(node, dict):
                    if part not in node:
                        raise ConfigError(key, "no such key to override")
                else:
                    raise ConfigError(key, f"{where} is {node!r}, not a table or a list; override {where} "
                                           "as a whole")
                if last:
                    node[part] = _plain(value)
                else:
                    node = node[part]
        return Scenario(parse_config(data, None, self.base_dir), self.base_dir, self._replaced)

    def baseline(self) -> "Scenario":
        """The adaptive-SMC baseline of a hybrid scenario: the same plant, reference, events,
        timing and metrics, and the base controller's gains (lam, kd, k, phi, boundary, gains,
        tau_max, Gamma, Omega, delta, theta_hat0), without the candidates, the supervisor and
        the criterion (``hsmc run --baseline``).  ValueError for a controller that is not hybrid."""
        if self.config.controller.kind != "hybrid":
            raise ValueError(f"--baseline: the baseline is adaptive SMC with a hybrid controller's gains; this "
                             f"config's controller is {self.config.controller.kind!r}")
        data = self.to_dict()
        c = data["controller"]
        for key in ("adapt", "candidates", "supervisor", "criterion"):
            c.pop(key, None)
        c["kind"] = "adaptive_smc"
        data["name"] = f"{self.name}_baseline"
        data["description"] = f"adaptive SMC with the gains of {self.name} (its baseline)"
        return Scenario(parse_config(data, None, self.base_dir), self.base_dir, self._replaced)

    # ----- building ---------------------------------------------------------------------
    def components(self) -> Components:
        """Build the Python objects of the run (robot, reference, controller, timing,
        events), with any :meth:`with_components` replacements applied.

        The objects are immutable, so they are built once per scenario and shared by its
        runs (their compiled bundles too), except a MuJoCo plant, which holds its own
        simulation state and is built afresh for every call."""
        cached = self.__dict__.get("_components")
        if cached is not None:
            return cached
        comp = self._build_components()
        if self.config.plant.engine != "mujoco" and "robot" not in self._replaced:
            self._components = comp
        return comp

    def _build_components(self) -> Components:
        cfg = self.config
        robot = build_plant_robot(cfg.plant, None, self.base_dir)
        n = robot.n
        pv = plant_values(cfg, robot)
        reference = REFERENCES[cfg.reference.kind](self, cfg.reference, n)
        plant = robot
        if cfg.plant.engine == "mujoco":  # an independent plant; the controller keeps hsmc's model
            plant = _mujoco_plant(robot)
        load = build_load_plant(cfg.plant, None, self.base_dir)  # an extended load the model takes for a point
        if load is not None:
            plant = load
        controller = build_controller(cfg, robot, pv)
        sim = cfg.simulation
        timing = Timing(sim.duration, sim.dt, sim.control_period)
        events = tuple(ParameterJump(ev.time, tuple(ev.theta)) for ev in cfg.events)
        model = controller.model
        if getattr(model, "friction_layout", None) is not None and (plant is robot or plant is load):
            # friction in the model: the plant is that model with its friction entries 0 (the
            # plant's friction is plant.friction: models.friction_model contract 4)
            plant = model if plant is robot else JointFrictionModel(load, model.viscous, model.coulomb, model.epsilon)
            pv = dict(pv, theta=plant.pad(pv["theta"]))
            events = tuple(ParameterJump(ev.time, tuple(plant.pad(np.broadcast_to(np.asarray(ev.theta, float),
                                                                                 (robot.p,))).tolist()))
                           for ev in events)
        nz = sim.noise
        noise = None
        if np.any(np.asarray(nz.q) > 0) or np.any(np.asarray(nz.dq) > 0):
            noise = MeasurementNoise(tuple(np.broadcast_to(np.asarray(nz.q, float), (n,)).tolist()),
                                     tuple(np.broadcast_to(np.asarray(nz.dq, float), (n,)).tolist()), nz.seed)
        comp = Components(plant, np.asarray(pv["theta"], float), np.asarray(pv["q0"], float),
                          np.asarray(pv["dq0"], float), reference, controller, timing, events, sim.state_bound,
                          noise, build_nonideal(cfg, robot))
        return dataclasses.replace(comp, **self._replaced) if self._replaced else comp


    # ----- running ----------------------------------------------------------------------
    def run(self, path: str | None = None, raise_on_divergence: bool = True) -> Trajectory:
        """Simulate; ``path`` "auto" (config default) picks the compiled fast path when
        every component has one, "fast" requires it, "general" forces the Python path."""
        comp = self.components()
        (traj,) = self._pieces(comp, comp.timing.n_samples, path, cached=True)
        if traj.diverged and raise_on_divergence:
            raise DivergenceError(traj.message, traj)
        return traj

    def _fast(self, comp, path) -> bool:
        """Whether ``path`` (None: the config's) runs these components compiled; ValueError
        for an unknown path, or "fast" on components without a compiled form."""
        path = path or self.config.simulation.path
        PATH.code(path)  # ValueError naming the valid paths
        if path == "general":
            return False
        from ..sim import compiled as fastpath
        reason = fastpath.unsupported_reason(comp)
        if reason is not None and path == "fast":
            raise ValueError(f"the fast path cannot run this scenario: {reason}")
        return reason is None

    def run_segments(self, segment: int = SEGMENT_ROWS, path: str | None = None):
        """The run of :meth:`run` in pieces of at most ``segment`` control samples, each a
        labelled :class:`Trajectory` computed when asked for (``simulate_fast_segments``
        or ``simulate_segments``): a long run with the memory of one piece.  The pieces are
        the rows of :meth:`run`'s trajectory, bit for bit; a diverged piece is the last
        (nothing is raised).  Nothing is simulated before the first piece is asked for."""
        return self._pieces(self.components(), segment, path, cached=False)

    def _pieces(self, comp, segment, path, cached: bool):
        """The labelled pieces of the run on the path ``path`` picks (``run`` is the one-piece
        case, with the scenario's reference samples ``cached``)."""
        from ..sim import compiled as fastpath
        from ..sim.simulator import simulate_segments
        if self._fast(comp, path):
            pieces = fastpath.simulate_fast_segments(comp, segment,
                                                     self._reference_samples(comp) if cached else None)
        else:
            pieces = simulate_segments(comp.robot, comp.theta, comp.q0, comp.dq0, comp.reference, comp.controller,
                                       comp.timing, comp.events, comp.state_bound, comp.noise, segment,
                                       comp.nonideal)
        return (self.describe(piece, comp) for piece in pieces)

    def stream(self, file, fmt: str = "csv", path: str | None = None, plot_rows: int = PLOT_MAX_ROWS,
               segment: int = SEGMENT_ROWS, progress=None) -> "StreamedRun":
        """Run and write the trajectory to ``file`` (CSV or Parquet, ``TrajectoryWriter``)
        piece by piece, with flat memory whatever the run's length: the metrics are
        accumulated (``MetricsAccumulator``, the same numbers as :meth:`metrics` of the
        whole run) and a plot's trajectory is kept (the run itself up to ``plot_rows``
        rows, else its min/max envelope, ``Trajectory.decimated``'s).  The file appears only
        when the run is done (atomic; a diverged run's samples are written too).
        ``progress(rows_done, rows_total)`` is called after each piece.  Returns a
        :class:`StreamedRun`."""
        from contextlib import ExitStack

        from ..sim.results import FORMATS, TrajectoryWriter, envelope_bucket
        from .metrics import MetricsAccumulator
        plot_rows, segment = whole_count("plot_rows", plot_rows, 2), whole_count("segment", segment)
        if fmt not in FORMATS:
            raise ValueError(f"unknown trajectory format {fmt!r}; expected one of {', '.join(FORMATS)}")
        sim = self.config.simulation
        N = int(round(sim.duration / sim.control_period))
        bucket = envelope_bucket(N, plot_rows) if N > plot_rows else 0
        # pieces of whole buckets, so that each piece's envelope is the run's, piece by piece;
        # a run short enough to plot whole is one piece
        segment = bucket * max(1, segment // bucket) if bucket else N
        m = self.config.metrics
        acc = writer = None
        shown, switches = [], []
        with ExitStack() as stack:
            for piece in self.run_segments(segment, path):
                if writer is None:
                    writer = stack.enter_context(TrajectoryWriter(file, piece.columns(), fmt))
                    acc = MetricsAccumulator(piece.period, piece.n, m.transient, dict(m.windows), self._limits())
                writer.write(piece)
                acc.add(piece)
                switches += piece.switches
                shown.append(piece.envelope(bucket) if bucket else piece)
                if progress is not None:
                    progress(writer.rows, N)
        plot = Trajectory.concatenate(shown)
        plot.switches = switches
        metrics = acc.result()
        metrics["scenario"] = self.name
        return StreamedRun(metrics, plot, writer.rows, bucket)

    def _reference_samples(self, comp):
        """The reference on the control grid, sampled once per scenario (references are
        exogenous and immutable; the compiled loop only reads the samples)."""
        key = (id(comp.reference), comp.timing)
        cached = self.__dict__.get("_ref_samples")
        if cached is None or cached[0] != key:
            cached = (key, tuple(comp.reference.sample(comp.timing.grid())))
            self._ref_samples = cached
        return cached[1]

    def describe(self, traj: Trajectory, comp: Components | None = None) -> Trajectory:
        """Label ``traj`` with what its parameters and joints are, the events' times and a
        title from the config (for CSV columns and plots); returns it."""
        comp = comp or self.components()
        model = getattr(comp.controller, "model", comp.robot)
        names = getattr(model, "param_names", None)
        traj.param_names = list(names) if names is not None and len(names) == traj.theta_hat.shape[1] else None
        joints = getattr(comp.robot, "joint_names", None)
        traj.joint_names = list(joints) if joints is not None else None
        traj.event_times = [float(ev.time) for ev in comp.events]
        traj.title = self.config.description or self.config.name
        return traj

    def warnings(self) -> list:
        """One line per problem the config lets through (not errors): a gain design too fast
        for the control period or on strongly coupled joints at q0 (:func:`gain_warnings`), a
        fallback model for scaled gains, limits exceeded with ``plant.limits = "warn"``."""
        cached = self.__dict__.get("_warnings")
        if cached is not None:
            return list(cached)
        from .config import limit_warnings
        comp = self.components()
        out = limit_warnings(self.config, build_plant_robot(self.config.plant, None, self.base_dir), self.base_dir)
        ctrl = comp.controller
        base = getattr(ctrl, "base", ctrl)
        model = getattr(base, "model", None)
        if model is not None and all(hasattr(base, a) for a in ("kd", "k", "phi")):
            c = self.config.controller
            design = getattr(model, "base", model)  # friction in the model: the gains fit the rigid body
            upper = omega_upper(c, design.p)
            eff = np.asarray(base.kd, float)
            if getattr(base, "boundary", "sat") != "sign":  # inside the boundary layer K sat(S/phi) = (K/phi) S
                eff = eff + np.asarray(base.k, float) / np.asarray(base.phi, float)
            theta = np.asarray(comp.theta)[:design.p]
            out += gain_warnings(design, comp.q0, design_theta(c, {"theta": theta, "q0": comp.q0}), eff,
                                 comp.timing.control_period, upper, scaled=c.gains == "scaled",
                                 plant_theta=theta if model.p == len(comp.theta) else None)
        out += self._friction_warnings(comp)
        self._warnings = tuple(out)
        return out

    def _friction_warnings(self, comp) -> list:
        """Friction too stiff for the integration step: the slope d tau_f/d q̇ over the joint's
        apparent inertia at q0, times dt, beyond 1 (explicit RK4 is unstable near 2.8)."""
        ni = comp.nonideal
        if ni is None or ni.friction is None:
            return []
        n = comp.robot.n
        inertia = apparent_inertia(comp.robot.mass_matrix(comp.q0, comp.theta))
        ratio = ni.friction.stiffness(n) / inertia * comp.timing.dt
        bad = [j for j in range(n) if ratio[j] > 1.0]
        if not bad:
            return []
        worst = max(bad, key=lambda j: ratio[j])
        return [f"plant.friction: too stiff for simulation.dt = {comp.timing.dt:g} s on joint(s) "
                f"{', '.join(str(j + 1) for j in bad)} (slope x dt / inertia = {ratio[worst]:.2g} on joint {worst + 1}; "
                f"RK4 needs well under 2.8): raise plant.friction.epsilon or lower simulation.dt"]

    def candidate_label(self, index: int) -> str:
        """Candidate ``index`` (0: the initial controller) with its parameter values and units,
        e.g. ``5 (payload_mass = 1 kg)`` or ``37 (theta = 8, 8 kg·m²)``; anything that is not a
        candidate of this scenario (an index out of range, None) as its text."""
        from ..units import parameter_units
        try:
            index = int(index)
        except (TypeError, ValueError):  # no candidate (None: a run without one): as it is
            return str(index)
        ctrl = self.components().controller
        thetas = getattr(ctrl, "thetas", None)
        if thetas is None or not 0 <= index < len(thetas):
            return str(index)
        model = ctrl.model
        pb = getattr(model, "p_base", model.p)  # with friction in the model: a candidate is a payload
        th = [float(v) for v in thetas[index][:pb]]
        units = parameter_units(model)[:pb]
        names = getattr(model, "param_names", None)
        names = names[:pb] if names else names
        what = "initial estimate" if int(index) == 0 else ""
        if names and len(names) == len(th) and len(th) <= 4:
            vals = ", ".join(f"{n} = {v:g}{' ' + u if u else ''}" for n, v, u in zip(names, th, units))
        else:
            u = units[0] if units and len(set(units)) == 1 else ""
            vals = "theta = " + ", ".join(f"{v:g}" for v in th[:6]) + (", ..." if len(th) > 6 else "") + \
                (f" {u}" if u else "")
        return f"{int(index)} ({what + ': ' if what else ''}{vals})"

    def metrics(self, traj: Trajectory) -> dict:
        """:func:`hsmc.compute_metrics` of ``traj`` with this config's transient and windows."""
        m = self.config.metrics
        out = compute_metrics(traj, m.transient, dict(m.windows), self._limits())
        out["scenario"] = self.name
        return out

    def _limits(self):
        """The plant's joint limits for the metrics (a URDF arm's ``robot.limits``), or None."""
        robot = self.components().robot
        lim = getattr(getattr(robot, "chain", robot), "limits", None)
        return lim if lim is not None and hasattr(lim, "effort") else None
