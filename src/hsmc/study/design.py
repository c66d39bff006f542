"""The gain design of Section II.A (``hsmc design``): the smallest switching gain K >= |Δβ|max that
classical SMC needs over all of Omega, and that the hybrid design needs per candidate subset Omega_i,
against the number of candidates N (the paper's gain-reduction argument as a curve); then each design
run at its own gain.

Contracts
---------
1. The mismatch is the paper's Δβ = ΔM q̈r + ΔC q̇r + ΔG = Y(q, q̇, q̇r, q̈r)(θ̂ − θ) (Section II, the
   closed loop M Ṡ + (C + 𝒦)S = Δβ − K sgn(S)); a robot's known part y0 is the same in model and plant
   and cancels.  The condition is per joint, K_j >= max |Δβ_j| (the paper's K_i >= |Δβ_i|max); the one
   number of a design is K = max_j K_j.
2. The states searched, X: the reference at its samples t_k = k T on the control grid, k T < horizon
   (the controller sees no other), and the tracking errors in a box built from the initial errors
   |e_j(0)| <= ē_j, |ė_j(0)| <= ē'_j.  ``region = "reaching"`` (default): the box in which the
   paper's reaching condition, d/dt S_j²/2 <= −η|S_j| outside the boundary layer, keeps every
   trajectory: |S_j| <= s̄_j = max(ē'_j + λ_j ē_j, φ_j), |e_j| <= max(ē_j, s̄_j/λ_j), ė = S − λe.
   ``region = "initial"``: the errors stay in the initial box, |e_j| <= ē_j, |ė_j| <= ē'_j.
3. θ ranges over a cell θ̂ + o + D s, s in [a, b] (D = I for a box, the vector of ones for the
   paper's diagonal family).  For one state the max over the cell is exact (a linear function of s
   is largest at a vertex); over X it is searched: ``samples`` seeded random states (half of them on
   the vertices of the error box), then from the ``starts`` best (no two within WINDOW samples of the
   reference) a local search (:func:`climb`: L-BFGS-B of scipy.optimize over the errors, each error to
   its bounds, the reference samples k ± 2^i, in rounds), and the best errors tried over the whole
   horizon (SCAN samples) with one more climb from the best.  What is reported is the largest
   |Δβ_j| found: a LOWER BOUND on the true maximum, with the state where it was found.
4. The candidates for a count N: per parameter axis linspace(lower, upper, N) (N = 1: the centre), the
   cells [θ_i − h/2, θ_i + h/2] ∩ Omega, h = (upper − lower)/(N − 1).  "grid": N^p candidates, box
   cells; "diagonal": N candidates (v_i, ..., v_i) on the diagonal of Omega, segment cells.  Δβ depends
   on θ − θ̂ only and X not on θ, so cells equal up to a translation are searched once, with the count
   of candidates they stand for.
5. ``load_design(path)``: a scenario TOML with an optional ``[design]`` table (:class:`DesignConfig`),
   or a design file (``scenario = "PATH"`` and ``[design]``); a bad value is a ConfigError naming
   ``design.<key>``, a design that makes no sense for the scenario one naming why.  ``compute``
   returns design.json's dict; ``run_designs`` runs each design at its gain(s); ``write_outputs``
   writes design.json, design.csv and design.png (:func:`plot_design`).
6. Deterministic: the same file and seed give the same numbers.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, NamedTuple, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.linalg import eigh
from scipy.optimize import minimize

from .._io import atomic_open
from .batch import strict_json
from .config import MAX_CANDIDATES, ConfigError, _loc, parse_config, read_toml
from .metrics import rms
from .build import inertia_scale
from .scenario import Scenario

__all__ = ["DesignConfig", "Design", "Region", "Cell", "load_design", "compute", "run_designs", "write_outputs",
           "mismatch", "PAPER_CLASSICAL", "MAX_CELLS"]

#: distinct cell shapes one design may search (grid families of many parameters have 3^p)
MAX_CELLS = 1000
#: rows of a run at most used to check the bound along it (evenly spaced)
CHECK_ROWS = 4000

#: the paper's classical design (Section II.A, the motivating example after eq. (4)), and the gains its
#: hybrid runs use with its 41 candidates (Section IV)
PAPER_CLASSICAL = {
    "k": 771.1321,
    "hybrid_counts": 41,
    "hybrid_k": {"Figs. 1-2": 15.0, "Fig. 3": 125.0},
    "initial_level": 3357.2,
    "where": "Section II.A (motivating example, after eq. (4)): 'the value of K and phi are required to meet the "
             "inequality K/phi >= 771.1321 with Omega_o subset {S(0)^T M(0) S(0) <= 3357.2}. If |S| > phi then the "
             "control gain K has to satisfy the inequality as K >= 771.1321.'",
    "assumes": ["theta in Omega = [-10, 10] per component, theta_hat of the classical SMC fixed",
                "|e(0)| = 2 (Section IV: |e(0)| <= 2, |de(0)| <= 2), lambda = 2",
                "Delta G = 0 (horizontal plane); the square wave (period 8 s, +-1 rad) through the wn = 2 prefilter",
                "not stated: theta_hat, the states over which |Delta beta| is maximised, per joint or a norm"],
}

Vector = Union[float, list[float]]


class DesignConfig(BaseModel):
    """The ``[design]`` table (every key optional)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
    counts: Annotated[list[Annotated[int, Field(ge=1, le=100_001)]], Field(min_length=1)] = [1, 5, 11, 21, 41, 81]
    initial_error: Vector | None = None  # rad, |e_j(0)| bound (None: |q0 - q_d(0)|)
    initial_rate: Vector | None = None  # rad/s, |de_j(0)| bound (None: |dq0 - dq_d(0)|)
    region: Literal["reaching", "initial"] = "reaching"
    samples: Annotated[int, Field(ge=1, le=10_000_000)] = 20_000
    starts: Annotated[int, Field(ge=0, le=1000)] = 4
    seed: Annotated[int, Field(ge=0)] = 0
    family: Literal["diagonal", "grid"] | None = None  # None: the config's candidates' kind (else grid)
    lower: Vector | None = None  # Omega (None: the controller's lower / upper)
    upper: Vector | None = None
    horizon: Annotated[float, Field(gt=0)] | None = None  # s, the reference over [0, horizon) (None: the run's)
    gain_factors: Annotated[list[Annotated[float, Field(gt=0)]], Field(min_length=1)] = [1.0]
    run: bool = True


@dataclass(frozen=True)
class Design:
    """A scenario and its design settings, resolved against its robot (``load_design``)."""

    scenario: Scenario
    settings: DesignConfig
    source: str
    robot: object
    lam: np.ndarray
    phi: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    theta_hat: np.ndarray
    family: str
    initial_error: np.ndarray
    initial_rate: np.ndarray
    horizon: float


# ----------------------------------------------------------------------------- loading

def load_design(path) -> Design:
    """The design of a TOML file (contract 5); ConfigError naming the field."""
    path = Path(path)
    src = str(path)
    data = read_toml(path)
    table = data.pop("design", {})
    if not isinstance(table, dict):
        raise ConfigError("design", "must be a table ([design])", src)
    if "scenario" in data:
        extra = sorted(set(data) - {"scenario"})
        if extra:
            raise ConfigError(extra[0], "unknown key; a design file has scenario and [design] only", src)
        if not isinstance(data["scenario"], str):
            raise ConfigError("scenario", "needs the path of a scenario TOML file", src)
        base = Path(data["scenario"])
        base = base if base.is_absolute() else path.parent / base
        if not base.is_file():
            raise ConfigError("scenario", f"no such scenario file {base}", src)
        scenario = Scenario.from_toml(base)
    else:
        scenario = Scenario(parse_config(data, src, path.parent), path.parent)
    try:
        settings = DesignConfig.model_validate(table)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = "unknown key" if err["type"] == "extra_forbidden" else f"{err['msg']} (got {err.get('input')!r})"
        raise ConfigError(f"design.{_loc(err['loc'])}", msg, src) from None
    return resolve(scenario, settings, src)


def _vector(value, size: int, field: str, src, what="joint") -> np.ndarray:
    a = np.asarray(value, float)
    if a.ndim == 1 and a.size != size:
        raise ConfigError(field, f"must be a scalar or {size} values, one per {what} (got {a.size})", src)
    return np.broadcast_to(a, (size,)).copy()


def resolve(scenario: Scenario, settings: DesignConfig, src: str = "") -> Design:
    """Check the settings against the scenario's robot and controller; a Design."""
    comp = scenario.components()
    robot = getattr(comp.controller, "model", comp.robot)
    n, p = robot.n, robot.p
    c = scenario.config.controller
    if c.kind == "computed_torque":
        raise ConfigError("controller.kind", "computed_torque uses the true theta, there is no mismatch to design "
                          "for; use smc, adaptive_smc or hybrid", src)
    if getattr(c, "friction", None) is not None:
        raise ConfigError("controller.friction", "the design is over the payload's Omega and candidates; remove "
                          "[controller.friction] (friction in the model is not designed)", src)
    theta_hat = _vector(c.theta_hat if c.kind == "smc" else c.theta_hat0, p, "controller.theta_hat", src, "parameter")
    omega = {}
    for name in ("lower", "upper"):
        value = getattr(settings, name)
        if value is None:
            if c.kind == "smc":
                raise ConfigError(f"design.{name}", "the smc controller has no Omega (lower, upper): give design.lower "
                                  "and design.upper", src)
            value = getattr(c, name)
        omega[name] = _vector(value, p, f"design.{name}", src, "parameter")
    if not np.all(omega["lower"] <= omega["upper"]):
        raise ConfigError("design.lower", f"Omega needs lower <= upper (got {omega['lower'].tolist()}, "
                          f"{omega['upper'].tolist()})", src)
    family = settings.family or (c.candidates.kind if c.kind == "hybrid" else "grid")
    if family == "list":
        raise ConfigError("controller.candidates.kind", "a 'list' family has no number of candidates to vary; set "
                          "design.family = 'diagonal' or 'grid'", src)
    if family == "diagonal" and omega["lower"].max() > omega["upper"].min():
        raise ConfigError("design.family", "'diagonal' needs Omega to hold a diagonal segment (max lower <= min upper)",
                          src)
    _check_counts(settings, family, p, src)
    sim = scenario.config.simulation
    horizon = sim.duration if settings.horizon is None else settings.horizon
    if horizon < 2 * sim.control_period:
        raise ConfigError("design.horizon", f"must be at least two control periods (got {horizon:g} s)", src)
    ref = comp.reference.sample(np.zeros(1))
    defaults = {"initial_error": np.abs(comp.q0 - ref[0][0]), "initial_rate": np.abs(comp.dq0 - ref[1][0])}
    bounds = {}
    for name, default in defaults.items():
        value = getattr(settings, name)
        bounds[name] = default if value is None else _vector(value, n, f"design.{name}", src)
        if np.any(bounds[name] < 0):
            raise ConfigError(f"design.{name}", f"a bound must be >= 0 (got {bounds[name].tolist()})", src)
    return Design(scenario, settings, src, robot, _vector(c.lam, n, "controller.lam", src),
                  _vector(c.phi, n, "controller.phi", src), omega["lower"], omega["upper"], theta_hat, family,
                  bounds["initial_error"], bounds["initial_rate"], float(horizon))


def _check_counts(settings, family, p, src) -> None:
    counts = settings.counts
    if len(set(counts)) != len(counts):
        raise ConfigError("design.counts", f"each count once (got {counts})", src)
    if family == "grid":
        big = max(counts)
        if float(big) ** p > MAX_CANDIDATES:
            raise ConfigError("design.counts", f"{big} per parameter is {big}^{p} = {float(big) ** p:.3g} candidates "
                              f"for p = {p} parameters, more than {MAX_CANDIDATES:g}: give smaller counts, or "
                              "design.family = 'diagonal'", src)
        shapes = min(3, big) ** p
        if shapes > MAX_CELLS:
            raise ConfigError("design.counts", f"a grid of p = {p} parameters has {shapes} distinct cells to search "
                              f"(more than {MAX_CELLS}): the design is for a few uncertain parameters (a payload); use "
                              "design.family = 'diagonal' or counts <= 2", src)


# ----------------------------------------------------------------------------- the states and the cells

@dataclass(frozen=True)
class Region:
    """X of contract 2: a point is (k, x), k the index of a reference sample (t = k period), x in
    [-1, 1]^2n the errors relative to the box: e = x[:n] e_max, and S (or ė) = x[n:] x_max."""

    period: float
    qd: np.ndarray
    dqd: np.ndarray
    ddqd: np.ndarray
    lam: np.ndarray
    e_max: np.ndarray
    x_max: np.ndarray  # |S| bound ("reaching") or |ė| bound ("initial")
    mode: str

    @classmethod
    def of(cls, design: Design, mode: str) -> "Region":
        comp = design.scenario.components()
        period = comp.timing.control_period
        rows = max(2, int(round(design.horizon / period)))
        qd, dqd, ddqd = comp.reference.sample(np.arange(rows) * period)
        e0, de0 = design.initial_error, design.initial_rate
        if mode == "reaching":
            s_max = np.maximum(de0 + design.lam * e0, design.phi)
            return cls(period, qd, dqd, ddqd, design.lam, np.maximum(e0, s_max / design.lam), s_max, mode)
        return cls(period, qd, dqd, ddqd, design.lam, e0.copy(), de0.copy(), mode)

    @property
    def rows(self) -> int:
        return self.qd.shape[0]

    def sample(self, rng, m: int) -> tuple[np.ndarray, np.ndarray]:
        """m points (k, x), uniform; every other one on a vertex of the error box."""
        k = rng.integers(0, self.rows, m)
        x = rng.uniform(-1, 1, (m, 2 * self.lam.size))
        x[1::2] = np.sign(x[1::2])
        return k, x

    def states(self, k, x) -> dict:
        """t, q, dq, dqr, ddqr, e, de, s of the points (k, x) (rows)."""
        k = np.atleast_1d(np.asarray(k, np.int64))
        x = np.atleast_2d(x)
        n = self.lam.size
        qd, dqd, ddqd = self.qd[k], self.dqd[k], self.ddqd[k]
        e = x[:, :n] * self.e_max
        y = x[:, n:] * self.x_max
        de, s = (y - self.lam * e, y) if self.mode == "reaching" else (y, y + self.lam * e)
        return {"t": k * self.period, "q": qd + e, "dq": dqd + de, "dqr": dqd - self.lam * e,
                "ddqr": ddqd - self.lam * de, "e": e, "de": de, "s": s}

    def contains(self, e, de) -> np.ndarray:
        """Per row: whether the errors (e, ė) lie in X's error box (1e-9 slack)."""
        x = de + self.lam * e if self.mode == "reaching" else de
        tol = 1e-9 * (1 + np.maximum(self.e_max, self.x_max))
        return np.all((np.abs(e) <= self.e_max + tol) & (np.abs(x) <= self.x_max + tol), axis=1)


def regressors(robot, q, dq, v, a) -> np.ndarray:
    """Y(q_k, dq_k, v_k, a_k) for each row k, (rows, n, p)."""
    return np.array([robot.regressor(*row) for row in zip(q, dq, v, a)]).reshape(len(q), robot.n, robot.p)


class Cell(NamedTuple):
    """θ − θ̂ = offset + D s, s in [a, b] (contract 3); ``theta_hat`` a candidate with this cell
    (reported with the worst state), ``count`` the candidates it stands for."""

    offset: np.ndarray
    D: np.ndarray
    a: np.ndarray
    b: np.ndarray
    theta_hat: np.ndarray
    count: int = 1


def mismatch(Y, cell: Cell) -> np.ndarray:
    """max over the cell of |Δβ_j| = |Y_j (θ̂ − θ)|, per row of Y (rows, n, p) and joint: (rows, n)."""
    c0 = Y @ cell.offset
    y = Y @ cell.D
    lo = np.minimum(y * cell.a, y * cell.b).sum(-1)
    hi = np.maximum(y * cell.a, y * cell.b).sum(-1)
    return np.maximum(c0 + hi, -(c0 + lo))


def _worst_theta(Yj, cell: Cell) -> np.ndarray:
    """The θ of the cell where |Y_j (θ̂ − θ)| is largest, for one row Y_j (p,)."""
    c0, y = Yj @ cell.offset, Yj @ cell.D
    up = c0 + np.maximum(y * cell.a, y * cell.b).sum() >= -(c0 + np.minimum(y * cell.a, y * cell.b).sum())
    s = np.where((y > 0) == up, cell.b, cell.a)
    return cell.theta_hat + cell.offset + cell.D @ s


def _axis(lo: float, hi: float, count: int):
    """Candidate positions on [lo, hi] and their cells' offsets [a, b] (contract 4)."""
    if count == 1 or hi == lo:
        pos = np.full(count, 0.5 * (lo + hi))
        return pos, np.full(count, lo) - pos, np.full(count, hi) - pos
    pos = np.linspace(lo, hi, count)
    h = (hi - lo) / (count - 1)
    return pos, np.maximum(lo, pos - h / 2) - pos, np.minimum(hi, pos + h / 2) - pos


def _distinct(keys) -> dict:
    """{rounded key: (first index, count)} in order of first appearance."""
    out = {}
    for i, key in enumerate(keys):
        key = tuple(np.round(np.asarray(key, float), 12).tolist())
        first, count = out.get(key, (i, 0))
        out[key] = (first, count + 1)
    return out


def family_cells(design: Design, count: int) -> tuple[np.ndarray, list[Cell]]:
    """The candidates for ``count`` (N x p, or N^p x p for a grid) and their distinct cells."""
    p = design.robot.p
    if design.family == "diagonal":
        pos, a, b = _axis(float(design.lower.max()), float(design.upper.min()), count)
        thetas = np.repeat(pos[:, None], p, axis=1)
        cells = [Cell(np.zeros(p), np.ones((p, 1)), np.array([a[i]]), np.array([b[i]]), thetas[i], c)
                 for i, c in _distinct(zip(a, b)).values()]
        return thetas, cells
    axes = [_axis(float(lo), float(hi), count) for lo, hi in zip(design.lower, design.upper)]
    thetas = np.array(list(itertools.product(*(ax[0] for ax in axes))), float).reshape(-1, p)
    kinds = [list(_distinct(zip(ax[1], ax[2])).values()) for ax in axes]
    cells = []
    for combo in itertools.product(*kinds):
        idx = [i for i, _ in combo]
        cells.append(Cell(np.zeros(p), np.eye(p), np.array([ax[1][i] for ax, i in zip(axes, idx)]),
                          np.array([ax[2][i] for ax, i in zip(axes, idx)]),
                          np.array([ax[0][i] for ax, i in zip(axes, idx)]), int(np.prod([c for _, c in combo]))))
    return thetas, cells


def classical_cell(design: Design, over: str | None = None) -> Cell:
    """θ over the uncertain set (the diagonal of Omega for a diagonal family, else the box), θ̂ fixed."""
    th, p = design.theta_hat, design.robot.p
    if (over or design.family) == "diagonal":
        lo, hi = float(design.lower.max()), float(design.upper.min())
        return Cell(np.full(p, lo) - th, np.ones((p, 1)), np.zeros(1), np.array([hi - lo]), th)
    return Cell(np.zeros(p), np.eye(p), design.lower - th, design.upper - th, th)


# ----------------------------------------------------------------------------- the search

class Samples(NamedTuple):
    region: Region
    k: np.ndarray
    x: np.ndarray
    Y: np.ndarray


def draw(design: Design, region: Region, rng) -> Samples:
    """The sampled states of contract 3 and their regressors."""
    k, x = region.sample(rng, design.settings.samples)
    st = region.states(k, x)
    return Samples(region, k, x, regressors(design.robot, st["q"], st["dq"], st["dqr"], st["ddqr"]))


#: the local search: rounds of (L-BFGS-B over the errors, each error to its bounds, the reference
#: samples k ± 1, 2, 4, ..., 2^STRIDES), until a round finds nothing better (at most ROUNDS); starts
#: are at least WINDOW reference samples apart
ROUNDS, STRIDES, WINDOW = 20, 12, 25
#: after the climbs, the best errors are tried at about SCAN reference samples spread over the horizon
SCAN = 2000


class _Objective:
    """|Δβ_j| over a cell at the points (k, x) of a region, vectorised over rows."""

    def __init__(self, robot, region: Region, cell: Cell, j: int):
        self.robot, self.region, self.cell, self.j = robot, region, cell, j

    def __call__(self, k, x) -> np.ndarray:
        st = self.region.states(k, x)
        return mismatch(regressors(self.robot, st["q"], st["dq"], st["dqr"], st["ddqr"]), self.cell)[:, self.j]


def climb(f: _Objective, k: int, x: np.ndarray) -> tuple[float, int, np.ndarray]:
    """The local search from (k, x): (value, k, x), never below the start's value."""
    value = float(f(k, x)[0])
    bounds = [(-1.0, 1.0)] * x.size
    for _ in range(ROUNDS):
        start = value
        res = minimize(lambda y: -f(k, y)[0], x, method="L-BFGS-B", bounds=bounds)
        v = float(f(k, res.x)[0])
        if v > value:
            value, x = v, res.x
        for i in range(x.size):  # an error to either of its bounds
            for edge in (-1.0, 1.0):
                y = x.copy()
                y[i] = edge
                v = float(f(k, y)[0])
                if v > value:
                    value, x = v, y
        steps = 2 ** np.arange(STRIDES + 1)
        near = np.unique(np.clip(np.concatenate([k - steps, k + steps]), 0, f.region.rows - 1))
        vals = f(near, np.repeat(x[None], near.size, axis=0))
        if vals.max() > value:
            value, k = float(vals.max()), int(near[int(np.argmax(vals))])
        if not value > start * (1 + 1e-12):
            break
    return value, k, x


def _starts(f_samples: np.ndarray, k: np.ndarray, count: int) -> list[int]:
    """The ``count`` best samples, no two within WINDOW reference samples of each other."""
    chosen = []
    for i in np.argsort(-f_samples, kind="stable"):
        if len(chosen) == count:
            break
        if all(abs(int(k[i]) - int(k[c])) > WINDOW for c in chosen):
            chosen.append(int(i))
    return chosen


def search(robot, samples: Samples, cell: Cell, starts: int) -> list[dict]:
    """Per joint: the largest |Δβ_j| over the cell found by sampling (``sampled``) and after the
    local search (:func:`climb`) from the ``starts`` best samples (``k``), and where."""
    f = mismatch(samples.Y, cell)
    out = []
    for j in range(f.shape[1]):
        i0 = int(np.argmax(f[:, j]))
        best = (float(f[i0, j]), int(samples.k[i0]), samples.x[i0])
        objective = _Objective(robot, samples.region, cell, j)
        for i in _starts(f[:, j], samples.k, starts):
            found = climb(objective, int(samples.k[i]), samples.x[i].copy())
            if found[0] > best[0]:
                best = found
        if starts:  # the best errors found, at every SCAN-th reference sample: another climb from the best
            ks = np.arange(0, samples.region.rows, max(1, samples.region.rows // SCAN))
            vals = objective(ks, np.repeat(best[2][None], ks.size, axis=0))
            if vals.max() > best[0]:
                found = climb(objective, int(ks[int(np.argmax(vals))]), best[2].copy())
                best = max(best, found, key=lambda b: b[0])
        out.append({"k": best[0], "sampled": float(f[i0, j]), "at": (best[1], best[2])})
    return out


def _state(design: Design, region: Region, cell: Cell, at, j: int) -> dict:
    """The worst state found (joint j), with the θ, θ̂ and Δβ there."""
    st = {k: v[0] for k, v in region.states(*at).items()}
    Y = regressors(design.robot, [st["q"]], [st["dq"]], [st["dqr"]], [st["ddqr"]])[0]
    theta = _worst_theta(Y[j], cell)
    out = {"joint": j + 1, "t": float(st["t"])}
    out.update({k: st[k].tolist() for k in ("q", "dq", "dqr", "ddqr", "e", "de", "s")})
    out.update(theta=theta.tolist(), theta_hat=cell.theta_hat.tolist(),
               delta_beta=(Y @ (cell.theta_hat - theta)).tolist())
    return out


def design_entry(design: Design, samples: Samples, cells: list[Cell], label: dict) -> dict:
    """One design (classical, or the hybrid for one count): K_min per joint over its cells, the
    sampled values, the worst state, and per cell shape its K_min and candidate count."""
    found = [search(design.robot, samples, cell, design.settings.starts) for cell in cells]
    n = design.robot.n
    k = [max(r[j]["k"] for r in found) for j in range(n)]
    sampled = [max(r[j]["sampled"] for r in found) for j in range(n)]
    j = int(np.argmax(k))
    c = int(np.argmax([r[j]["k"] for r in found]))
    return {**label, "k_min": k, "k": max(k), "sampled_k_min": sampled,
            "worst": _state(design, samples.region, cells[c], found[c][j]["at"], j),
            "cells": [{"count": cell.count, "offset": cell.offset.tolist(), "lower": cell.a.tolist(),
                       "upper": cell.b.tolist(), "k_min": [r[i]["k"] for i in range(n)]}
                      for cell, r in zip(cells, found)]}


# ----------------------------------------------------------------------------- the design

_CLASSICAL = {"design": "classical", "counts": None, "candidates": None}


def compute(design: Design, progress=None) -> dict:
    """design.json's dict without the runs: the assumptions, the classical design, the hybrid
    design per count, the 1/(N - 1) scaling and, on the paper's arm, the paper's number."""
    say = progress or (lambda text: None)
    s = design.settings
    rng = np.random.default_rng(s.seed)
    region = Region.of(design, s.region)
    samples = draw(design, region, rng)
    say(f"{s.samples} states sampled; searching the classical design")
    classical = design_entry(design, samples, [classical_cell(design)], _CLASSICAL)
    hybrid = []
    for count in s.counts:
        thetas, cells = family_cells(design, count)
        say(f"N = {count}: {len(thetas)} candidates, {len(cells)} distinct cells")
        hybrid.append(design_entry(design, samples, cells, {"design": "hybrid", "counts": count,
                                                            "candidates": len(thetas)}))
    out = {"config": design.source, "scenario": design.scenario.name, "robot": design.robot.name,
           "n": design.robot.n, "p": design.robot.p, "assumptions": assumptions(design, region),
           "classical": classical, "hybrid": hybrid, "scaling": scaling(classical, hybrid, design)}
    if design.family == "diagonal":
        out["classical_box"] = design_entry(design, samples, [classical_cell(design, "box")],
                                            {**_CLASSICAL, "design": "classical_box"})
    if design.robot.name == "two_link_planar":
        say("the paper's classical design: both regions")
        out["paper"] = paper_comparison(design, {s.region: classical}, rng)
    return out


def assumptions(design: Design, region: Region) -> dict:
    s = design.settings
    return {
        "bound": "a LOWER BOUND on max |Delta beta_j|: the largest value found by sampling and L-BFGS-B",
        "delta_beta": "Y(q, dq, dqr, ddqr)(theta_hat - theta), per joint (Section II); K = max over joints",
        "uncertain_set": "the diagonal of Omega" if design.family == "diagonal" else "the box Omega",
        "omega": {"lower": design.lower.tolist(), "upper": design.upper.tolist()},
        "family": design.family, "theta_hat_classical": design.theta_hat.tolist(),
        "region": region.mode, "initial_error": design.initial_error.tolist(),
        "initial_rate": design.initial_rate.tolist(), "e_max": region.e_max.tolist(),
        ("s_max" if region.mode == "reaching" else "de_max"): region.x_max.tolist(),
        "lam": design.lam.tolist(), "phi": design.phi.tolist(),
        "reference": design.scenario.config.reference.kind, "horizon": design.horizon,
        "samples": s.samples, "starts": s.starts, "seed": s.seed, "optimiser": "scipy.optimize L-BFGS-B",
        "not_covered": "the initial controller's dwell before the first reset (theta_hat0 with the hybrid K), a "
                       "wrong or late identification, and the sampled-data (zero-order hold) loop",
    }


def scaling(classical: dict, hybrid: list, design: Design) -> dict:
    """K(N) (N - 1) / K(1)-scale: 1 when K_min falls as 1/(N - 1) (contract 4: cells of half-width
    (upper - lower) / (2 (N - 1)), Δβ linear in θ − θ̂)."""
    by = {e["counts"]: e["k"] for e in hybrid}
    ref = by.get(1, by.get(2))
    rows = [{"counts": n, "k": k, "k_times_n_minus_1": k * max(n - 1, 1),
             "ratio_to_1_over_n_minus_1": (k * max(n - 1, 1) / ref) if ref else None} for n, k in sorted(by.items())]
    return {"reference_k_n1": ref, "classical_over_hybrid_n1": (classical["k"] / ref) if ref else None, "rows": rows}


def initial_level(design: Design, rng) -> dict:
    """max S(0)^T M(q(0); θ) S(0) over the initial errors and the vertices of the uncertain set
    (the paper's Omega_o level), by sampling and L-BFGS-B."""
    robot, n = design.robot, design.robot.n
    comp = design.scenario.components()
    qd0, dqd0, _ = (x[0] for x in comp.reference.sample(np.zeros(1)))
    cell = classical_cell(design)
    vertices = [design.theta_hat + cell.offset + cell.D @ np.where(v, cell.b, cell.a)
                for v in itertools.product((0, 1), repeat=cell.a.size)]

    def level(z, theta):
        e, de = z[:n] * design.initial_error, z[n:] * design.initial_rate
        s = de + design.lam * e
        return float(s @ robot.mass_matrix(qd0 + e, theta) @ s)

    best = (-np.inf, None, None)
    for theta in vertices:
        z0 = rng.uniform(-1, 1, (200, 2 * n))
        z0[1::2] = np.sign(z0[1::2])
        values = [level(z, theta) for z in z0]
        start = z0[int(np.argmax(values))]
        res = minimize(lambda z: -level(z, theta), start, method="L-BFGS-B", bounds=[(-1, 1)] * (2 * n))
        for z in (start, res.x):
            if level(z, theta) > best[0]:
                best = (level(z, theta), z, theta)
    v, z, theta = best
    return {"value": v, "e0": (z[:n] * design.initial_error).tolist(), "de0": (z[n:] * design.initial_rate).tolist(),
            "theta": theta.tolist()}


def paper_comparison(design: Design, have: dict, rng) -> dict:
    """The classical K_min under both regions of contract 2 beside the paper's 771.1321, and the
    initial level beside its 3357.2."""
    ours = {}
    for mode in ("initial", "reaching"):
        entry = have.get(mode)
        if entry is None:
            entry = design_entry(design, draw(design, Region.of(design, mode), rng), [classical_cell(design)],
                                 _CLASSICAL)
        ours[mode] = {"k_min": entry["k_min"], "k": entry["k"], "ratio_to_paper": entry["k"] / PAPER_CLASSICAL["k"],
                      "worst": entry["worst"]}
    level = initial_level(design, rng)
    return {**PAPER_CLASSICAL, "ours": ours, "initial_level_ours": level,
            "initial_level_ratio": level["value"] / PAPER_CLASSICAL["initial_level"]}


# ----------------------------------------------------------------------------- the runs

def _label(entry: dict, factor: float) -> str:
    what = "classical" if entry["design"] == "classical" else f"hybrid_N{entry['counts']}"
    return f"{what}_x{factor:g}"


def run_scenario(design: Design, entry: dict, factor: float) -> Scenario:
    """The scenario of ``entry`` (a design of :func:`compute`) at ``factor`` x its K_min per joint:
    classical SMC with θ̂ fixed at the controller's θ̂, or the hybrid controller with the count's
    candidates (the config's supervisor and criterion, the defaults when it has none)."""
    data = design.scenario.to_dict()
    c = data["controller"]
    gains = {key: c[key] for key in ("gains", "lam", "kd", "phi", "tau_max")}
    k = factor * np.asarray(entry["k_min"], float)
    if c["gains"] == "scaled":  # the config's k is per unit of M_jj(q0; theta_hat) (scenario.inertia_scale)
        k = k / inertia_scale(design.robot, design.scenario.components().q0, design.theta_hat)
    gains["k"] = k.tolist()
    boundary = c.get("boundary", "sat")
    if entry["design"] == "classical":
        data["controller"] = {"kind": "smc", **gains, "boundary": boundary, "theta_hat": design.theta_hat.tolist()}
    else:
        thetas, _ = family_cells(design, entry["counts"])
        table = dict(c) if c["kind"] == "hybrid" else {
            "kind": "hybrid", **gains, "boundary": boundary, "gamma": c.get("gamma", 10.0),
            "theta_hat0": design.theta_hat.tolist(), "lower": design.lower.tolist(), "upper": design.upper.tolist()}
        cand = dict(table.get("candidates") or {})
        cand.update(kind="list", thetas=thetas.tolist(), k=None)
        data["controller"] = {**table, **gains, "lower": design.lower.tolist(), "upper": design.upper.tolist(),
                              "candidates": cand}
    data["name"] = f"{design.scenario.name}_{_label(entry, factor)}"
    return Scenario.from_dict(data, design.scenario.base_dir)


def check_run(design: Design, region: Region, traj, k, kd) -> dict:
    """Along a run (at most :data:`CHECK_ROWS` evenly spaced samples for the last three): the share
    of samples inside X; the largest |Δβ_j| = |Y(θ̂ − θ)| met and the share of samples where every
    |Δβ_j| <= K_j; and the boundary layer's sampled-data loop gain, max T λ_max(M⁻¹ (Kd + K/φ)) with
    the plant's M: inside |S| <= φ the law is linear, and its zero-order-hold loop settles only when
    that gain is below about 2 (above it S chatters across the layer; not part of the paper's bound)."""
    inside = region.contains(traj.e, traj.dq - traj.dq_des)
    rows = np.unique(np.linspace(0, traj.t.size - 1, min(CHECK_ROWS, traj.t.size)).astype(np.int64))
    e, de = traj.e[rows], traj.dq[rows] - traj.dq_des[rows]
    Y = regressors(design.robot, traj.q[rows], traj.dq[rows], traj.dq_des[rows] - design.lam * e,
                   traj.ddq_des[rows] - design.lam * de)
    dbeta = np.abs(np.einsum("rnp,rp->rn", Y, traj.theta_hat[rows] - traj.theta[rows]))
    gain = np.diag(np.asarray(kd, float) + np.asarray(k, float) / design.phi)
    loop = [traj.period * eigh(gain, design.robot.mass_matrix(q, th), eigvals_only=True)[-1]
            for q, th in zip(traj.q[rows], traj.theta[rows])]
    return {"inside_region": float(np.mean(inside)) if inside.size else None,
            "max_mismatch_seen": dbeta.max(axis=0).tolist(),
            "bound_held": float(np.mean(np.all(dbeta <= np.asarray(k) * (1 + 1e-9), axis=1))),
            "layer_loop_gain": float(max(loop)) if loop else None}


def _kd(sc: Scenario) -> np.ndarray:
    """The linear gain Kd the scenario's controller runs with (N m s/rad, scaled if the config is)."""
    ctl = sc.components().controller
    return np.asarray(getattr(ctl, "base", ctl).kd, float)


def _record(design: Design, region: Region, entry: dict, factor: float, sc: Scenario, traj, m: dict) -> dict:
    """design.json's record of one run (``run_designs``)."""
    ultimate = float(np.max(design.phi / design.lam))
    k = (factor * np.asarray(entry["k_min"])).tolist()
    peak = m["peak_error"]
    return {"label": _label(entry, factor), "design": entry["design"], "counts": entry["counts"],
            "gain_factor": factor, "k": k, "status": traj.status, "rms_error": m["rms_error"],
            "rms_after_transient": rms(traj, sc.config.metrics.transient), "peak_error": peak,
            "peak_torque": m["peak_torque"], "chattering": m["chattering"], "switches": m["switches"],
            "windows": {w: v["rms_error"] for w, v in m["windows"].items()}, "ultimate_bound": ultimate,
            "tracks": bool(traj.status == "ok" and peak is not None and peak <= ultimate),
            **check_run(design, region, traj, k, _kd(sc))}


def run_designs(design: Design, result: dict, out: Path | None = None, progress=None) -> list[dict]:
    """Run the classical design and the hybrid design of every count at each gain factor (contract
    5); writes ``out/runs/<label>/metrics.json`` and ``config.json`` when ``out`` is given.  ``tracks``:
    the run did not diverge and its peak error after the transient is within the boundary layer's
    ultimate bound max_j φ_j/λ_j (|S| <= φ gives |e| <= φ/λ)."""
    say = progress or (lambda text: None)
    region = Region.of(design, design.settings.region)
    records = []
    for entry in [result["classical"], *result["hybrid"]]:
        for factor in design.settings.gain_factors:
            sc = run_scenario(design, entry, factor)
            traj = sc.run(raise_on_divergence=False)
            m = sc.metrics(traj)
            rec = _record(design, region, entry, factor, sc, traj, m)
            records.append(rec)
            say(f"{rec['label']}: {rec['status']}, RMS error after the transient {rec['rms_after_transient']:.4g} rad, "
                f"peak {rec['peak_error']:.4g} rad")
            if out is not None:
                folder = Path(out) / "runs" / rec["label"]
                folder.mkdir(parents=True, exist_ok=True)
                write_json(folder / "metrics.json", {**m, "design": rec})
                write_json(folder / "config.json", sc.to_dict())
    return records


# ----------------------------------------------------------------------------- the outputs

def write_json(path, data) -> None:
    """Strict JSON (NaN as null), written atomically."""
    with atomic_open(path, "w") as fh:
        json.dump(strict_json(data), fh, indent=2, allow_nan=False)


#: the run's columns of design.csv (keys of run_designs' records)
RUN_COLUMNS = ("gain_factor", "status", "rms_error", "rms_after_transient", "peak_error", "peak_torque", "chattering",
               "inside_region", "bound_held", "layer_loop_gain", "tracks")


def table_rows(result: dict) -> tuple[list[str], list[list]]:
    """design.csv's header and rows: one per design and gain factor (one per design without runs)."""
    n = result["n"]
    runs = {}
    for r in result.get("runs", []):
        runs.setdefault((r["design"], r["counts"]), []).append(r)
    header = (["design", "counts", "candidates", "k_min", "sampled_k_min"] + [f"k_min{j}" for j in range(1, n + 1)]
              + ["worst_joint", "worst_t", *RUN_COLUMNS])
    rows = []
    for entry in [result["classical"], *result["hybrid"]]:
        head = [entry["design"], entry["counts"], entry["candidates"], entry["k"], max(entry["sampled_k_min"]),
                *entry["k_min"], entry["worst"]["joint"], entry["worst"]["t"]]
        for r in runs.get((entry["design"], entry["counts"]), [{}]):
            rows.append(head + [r.get(c) for c in RUN_COLUMNS])
    return header, rows


def write_outputs(result: dict, out: Path) -> list[Path]:
    """design.json, design.csv and design.png in ``out``; the paths written."""
    from ..sim.plots import save_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "design.json", result)
    header, rows = table_rows(result)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([["" if v is None else (f"{v:.10g}" if isinstance(v, float) else v) for v in row] for row in rows])
    with atomic_open(out / "design.csv", "w") as fh:
        fh.write(buf.getvalue())
    save_figure(plot_design(result), out / "design.png")
    return [out / "design.json", out / "design.csv", out / "design.png"]


def plot_design(result: dict):
    """K_min against N (left; the classical design and, on the paper's arm, the paper's number as
    lines) and, with runs, each design's peak error after the transient against N (right)."""
    from matplotlib.figure import Figure

    runs = result.get("runs") or []
    fig = Figure(figsize=(11.0 if runs else 6.0, 4.2), layout="constrained")
    ax = fig.add_subplot(1, 2 if runs else 1, 1)
    counts = np.array([e["counts"] for e in result["hybrid"]], float)
    order = np.argsort(counts)
    counts = counts[order]
    k = np.array([result["hybrid"][i]["k_min"] for i in order])
    floor = 1e-2 * float(k.max(axis=1).min())  # joints needing far less are off the axis, and said so
    for j in range(k.shape[1]):
        small = bool(k[:, j].max() < floor)
        label = f"hybrid, joint {j + 1}" + (" (below the axis)" if small else "") if k.shape[1] <= 6 else None
        ax.plot(counts, np.maximum(k[:, j], floor / 2) if small else k[:, j], "-", lw=0.8, alpha=0.6, label=label)
    ax.plot(counts, k.max(axis=1), "o-", color="k", lw=1.8, label="hybrid K_min = max over joints")
    ref = result["scaling"]["reference_k_n1"]
    if ref:
        ax.plot(counts, ref / np.maximum(counts - 1, 1), "--", color="0.5", label="K_min(1) / (N - 1)")
    ax.axhline(result["classical"]["k"], color="tab:red", label=f"classical SMC ({result['classical']['k']:.4g})")
    if "paper" in result:
        pc = result["paper"]
        ax.axhline(pc["k"], color="tab:red", ls=":", label=f"paper, classical ({pc['k']:g})")
        for (name, k), marker in zip(pc["hybrid_k"].items(), "sD"):
            ax.plot([pc["hybrid_counts"]], [k], marker, color="tab:blue", label=f"paper's K, {name}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    if floor > 0:
        ax.set_ylim(bottom=floor)
    ax.set_xlabel("candidates per parameter axis N")
    ax.set_ylabel("K_min [N m] (lower bound)")
    ax.set_title(f"{result['scenario']}: K_min (lower bound, {result['assumptions']['region']} region)",
                 fontsize=9)
    ax.legend(fontsize=7)
    if runs:
        _plot_runs(fig.add_subplot(1, 2, 2), runs)
    return fig


def _plot_runs(ax, runs: list) -> None:
    factors = sorted({r["gain_factor"] for r in runs})
    for i, f in enumerate(factors):
        color = f"C{i}"
        mine = [r for r in runs if r["gain_factor"] == f]
        hyb = sorted((r["counts"], r["rms_after_transient"], r["peak_error"]) for r in mine if r["design"] == "hybrid")
        if hyb:
            x, y, z = (np.array([np.nan if v is None else v for v in col], float) for col in zip(*hyb))
            ax.plot(x, y, "o-", color=color, label=f"hybrid at {f:g} K_min: RMS |e|")
            ax.plot(x, z, "^:", color=color, lw=0.8, label=f"hybrid at {f:g} K_min: peak |e|")
        for r in mine:
            if r["design"] == "classical" and r["rms_after_transient"] is not None:
                ax.axhline(r["rms_after_transient"], color=color, ls="--", label=f"classical at {f:g} K_min: RMS |e|")
    ax.axhline(runs[0]["ultimate_bound"], color="k", ls=":", label="max phi / lambda (the layer's bound)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("candidates per parameter axis N")
    ax.set_ylabel("error after the transient [rad]")
    ax.set_title("each design run at its own gain", fontsize=9)
    ax.legend(fontsize=7)
