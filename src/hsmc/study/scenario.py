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

import numpy as np

from ..control.candidates import CandidateFamily
from ..control.controllers import AdaptiveSMC, ComputedTorque, HybridSMC
from ..control.criteria import MeasuredCriterion, OracleCriterion
from ..control.supervisors import Instantaneous, PreRouted
from ..models.robot import TwoLinkPlanar
from ..sim.references import PrefilteredSquareWave, Sinusoid
from ..sim.results import Trajectory
from ..sim.simulator import MeasurementNoise, ParameterJump, Timing, simulate
from ..registry import PATH
from .config import ConfigError, ScenarioConfig, load_config, load_sampled_reference, parse_config
from .metrics import compute_metrics

__all__ = ["Scenario", "Components"]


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


class Scenario:
    """A validated scenario; immutable (``with_overrides`` returns a new one)."""

    def __init__(self, config: ScenarioConfig, base_dir: Path | None = None, replaced: dict | None = None):
        self.config = config
        self.base_dir = Path(base_dir) if base_dir else Path.cwd()
        self._replaced = dict(replaced or {})

    @classmethod
    def from_toml(cls, path) -> "Scenario":
        path = Path(path)
        return cls(load_config(path), path.parent)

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

    def to_dict(self) -> dict:
        """The validated config as plain data (JSON/TOML-ready), defaults filled in."""
        return self.config.model_dump(mode="json")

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
        """A new scenario with dotted keys replaced, e.g. {"plant.theta": [4, 4]}; validated."""
        data = self.to_dict()
        for key, value in overrides.items():
            node = data
            parts = key.split(".")
            for part in parts[:-1]:
                if not isinstance(node, dict) or part not in node:
                    raise ConfigError(key, "no such key to override")
                node = node[part]
            node[parts[-1]] = value
        return Scenario(parse_config(data, None, self.base_dir), self.base_dir, self._replaced)

    # ----- building ---------------------------------------------------------------------
    def components(self) -> Components:
        """Build the Python objects of the run (robot, reference, controller, timing,
        events), with any :meth:`with_components` replacements applied."""
        cfg = self.config
        robot = TwoLinkPlanar()
        n, p = robot.n, robot.p
        ref_cfg = cfg.reference
        if ref_cfg.kind == "square_prefilter":
            reference = PrefilteredSquareWave(n=n, amplitude=ref_cfg.amplitude, period=ref_cfg.period,
                                              wn=ref_cfg.wn, initial=ref_cfg.initial)
        elif ref_cfg.kind == "sinusoid":
            b = lambda x: tuple(np.broadcast_to(np.asarray(x, float), (n,)).tolist())  # noqa: E731
            reference = Sinusoid(b(ref_cfg.amplitude), b(ref_cfg.omega), b(ref_cfg.phase), b(ref_cfg.offset))
        else:
            f = Path(ref_cfg.file)
            reference = load_sampled_reference(f if f.is_absolute() else self.base_dir / f, n)
        plant = robot
        if cfg.plant.engine == "mujoco":  # an independent plant; the controller keeps the analytic model
            from ..models.mujoco_plant import MujocoTwoLink
            plant = MujocoTwoLink()
        c = cfg.controller
        gains = dict(lam=c.lam, kd=c.kd, k=c.k, phi=c.phi, tau_max=np.inf if c.tau_max is None else c.tau_max)
        if c.kind == "computed_torque":
            controller = ComputedTorque(robot, **gains)
        elif c.kind == "smc":
            controller = AdaptiveSMC(robot, boundary=c.boundary, gamma=0.0, theta_hat0=c.theta_hat,
                                     lower=-np.inf, upper=np.inf, **gains)
        else:
            base = AdaptiveSMC(robot, boundary=c.boundary, gamma=c.gamma, theta_hat0=c.theta_hat0,
                               lower=c.lower, upper=c.upper, delta=c.delta, **gains)
            controller = base
            if c.kind == "hybrid":
                controller = HybridSMC(base, self._family(c, n, p), self._supervisor(c.supervisor),
                                       self._criterion(c, p), adapt=c.adapt)
        sim = cfg.simulation
        timing = Timing(sim.duration, sim.dt, sim.control_period)
        events = tuple(ParameterJump(ev.time, tuple(ev.theta)) for ev in cfg.events)
        nz = sim.noise
        noise = None
        if np.any(np.asarray(nz.q) > 0) or np.any(np.asarray(nz.dq) > 0):
            noise = MeasurementNoise(tuple(np.broadcast_to(np.asarray(nz.q, float), (n,)).tolist()),
                                     tuple(np.broadcast_to(np.asarray(nz.dq, float), (n,)).tolist()), nz.seed)
        comp = Components(plant, np.asarray(cfg.plant.theta, float), np.asarray(cfg.plant.q0, float),
                          np.asarray(cfg.plant.dq0, float), reference, controller, timing, events, sim.state_bound,
                          noise)
        return dataclasses.replace(comp, **self._replaced) if self._replaced else comp

    @staticmethod
    def _family(c, n, p) -> CandidateFamily:
        cc = c.candidates
        if cc.kind == "diagonal":
            return CandidateFamily.diagonal(cc.lower, cc.upper, cc.step, p, n, k=cc.k, phi=cc.phi)
        if cc.kind == "grid":
            return CandidateFamily.grid(np.broadcast_to(cc.lower, (p,)), np.broadcast_to(cc.upper, (p,)),
                                        np.broadcast_to(cc.step, (p,)), n, k=cc.k, phi=cc.phi)
        return CandidateFamily.from_list(cc.thetas, n, k=cc.k, phi=cc.phi)

    @staticmethod
    def _supervisor(s):
        cls = PreRouted if s.algorithm == "alg1" else Instantaneous
        kw = dict(dwell=s.dwell, sigma=s.sigma, dead_zone=s.dead_zone)
        if s.judge is not None:
            kw["judge"] = s.judge
        if s.max_passes is not None:
            kw["max_passes"] = s.max_passes
        return cls(**kw)

    @staticmethod
    def _criterion(c, p):
        cr = c.criterion
        if cr.kind == "oracle":
            gamma = np.broadcast_to(np.asarray(c.gamma, float), (p,))
            return OracleCriterion(weight=tuple((1.0 / np.where(gamma > 0, gamma, 1.0)).tolist()))
        lo = tuple(np.broadcast_to(np.asarray(c.lower, float), (p,)).tolist())
        hi = tuple(np.broadcast_to(np.asarray(c.upper, float), (p,)).tolist())
        return MeasuredCriterion(lo, hi, cr.filter_bandwidth, cr.forgetting, cr.regularization)

    # ----- running ----------------------------------------------------------------------
    def run(self, path: str | None = None, raise_on_divergence: bool = True) -> Trajectory:
        """Simulate; ``path`` "auto" (config default) picks the compiled fast path when
        every component has one, "fast" requires it, "general" forces the Python path."""
        path = path or self.config.simulation.path
        PATH.code(path)  # ValueError naming the valid paths
        comp = self.components()
        from ..sim import compiled as fastpath
        if path != "general":
            reason = fastpath.unsupported_reason(comp)
            if reason is None:
                return fastpath.simulate_fast(comp, raise_on_divergence=raise_on_divergence)
            if path == "fast":
                raise ValueError(f"the fast path cannot run this scenario: {reason}")
        return simulate(comp.robot, comp.theta, comp.q0, comp.dq0, comp.reference, comp.controller,
                        comp.timing, comp.events, comp.state_bound, raise_on_divergence, comp.noise)

    def metrics(self, traj: Trajectory) -> dict:
        """:func:`hsmc.compute_metrics` of ``traj`` with this config's transient and windows."""
        m = self.config.metrics
        out = compute_metrics(traj, m.transient, dict(m.windows))
        out["scenario"] = self.name
        return out
