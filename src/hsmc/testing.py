"""Conformance checkers for your own components, in the spirit of Gymnasium's ``check_env``.

``check_robot(robot)`` and ``check_controller(controller)`` run a component at random
(seeded) inputs against the contract it must meet: the Robot contract of
``hsmc.models.robot`` (numbered "robot contract k" below) and the controller contract of
``hsmc.control.controllers`` ("controller contract k").  On success they return a
:class:`ConformanceReport` (every check, its worst error and its tolerance).  On failure
they raise a single :class:`ConformanceError`, a subclass of ``AssertionError``.  It lists
every failed check with its numbers and the methods involved.  A method that raises, or
returns the wrong shape or a non-finite value, is a failed check; it never propagates out
of the checker as a traceback.

Rules
-----
1. Inputs.  ``n_states`` states (robots) or ``n_steps`` observations (controllers) are
   drawn from ``numpy.random.default_rng(seed)``.  q is uniform within the joint limits
   when the robot exposes a Pinocchio model (``pinocchio_model``, or ``model`` with
   position limits) and the limit is finite; otherwise q is uniform in [-pi, pi].  dq, v,
   a and x are standard normal.  An observation has q and qd drawn as q, and dq, dqd and
   ddqd standard normal; the controller starts from q0 drawn as q and dq0 = 0.1 N(0, 1).  theta is drawn per state as
   ``base * (1 + 0.05 u)``, u ~ U(-1, 1)^p, where base is ``robot.nominal_theta()`` when the
   robot has one and ones otherwise.  When base is all zero (a payload), theta is
   ``0.05 U(0, 1)^p``.  Give your robot a ``nominal_theta()`` if M is not positive
   definite near theta = 1.
2. Errors.  An identity lhs = rhs is scored as ``max|lhs - rhs| / scale``.  ``scale`` is
   the natural size of its terms, built from absolute values (for example
   max(|M| |a| + |C| |v| + |g|, |Y| |theta| + |y0|)).  Roundoff therefore scores about
   1e-16 whatever the units, and cancelling terms cannot hide an error.  A check fails
   when its score exceeds the tolerance, or when it is NaN.  The report and the error
   give the worst score of each check, its tolerance and where it occurred.
3. Tolerances.  Exact identities use ``rtol`` (default 1e-8).  Identities that involve a
   central difference use ``FD_TOL`` = 1e-5: the skew test, and the default
   ``filter_regressors`` / ``bias_regressor``, which the base class derives by a central
   difference.  Solves use ``max(rtol, 100 eps cond(M))``.  ``advance`` uses
   ``ADVANCE_TOL`` = 5e-2 of the step's increment (rule R16).

check_robot(robot, *, seed=0, n_states=8, rtol=1e-8)
    R1  ``attributes``: the robot is an ``hsmc.Robot`` (the built-in controllers reject
        anything else), ``n`` is an integer >= 1 and ``p`` an integer >= 0 (robot contract
        1), and ``nominal_theta()``, if defined, returns p finite values.  If n or p is
        wrong, nothing else is run.
    R2  ``outputs.<method>``: every method returns a finite float array of its documented
        shape.  These are regressor / affine_regressor (n x p; n), mass_matrix and
        coriolis_matrix (n x n), gravity / inverse_dynamics / forward_dynamics (n),
        momentum_regressor / bias_regressor ((n x p, n)), filter_regressors ((n x p,
        n x p)) and advance ((q, dq), n each).  A check that needs a failed output is not run at
        that state.
    R3  ``inputs_untouched``: no method modifies its array arguments.
    R4  ``affine_regressor_y``: affine_regressor's Y is ``regressor`` (robot contract 5:
        "regressor is Y alone").
    R5  ``slotine_li``: Y theta + y0 = M a + C v + g.  It uses (Y, y0) from
        affine_regressor and the robot's own mass_matrix, coriolis_matrix and gravity, at
        v != dq (robot contracts 1, 5).
    R6  ``regressor_linearity``: [Y | y0](q, dq, v, a) is affine in (v, a).  For random
        alpha and beta, Y(alpha v1 + beta v2, ...) - Y(0, 0) = alpha (Y(v1, a1) - Y(0, 0))
        + beta (Y(v2, a2) - Y(0, 0)).
    R7  ``inverse_dynamics``: inverse_dynamics(q, dq, ddq) = M ddq + C dq + g.
    R8  ``mass_symmetric``: max|M - M^T| / max|M| <= rtol.
    R9  ``mass_positive_definite``: the smallest eigenvalue of M is > 0 (the score is
        -lambda_min / lambda_max, and it must be < 0).
    R10 ``forward_dynamics``: M ddq + C dq + g = tau for ddq = forward_dynamics(q, dq, tau).
        tau = M a + C dq + g is a torque of realistic size.  Tolerance: solves (rule 3).
    R11 ``momentum_regressor``: W theta + w0 = M x (robot contract 5).
    R12 ``bias_regressor``: W2 theta + w20 = -C^T dq + g, with the robot's own C
        (robot contract 5).
    R13 ``filter_regressors``: (W1, W2) = (W of momentum_regressor(q, dq), W2 of
        bias_regressor(q, dq)) (robot contract 2).
    R14 ``christoffel_skew``: dM/dt - 2C is skew-symmetric, i.e. dM/dt = C + C^T.  dM/dt is
        a central difference of mass_matrix along dq, with step 1e-5 in q.  The score is
        normalised by max(|dM/dt|, 2|C|, |dq| |M|).  This is the closing paragraph of the
        robot contract, on which the adaptive and Lyapunov arguments rely.
    R15 ``validate_theta``: it accepts the first sampled theta, at which M was positive
        definite (robot contract 3).  When the robot has no known part (y0 = w0 = 0 at
        every state, p >= 1), M(-theta) = -M(theta) is negative definite, so
        validate_theta(-theta) must raise ValueError.
    R16 ``advance`` (only if the robot defines it; robot contract 4): one step of h = 1e-3
        agrees with one classical RK4 step of forward_dynamics to ADVANCE_TOL, separately
        for q and dq, each relative to its RK4 increment.  This is loose enough for another
        consistent integrator (MuJoCo's) and tight enough to catch wrong dynamics, a wrong
        sign, theta or step length, or swapped outputs.
    R16b ``physical_inertias`` (SerialChain robots, i.e. with ``check_inertias``; skipped
        with a reason for others): at the nominal theta every body is physical (finite,
        mass >= 0, inertia about its centre of mass positive semi-definite, principal
        moments within the triangle inequality) and M(q) is not singular at sampled q
        (``SerialChain.check_inertias``); the failure names the link.
    R17 ``compiled.form`` (only if ``compiled()`` is not None; robot contract 6):
        compiled() returns a ``CompiledForm``.  Its record is ``(form, ints, reals)``: form
        a known ``registry.ROBOT_FORM`` code, ints a 1-d int64 array, reals a 1-d float64
        array.  workspace() gives a float64 array of ``workspace_size``, large enough for
        the form.  The kernels below run only on a record that passes: a malformed record
        could make compiled code read out of bounds.  The layout beyond the header is
        trusted.
    R18 ``compiled.<kernel>``: the engine's kernels (``models._dynamics`` 1-6), called
        after ``kinematics(rob, rws, q)``, agree with the Python methods.  regressor
        matches affine_regressor, momentum matches momentum_regressor, filter_bias matches
        bias_regressor (rtol; FD_TOL when bias_regressor is the base class's
        central difference), forward matches forward_dynamics, and rk4 matches classical
        RK4 of forward_dynamics (solve tolerance).  So the compiled loop and the general
        path run the same dynamics.

check_controller(controller, *, seed=0, n_steps=150, period=1e-3)
    Observations are ``hsmc.Observation`` with n = controller.model.n joints.
    ``theta_true`` is given only when ``requires_plant_truth``.  It is then
    model.nominal_theta() if the model has one, else ones.
    C1  ``attributes``: ``controller.model`` has integer n >= 1 and p >= 0.
        ``requires_plant_truth`` is a bool (controller contract 1).  ``init`` and ``step``
        are callable.  If this fails, nothing else is run.
    C2  ``init``: init(q0, dq0, period) returns a state (not None) without raising, and
        leaves q0 and dq0 untouched (controller contract 2).
    C3  ``init_pure``: two calls of init give equal states.
    C4  ``step_output``: step returns (output, state).  The output has tau (n),
        theta_hat (p), e (n) and s (n), float and finite except tau (C5), and candidate,
        a non-negative int.  switch is None or a ``SwitchRecord``.  This holds with
        ``theta_true = None`` whenever ``requires_plant_truth`` is False (controller
        contract 3).
    C5  ``finite_torque``: tau is finite.
    C6  ``step_pure``: step on equal copies of the same state and observation returns
        equal outputs and equal next states, bit for bit (controller contract 3,
        "pure").
    C7  ``state_untouched`` and C8 ``observation_untouched``: step modifies neither its
        input state nor the observation's arrays.
    C9  ``truth_unused``: a controller that declares ``requires_plant_truth = False``
        returns the same output when it is given theta_true.  It does not read the
        plant's truth (controller contract 1).
    C10 ``replay``: from the state saved at sample n_steps // 2, the remaining observations
        reproduce the outputs of the uninterrupted run.  The state is a value the caller
        may keep (controller contract 2); nothing hidden in the object carries over.
"""

from __future__ import annotations

import copy
import dataclasses
import inspect
import re
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .control.controllers import Observation, SwitchRecord
from .models.robot import CompiledForm, Robot

__all__ = ["ConformanceError", "ConformanceReport", "CheckResult", "check_robot", "check_controller",
           "FD_TOL", "ADVANCE_TOL"]

#: tolerance of the checks that involve a central difference (rule 3)
FD_TOL = 1e-5
#: tolerance of ``advance`` against one RK4 step, relative to the step's increment (R16)
ADVANCE_TOL = 5e-2
#: the step of the ``advance`` / ``rk4`` checks
ADVANCE_STEP = 1e-3
#: the relative spread of the sampled theta around its base (rule 1)
THETA_SPREAD = 0.05
_FD_STEP = 1e-5
_EPS = np.finfo(float).eps
_TINY = np.finfo(float).tiny
_MAX_MESSAGES = 3


# ============================================================================ results
@dataclass(frozen=True)
class CheckResult:
    """One check: its name, the methods it exercises and what it verifies (``meaning``).
    ``max_error`` is the worst normalised score and ``tolerance`` the bound it was held
    to (None for checks without a number).  ``count`` is the number of evaluations,
    ``failures`` how many of them failed, and ``detail`` the worst case or messages.
    ``skipped`` gives the reason a check did not run."""

    name: str
    methods: tuple[str, ...]
    meaning: str
    passed: bool
    max_error: float | None
    tolerance: float | None
    count: int
    failures: int
    detail: str = ""
    skipped: str | None = None

    def line(self) -> str:
        where = f" [{', '.join(self.methods)}]" if self.methods else ""
        return f"{self.name}{where}: {self.detail}"


@dataclass(frozen=True)
class ConformanceReport:
    """What a checker ran: ``checks`` in order, with lookup by name (``report["slotine_li"]``)."""

    subject: str
    checks: tuple[CheckResult, ...]

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def failures(self) -> tuple[CheckResult, ...]:
        return tuple(c for c in self.checks if not c.passed)

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the failed checks."""
        return tuple(c.name for c in self.failures)

    @property
    def checks_run(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.checks if c.skipped is None)

    @property
    def max_errors(self) -> dict[str, float]:
        """Worst normalised score per numeric check that ran."""
        return {c.name: c.max_error for c in self.checks if c.max_error is not None}

    def __getitem__(self, name: str) -> CheckResult:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def __contains__(self, name) -> bool:
        return any(c.name == name for c in self.checks)

    def __str__(self) -> str:
        head = (f"{self.subject}: {len(self.checks_run)} checks run, "
                f"{'all passed' if self.passed else f'{len(self.failures)} failed'}")
        rows = []
        for c in self.checks:
            if c.skipped is not None:
                status, num = "skip", c.skipped
            else:
                status = "ok  " if c.passed else "FAIL"
                num = "" if c.max_error is None else f"max error {c.max_error:.2e} (tol {c.tolerance:.1e})"
            rows.append(f"  {status} {c.name:<28} {num}")
        return "\n".join([head, *rows])


class ConformanceError(AssertionError):
    """Raised by :func:`check_robot` / :func:`check_controller` with every failed check.
    ``report`` holds the whole run, ``failures`` the failed :class:`CheckResult`s and
    ``failed`` their names."""

    def __init__(self, report: ConformanceReport):
        self.report = report
        self.failures = report.failures
        self.failed = report.failed
        lines = [f"{report.subject}: {len(self.failures)} of {len(report.checks_run)} checks failed"]
        for c in self.failures:
            lines.append(f"  - {c.line()}")
            lines.append(f"      (checks that {c.meaning})")
        super().__init__("\n".join(lines))


# ============================================================================ bookkeeping
class _Check:
    def __init__(self, name, methods, meaning):
        self.name, self.methods, self.meaning = name, tuple(methods), meaning
        self.count = 0
        self.n_bad = 0
        self.key = None  # (bad, ratio) of the worst numeric case
        self.err = None
        self.tol = None
        self.where = ""
        self.messages: dict[str, list] = {}  # message -> [first place, count]
        self.keys: dict[str, str] = {}  # the message without its numbers -> message
        self.skip = None
        self.label = "max error"
        self.strict = False


class _Ledger:
    """Checks in declaration order; numeric scores keep their worst case, failures their
    first few messages."""

    def __init__(self, subject: str):
        self.subject = subject
        self.checks: dict[str, _Check] = {}

    def declare(self, name, methods, meaning, label="max error"):
        self.checks[name] = _Check(name, methods, meaning)
        self.checks[name].label = label

    def _get(self, name):
        if name not in self.checks:  # e.g. outputs.<method> of an unexpected method
            self.declare(name, (), "the method returns the documented output")
        return self.checks[name]

    def ok(self, name):
        self._get(name).count += 1

    def value(self, name, err, tol, where="", strict=False, note=""):
        """Record score ``err`` against ``tol`` (fails if err > tol, or >= with ``strict``)."""
        c = self._get(name)
        c.count += 1
        err = float(err)
        finite = np.isfinite(err)
        bad = (not finite) or (err >= tol if strict else err > tol)
        ratio = np.inf if not finite else (err / tol if tol > 0 else err)
        key = (bool(bad), ratio)
        c.strict = strict
        if c.key is None or key > c.key:
            c.key, c.err, c.tol = key, err, float(tol)
            c.where = where + (f"; {note}" if note else "")
        if bad:
            c.n_bad += 1
        return not bad

    def fail(self, name, message, where=""):
        """A failure without a number; repeats of a message count against its first place."""
        c = self._get(name)
        c.count += 1
        c.n_bad += 1
        key = re.sub(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|nan|inf", "#", message)  # same message, other numbers
        if key in c.keys:
            c.messages[c.keys[key]][1] += 1
        elif len(c.messages) < _MAX_MESSAGES:
            c.keys[key] = message
            c.messages[message] = [where, 1]

    def skip(self, name, reason):
        c = self._get(name)
        if c.count == 0:
            c.skip = reason

    def bad(self, name) -> bool:
        return name in self.checks and self.checks[name].n_bad > 0

    def report(self) -> ConformanceReport:
        out = []
        for c in self.checks.values():
            if c.count == 0:
                reason = c.skip or "not run: a method or check it depends on failed (see the failures)"
                out.append(CheckResult(c.name, c.methods, c.meaning, True, None, None, 0, 0, reason, reason))
                continue
            parts = []
            if c.key is not None:
                rel = (">=" if c.strict else ">") if c.key[0] else ("<" if c.strict else "<=")
                at = f" at {c.where}" if c.where else ""
                parts.append(f"{c.label} {c.err:.3g} {rel} tolerance {c.tol:.3g}{at}")
            for msg, (where, count) in c.messages.items():
                at = f" at {where}" if where else ""
                parts.append(msg + at + (f" (and {count - 1} more)" if count > 1 else ""))
            if c.n_bad and c.count > 1:
                parts.append(f"failed {c.n_bad} of {c.count} evaluations")
            out.append(CheckResult(c.name, c.methods, c.meaning, c.n_bad == 0, c.err, c.tol, c.count, c.n_bad,
                                   "; ".join(parts)))
        return ConformanceReport(self.subject, tuple(out))

    def finish(self) -> ConformanceReport:
        rep = self.report()
        if not rep.passed:
            raise ConformanceError(rep)
        return rep


def _exc(e: BaseException) -> str:
    msg = str(e).strip().splitlines()
    return f"{type(e).__name__}: {msg[0][:200] if msg else ''}"


def _dims(obj, ledger, name="attributes", owner="robot"):
    """(n, p) when ``obj.n`` is an integer >= 1 and ``obj.p`` an integer >= 0, else None."""
    out = []
    for attr, low in (("n", 1), ("p", 0)):
        try:
            val = getattr(obj, attr)
        except Exception as e:  # noqa: BLE001 - a broken component is reported, not raised
            ledger.fail(name, f"{owner}.{attr} raised {_exc(e)}")
            return None
        if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)) or val < low:
            ledger.fail(name, f"{owner}.{attr} must be an integer >= {low} (got {val!r})")
            return None
        out.append(int(val))
    ledger.ok(name)
    return tuple(out)


def _pinocchio_limits(robot, n):
    lim = getattr(robot, "limits", None)  # a SerialChain's, one per joint (continuous joints: inf)
    if lim is not None and hasattr(lim, "lower"):
        lo = np.asarray(lim.lower, dtype=float).reshape(-1)
        hi = np.asarray(lim.upper, dtype=float).reshape(-1)
        if lo.shape == (n,) and hi.shape == (n,):
            ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & (hi - lo < 1e6)
            return np.where(ok, lo, -np.pi), np.where(ok, hi, np.pi)
    model = getattr(robot, "pinocchio_model", None)
    if model is None:
        model = getattr(robot, "model", None)  # PinocchioRobot keeps its Pinocchio model as .model
    try:
        lo = np.asarray(model.lowerPositionLimit, dtype=float).reshape(-1)
        hi = np.asarray(model.upperPositionLimit, dtype=float).reshape(-1)
    except Exception:  # noqa: BLE001 - no Pinocchio model: the default range
        return None
    if lo.shape != (n,) or hi.shape != (n,):
        return None
    ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & (hi - lo < 1e6)
    return np.where(ok, lo, -np.pi), np.where(ok, hi, np.pi)


class _Sampler:
    """The random inputs of rule 1."""

    def __init__(self, robot, n, p, seed, ledger, check="attributes"):
        self.rng = np.random.default_rng(seed)
        self.n, self.p = n, p
        self.limits = _pinocchio_limits(robot, n)
        self.base = np.ones(p)
        nominal = getattr(robot, "nominal_theta", None)
        if callable(nominal):
            try:
                base = np.asarray(nominal(), dtype=float)
            except Exception as e:  # noqa: BLE001
                ledger.fail(check, f"nominal_theta() raised {_exc(e)}; using ones")
            else:
                if base.shape != (p,) or not np.all(np.isfinite(base)):
                    ledger.fail(check, f"nominal_theta() must return {p} finite values (got shape {base.shape})")
                else:
                    self.base = base

    def q(self):
        if self.limits is None:
            return self.rng.uniform(-np.pi, np.pi, self.n)
        return self.rng.uniform(*self.limits)

    def vec(self):
        return self.rng.standard_normal(self.n)

    def theta(self):
        u = self.rng.uniform(-1.0, 1.0, self.p)
        if self.p and not np.any(self.base):
            return self.base + THETA_SPREAD * 0.5 * (u + 1.0)
        return self.base * (1.0 + THETA_SPREAD * u)


# ============================================================================ robot
_SHAPES = {
    "regressor": lambda n, p: (n, p),
    "affine_regressor": lambda n, p: ((n, p), (n,)),
    "mass_matrix": lambda n, p: (n, n),
    "coriolis_matrix": lambda n, p: (n, n),
    "gravity": lambda n, p: (n,),
    "inverse_dynamics": lambda n, p: (n,),
    "forward_dynamics": lambda n, p: (n,),
    "momentum_regressor": lambda n, p: ((n, p), (n,)),
    "bias_regressor": lambda n, p: ((n, p), (n,)),
    "filter_regressors": lambda n, p: ((n, p), (n, p)),
    "advance": lambda n, p: ((n,), (n,)),
}

_ARGS = {
    "regressor": ("q", "dq", "v", "a"), "affine_regressor": ("q", "dq", "v", "a"), "mass_matrix": ("q", "theta"),
    "coriolis_matrix": ("q", "dq", "theta"), "gravity": ("q", "theta"), "inverse_dynamics": ("q", "dq", "ddq", "theta"),
    "forward_dynamics": ("q", "dq", "tau", "theta"), "momentum_regressor": ("q", "x"),
    "bias_regressor": ("q", "dq"), "filter_regressors": ("q", "dq"), "advance": ("q", "dq", "tau", "theta", "h"),
    "validate_theta": ("theta",),
}

_ROBOT_CHECKS = (
    ("attributes", (), "the robot is an hsmc.Robot with an integer n >= 1 and an integer p >= 0 (robot contract 1)"),
    ("inputs_untouched", (), "no robot method modifies its array arguments"),
    ("affine_regressor_y", ("regressor", "affine_regressor"), "affine_regressor's Y is regressor (robot contract 5)"),
    ("slotine_li", ("affine_regressor", "mass_matrix", "coriolis_matrix", "gravity"),
     "Y theta + y0 = M a + C v + g (robot contracts 1, 5)"),
    ("regressor_linearity", ("affine_regressor",), "[Y | y0](q, dq, v, a) is affine in (v, a)"),
    ("inverse_dynamics", ("inverse_dynamics", "mass_matrix", "coriolis_matrix", "gravity"),
     "inverse_dynamics = M ddq + C dq + g"),
    ("mass_symmetric", ("mass_matrix",), "M(q) is symmetric"),
    ("mass_positive_definite", ("mass_matrix",), "M(q) is positive definite"),
    ("forward_dynamics", ("forward_dynamics", "mass_matrix", "coriolis_matrix", "gravity"),
     "M forward_dynamics(q, dq, tau) + C dq + g = tau"),
    ("momentum_regressor", ("momentum_regressor", "mass_matrix"), "W theta + w0 = M x (robot contract 5)"),
    ("bias_regressor", ("bias_regressor", "coriolis_matrix", "gravity"),
     "W2 theta + w20 = -C^T dq + g (robot contract 5)"),
    ("filter_regressors", ("filter_regressors", "momentum_regressor", "bias_regressor"),
     "filter_regressors = (W of momentum_regressor(q, dq), W2 of bias_regressor(q, dq)) (robot contract 2)"),
    ("christoffel_skew", ("mass_matrix", "coriolis_matrix"),
     "dM/dt - 2C is skew-symmetric, i.e. dM/dt = C + C^T (C Christoffel-consistent; robot contract)"),
    ("validate_theta", ("validate_theta",),
     "validate_theta accepts a theta with M positive definite and raises ValueError for -theta "
     "when there is no known part (robot contract 3)"),
    ("advance", ("advance", "forward_dynamics"),
     "advance agrees with one RK4 step of forward_dynamics (robot contract 4)"),
    ("physical_inertias", ("check_inertias",),
     "every body's inertia at the nominal theta is physical (finite, mass >= 0, inertia about the centre of mass "
     "positive semi-definite, triangle inequality) and M(q) is not singular (SerialChain robots)"),
    ("compiled.form", ("compiled",), "compiled() is None or a well-formed CompiledForm (robot contract 6)"),
    ("compiled.regressor", ("compiled", "affine_regressor"), "the compiled regressor kernel equals affine_regressor"),
    ("compiled.momentum", ("compiled", "momentum_regressor"), "the compiled momentum kernel equals momentum_regressor"),
    ("compiled.filter_bias", ("compiled", "bias_regressor"), "the compiled filter_bias kernel equals bias_regressor"),
    ("compiled.forward", ("compiled", "forward_dynamics"), "the compiled forward kernel equals forward_dynamics"),
    ("compiled.rk4", ("compiled", "forward_dynamics"), "the compiled rk4 kernel equals RK4 of forward_dynamics"),
)


def _is_default(robot, method) -> bool:
    return getattr(type(robot), method, None) is getattr(Robot, method, None)


class _RobotCalls:
    """Robot method calls that record exceptions, shapes, finiteness and input mutation."""

    def __init__(self, robot, n, p, ledger):
        self.robot, self.n, self.p, self.ledger = robot, n, p, ledger

    def __call__(self, method, *args, where=""):
        led = self.ledger
        check = f"outputs.{method}"
        if check not in led.checks:
            led.declare(check, (method,), f"{method} returns finite values of the documented shape")
        fn = getattr(self.robot, method, None)
        if not callable(fn):
            led.fail(check, f"robot.{method} is missing or not callable")
            return None
        given = [np.array(a, dtype=float, copy=True) if isinstance(a, np.ndarray) else a for a in args]
        saved = [np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in given]
        try:
            out = fn(*given)
        except Exception as e:  # noqa: BLE001
            led.fail(check, f"raised {_exc(e)}", where=where)
            return None
        names = _ARGS.get(method, ())
        touched = [names[i] if i < len(names) else f"argument {i}" for i, (g, s) in enumerate(zip(given, saved))
                   if isinstance(s, np.ndarray) and not np.array_equal(g, s, equal_nan=True)]
        if touched:
            led.fail("inputs_untouched", f"{method} modified its argument {', '.join(touched)}", where=where)
        else:
            led.ok("inputs_untouched")
        spec = _SHAPES[method](self.n, self.p)
        multi = isinstance(spec[0], tuple) if spec else False
        specs = spec if multi else (spec,)
        outs = out if multi else (out,)
        if multi and (not isinstance(outs, (tuple, list)) or len(outs) != len(specs)):
            led.fail(check, f"must return a tuple of {len(specs)} arrays of shapes {list(specs)} "
                            f"(got {type(out).__name__})", where=where)
            return None
        conv = []
        for k, (o, shp) in enumerate(zip(outs, specs)):
            label = f"output {k} " if multi else ""
            try:
                arr = np.asarray(o, dtype=float)
            except Exception as e:  # noqa: BLE001
                led.fail(check, f"{label}is not a float array ({_exc(e)})", where=where)
                return None
            if arr.shape != shp:
                led.fail(check, f"{label}has shape {arr.shape}, expected {shp}", where=where)
                return None
            if not np.all(np.isfinite(arr)):
                led.fail(check, f"{label}is not finite", where=where)
                return None
            conv.append(arr)
        led.ok(check)
        return tuple(conv) if multi else conv[0]


def _amax(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x))) if x.size else 0.0


def _score(lhs, rhs, *scales) -> float:
    err = _amax(np.asarray(lhs, float) - np.asarray(rhs, float))
    scale = max([_amax(s) for s in scales] + [0.0])
    if err == 0.0:
        return 0.0
    return err / scale if scale > 0 else np.inf


def _rk4(f, q, dq, tau, theta, h):
    a1 = f(q, dq, tau, theta)
    if a1 is None:
        return None
    q2, v2 = q + 0.5 * h * dq, dq + 0.5 * h * a1
    a2 = f(q2, v2, tau, theta)
    if a2 is None:
        return None
    q3, v3 = q + 0.5 * h * v2, dq + 0.5 * h * a2
    a3 = f(q3, v3, tau, theta)
    if a3 is None:
        return None
    q4, v4 = q + h * v3, dq + h * a3
    a4 = f(q4, v4, tau, theta)
    if a4 is None:
        return None
    return q + h / 6 * (dq + 2 * v2 + 2 * v3 + v4), dq + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)


def _step_score(new, ref, start) -> float:
    """max|new - ref| relative to the reference increment |ref - start|."""
    return _score(new, ref, np.asarray(ref) - np.asarray(start))


def check_robot(robot, *, seed: int = 0, n_states: int = 8, rtol: float = 1e-8) -> ConformanceReport:
    """Check ``robot`` against the Robot contract (rules R1-R18 of :mod:`hsmc.testing`).

    Returns a :class:`ConformanceReport` when every check passes; raises one
    :class:`ConformanceError` listing every failed check otherwise."""
    try:
        subject = f"check_robot({robot!r})"
    except Exception:  # noqa: BLE001
        subject = f"check_robot(<{type(robot).__name__}>)"
    led = _Ledger(subject)
    has_advance = hasattr(robot, "advance")
    for i, (name, methods, meaning) in enumerate(_ROBOT_CHECKS):
        label = "-lambda_min/lambda_max" if name == "mass_positive_definite" else "max error"
        led.declare(name, methods, meaning, label)
        if i == 0:  # R2 right after R1
            for method in _SHAPES:
                if method != "advance" or has_advance:
                    led.declare(f"outputs.{method}", (method,),
                                f"{method} returns finite values of the documented shape")
    if not isinstance(robot, Robot):
        led.fail("attributes", f"the robot must be an hsmc.Robot (got {type(robot).__name__}); the built-in "
                               f"controllers reject anything else")
    dims = _dims(robot, led)
    if dims is None:
        return led.finish()
    n, p = dims
    smp = _Sampler(robot, n, p, seed, led)
    call = _RobotCalls(robot, n, p, led)
    fd_bias = _is_default(robot, "bias_regressor") and _is_default(robot, "filter_regressors")
    fd_filter = _is_default(robot, "filter_regressors")
    form = _compiled_form(robot, n, p, led)
    setup = _Setup(robot, call, led, n, p, rtol, fd_bias, fd_filter, has_advance, form)
    known_part = False
    first_pd_theta = None
    states = []
    for i in range(int(n_states)):
        q, dq, v, a, x = smp.q(), smp.vec(), smp.vec(), smp.vec(), smp.vec()
        v2, a2 = smp.vec(), smp.vec()
        alpha, beta = smp.rng.uniform(-2.0, 2.0, 2)
        state = _State(q, dq, v, a, x, v2, a2, alpha, beta, smp.theta())
        where = f"state {i} (q = {np.round(q, 3).tolist()})"
        try:
            st = _robot_state(setup, state, where)
        except Exception as e:  # noqa: BLE001 - a checker bug must still not hide the other results
            led.fail("attributes", f"the checker itself raised {_exc(e)}", where=where)
            continue
        states.append(st)
        known_part = known_part or st["known_part"]
        if first_pd_theta is None and st["pd"]:
            first_pd_theta = state.theta
    _validate_theta_checks(robot, led, call, p, first_pd_theta, known_part)
    _physical_check(robot, led)
    if not has_advance:
        led.skip("advance", "the robot has no advance() (the engine integrates forward_dynamics by RK4)")
    return led.finish()


class _Setup(NamedTuple):
    """What every per-state check of :func:`check_robot` shares."""

    robot: object
    call: object  # _RobotCalls
    led: object  # _Ledger
    n: int
    p: int
    rtol: float
    fd_bias: bool  # the bias regressor is the base class's finite differences
    fd_filter: bool  # so are the filter regressors
    has_advance: bool
    form: object  # the robot's compiled form, or None


class _State(NamedTuple):
    """One random state of :func:`check_robot`: q, q̇, the regressor's v and a, a vector x,
    a second (v, a) and the weights of their combination, and theta."""

    q: np.ndarray
    dq: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    v2: np.ndarray
    a2: np.ndarray
    alpha: float
    beta: float
    theta: np.ndarray


def _robot_state(setup: _Setup, state: _State, w: str):
    """Every per-state check (R2-R14, R16, R18) at one state."""
    _, call, led, n, _, rtol, fd_bias, fd_filter, has_advance, form = setup
    q, dq, v, a, x, v2, a2, alpha, beta, theta = state
    Y = call("regressor", q, dq, v, a, where=w)
    aff = call("affine_regressor", q, dq, v, a, where=w)
    M = call("mass_matrix", q, theta, where=w)
    C = call("coriolis_matrix", q, dq, theta, where=w)
    g = call("gravity", q, theta, where=w)
    st = {"known_part": False, "pd": False}
    if Y is not None and aff is not None:
        led.value("affine_regressor_y", _score(aff[0], Y, Y), rtol, w)
    if aff is not None and M is not None and C is not None and g is not None:
        Ya, y0 = aff
        lhs, rhs = Ya @ theta + y0, M @ a + C @ v + g
        led.value("slotine_li", _score(lhs, rhs, np.abs(Ya) @ np.abs(theta) + np.abs(y0),
                                       np.abs(M) @ np.abs(a) + np.abs(C) @ np.abs(v) + np.abs(g)), rtol, w)
        st["known_part"] = st["known_part"] or bool(np.any(y0 != 0))
    # R6: affine in (v, a)
    z = np.zeros(n)
    A0 = call("affine_regressor", q, dq, z, z, where=w)
    A2 = call("affine_regressor", q, dq, v2, a2, where=w)
    A12 = call("affine_regressor", q, dq, alpha * v + beta * v2, alpha * a + beta * a2, where=w)
    if None not in (aff, A0, A2, A12):
        S0, S1, S2, S12 = (np.column_stack([m[0], m[1]]) for m in (A0, aff, A2, A12))
        pred = S0 + alpha * (S1 - S0) + beta * (S2 - S0)
        scale = _amax(S12) + (1 + abs(alpha) + abs(beta)) * _amax(S0) + abs(alpha) * _amax(S1) + abs(beta) * _amax(S2)
        led.value("regressor_linearity", _score(S12, pred, scale), rtol,
                  w + f", alpha = {alpha:.3g}, beta = {beta:.3g}")
    if M is not None:
        led.value("mass_symmetric", _score(M, M.T, M), rtol, w)
        lam = np.linalg.eigvalsh(0.5 * (M + M.T))
        lmax = max(float(np.max(np.abs(lam))), _TINY)
        st["pd"] = led.value("mass_positive_definite", 0.0 - lam[0] / lmax + 0.0, 0.0, w, strict=True,
                             note=f"lambda_min = {lam[0]:.3g}, lambda_max = {lam[-1]:.3g}")
    have_mcg = M is not None and C is not None and g is not None
    cond = None
    if M is not None:
        with np.errstate(all="ignore"):
            cond = float(np.linalg.cond(M))
    solve_tol = max(rtol, 100 * _EPS * cond) if cond is not None and np.isfinite(cond) else rtol
    # R7, R10
    tau = None
    if have_mcg:
        tau = M @ a + C @ dq + g
        tid = call("inverse_dynamics", q, dq, a, theta, where=w)
        if tid is not None:
            led.value("inverse_dynamics", _score(tid, tau, np.abs(M) @ np.abs(a) + np.abs(C) @ np.abs(dq) + np.abs(g),
                                                 tid), rtol, w)
        ddq = call("forward_dynamics", q, dq, tau, theta, where=w)
        if ddq is not None:
            res = M @ ddq + C @ dq + g
            led.value("forward_dynamics", _score(res, tau, np.abs(M) @ np.abs(ddq) + np.abs(C) @ np.abs(dq) + np.abs(g),
                                                 tau), solve_tol, w, note=f"cond(M) = {cond:.3g}")
    # R11
    mom = call("momentum_regressor", q, x, where=w)
    if mom is not None and M is not None:
        W, w0 = mom
        led.value("momentum_regressor", _score(W @ theta + w0, M @ x, np.abs(W) @ np.abs(theta) + np.abs(w0),
                                               np.abs(M) @ np.abs(x)), rtol, w)
        st["known_part"] = st["known_part"] or bool(np.any(w0 != 0))
    # R12
    bias = call("bias_regressor", q, dq, where=w)
    ndq = _amax(dq)
    if bias is not None and C is not None and g is not None:
        W2, w20 = bias
        scales = (np.abs(W2) @ np.abs(theta) + np.abs(w20),
                  np.abs(C).T @ np.abs(dq) + np.abs(C) @ np.abs(dq) + np.abs(g))
        if M is not None:
            scales += (_amax(M) * ndq * ndq,)
        led.value("bias_regressor", _score(W2 @ theta + w20, -C.T @ dq + g, *scales),
                  max(rtol, FD_TOL) if fd_bias else rtol, w)
    # R13
    filt = call("filter_regressors", q, dq, where=w)
    mom_dq = call("momentum_regressor", q, dq, where=w)
    if filt is not None and mom_dq is not None and bias is not None:
        err = max(_score(filt[0], mom_dq[0], mom_dq[0], filt[0]), _score(filt[1], bias[0], bias[0], filt[1]))
        led.value("filter_regressors", err, max(rtol, FD_TOL) if fd_filter else rtol, w)
    # R14: dM/dt = C + C^T, dM/dt by a central difference along dq
    if M is not None and C is not None and ndq > 0:
        u = dq / ndq
        Mp = call("mass_matrix", q + _FD_STEP * u, theta, where=w)
        Mm = call("mass_matrix", q - _FD_STEP * u, theta, where=w)
        if Mp is not None and Mm is not None:
            mdot = ndq * (Mp - Mm) / (2 * _FD_STEP)
            N = mdot - 2 * C
            led.value("christoffel_skew", _score(N, -N.T, mdot, 2 * C, _amax(M) * ndq), max(rtol, FD_TOL), w,
                      note=f"max|dM/dt - C - C^T| = {_amax(mdot - C - C.T):.3g}")
    # R16 and the reference of R18's rk4
    ref = None
    if tau is not None and (has_advance or form is not None):
        ref = _rk4(lambda *z_: call("forward_dynamics", *z_, where=w), q, dq, tau, theta, ADVANCE_STEP)
    if has_advance and tau is not None:
        adv = call("advance", q, dq, tau, theta, ADVANCE_STEP, where=w)
        if adv is not None and ref is not None:
            err = max(_step_score(adv[0], ref[0], q), _step_score(adv[1], ref[1], dq))
            led.value("advance", err, ADVANCE_TOL, w + f", h = {ADVANCE_STEP}")
    if form is not None:
        _kernel_checks(setup, state, w, tau, ref, aff, mom, bias, solve_tol)
    return st


def _validate_theta_checks(robot, led, call, p, theta, known_part):
    """R15 (after the states: it needs M positive definite at the sampled theta, and to know
    whether there is a known part)."""
    fn = getattr(robot, "validate_theta", None)
    if not callable(fn):
        led.fail("validate_theta", "robot.validate_theta is missing or not callable")
        return
    if theta is None:
        led.skip("validate_theta", "not run: M was not positive definite at any sampled state")
        return
    try:
        fn(np.array(theta, copy=True))
    except Exception as e:  # noqa: BLE001
        led.fail("validate_theta", f"validate_theta(theta = {np.round(theta, 4).tolist()}) raised {_exc(e)}, "
                                   f"though M(q; theta) was positive definite at the sampled states")
    else:
        led.ok("validate_theta")
    if known_part or p == 0:
        return
    try:
        fn(-np.array(theta, copy=True))
    except ValueError:
        led.ok("validate_theta")
    except Exception as e:  # noqa: BLE001
        led.fail("validate_theta", f"validate_theta(-theta) raised {_exc(e)}; it must raise ValueError")
    else:
        led.fail("validate_theta", "validate_theta(-theta) did not raise, though M(q; -theta) = -M(q; theta) is "
                                   "negative definite (no known part)")


def _physical_check(robot, led) -> None:
    """physical_inertias: a SerialChain's bodies at its nominal theta (the URDF's inertias, or
    pi0 for a payload map at theta = 0) through ``SerialChain.check_inertias``."""
    fn = getattr(robot, "check_inertias", None)
    if not callable(fn) or not hasattr(robot, "body_names"):
        led.skip("physical_inertias", "not a SerialChain (no per-body inertial parameters to check)")
        return
    try:
        theta = np.asarray(robot.nominal_theta(), dtype=float)
        fn(theta)
    except ValueError as e:
        led.fail("physical_inertias", str(e))
    except Exception as e:  # noqa: BLE001
        led.fail("physical_inertias", f"check_inertias raised {_exc(e)}")
    else:
        led.ok("physical_inertias")


# ---------------------------------------------------------------------------- compiled form
def _compiled_form(robot, n, p, led):
    """R17: the compiled form, if well formed enough to run the kernels on; else None."""
    names = ("compiled.regressor", "compiled.momentum", "compiled.filter_bias", "compiled.forward", "compiled.rk4")
    fn = getattr(robot, "compiled", None)
    if fn is None:
        for k in ("compiled.form", *names):
            led.skip(k, "the robot has no compiled()")
        return None
    try:
        form = fn()
    except Exception as e:  # noqa: BLE001
        led.fail("compiled.form", f"compiled() raised {_exc(e)}")
        return None
    if form is None:
        for k in ("compiled.form", *names):
            led.skip(k, "compiled() is None: the general path only")
        return None
    from . import registry
    from .models import _chain

    problems = []
    if not isinstance(form, CompiledForm):
        problems.append(f"compiled() must return an hsmc.CompiledForm (got {type(form).__name__})")
    rec = getattr(form, "record", None)
    size = getattr(form, "workspace_size", None)
    if not (isinstance(rec, tuple) and len(rec) == 3):
        problems.append(f"record must be a tuple (form, ints, reals) (got {type(rec).__name__})")
    else:
        code, ints, reals = rec
        if isinstance(code, (bool, np.bool_)) or not isinstance(code, (int, np.integer)) or not (
                0 <= int(code) < len(registry.ROBOT_FORM.names)):
            problems.append(f"record[0] must be a registry.ROBOT_FORM code in 0..{len(registry.ROBOT_FORM.names) - 1} "
                            f"(got {code!r})")
        for label, arr, dt in (("ints", ints, np.int64), ("reals", reals, np.float64)):
            if not (isinstance(arr, np.ndarray) and arr.dtype == dt and arr.ndim == 1 and arr.flags.c_contiguous):
                problems.append(f"record {label} must be a 1-d C-contiguous {np.dtype(dt).name} array")
    if isinstance(size, (bool, np.bool_)) or not isinstance(size, (int, np.integer)) or size < 0:
        problems.append(f"workspace_size must be an integer >= 0 (got {size!r})")
    if not problems:
        try:
            ws = form.workspace()
        except Exception as e:  # noqa: BLE001
            problems.append(f"workspace() raised {_exc(e)}")
        else:
            if not (isinstance(ws, np.ndarray) and ws.dtype == np.float64 and ws.shape == (int(size),)):
                problems.append(f"workspace() must return a float64 array of shape ({size},)")
    if not problems:
        code, ints, reals = rec
        if int(code) == registry.FORM_TWOLINK:
            if (n, p) != (2, 2) or size < 2:
                problems.append(f"form two_link_planar needs n = p = 2 and workspace_size >= 2 (got n = {n}, p = {p}, "
                                f"workspace_size = {size})")
        elif int(code) == registry.FORM_CHAIN:
            need = _chain.workspace_size(n)
            if ints.shape[0] < _chain.HDR or int(ints[0]) != n or int(ints[1]) != p or \
                    int(ints[5]) != _chain.LAYOUT_VERSION or int(ints[3]) > size or size < need:
                problems.append(f"form serial_chain: the ints header must give n = {n}, p = {p}, layout version "
                                f"{_chain.LAYOUT_VERSION} and a workspace of at least {need} <= workspace_size "
                                f"(got header {ints[:6].tolist()}, workspace_size = {size})")
    for msg in problems:
        led.fail("compiled.form", msg)
    if problems:
        return None
    led.ok("compiled.form")
    return form


def _pair_score(Wk, w0k, W, w0, theta) -> float:
    """Compiled (Wk, w0k) against Python (W, w0): the matrices, and the known parts on
    the scale of W theta + w0."""
    return max(_score(Wk, W, W), _score(w0k, w0, np.abs(W) @ np.abs(theta) + np.abs(w0)))


def _rk4_extra(kernel):
    """The arguments of ``_dynamics.rk4`` after ``tmp``: () or (kin_at_q = True, as the
    kinematics at q were just computed); None for a signature not known here."""
    try:
        names = list(inspect.signature(getattr(kernel, "py_func", kernel)).parameters)
    except (TypeError, ValueError):
        return None
    base = ["rob", "rws", "q", "dq", "tau", "theta", "h", "tmp"]
    if names == base:
        return ()
    if names == base + ["kin_at_q"]:
        return (True,)
    return None


def _kernel_checks(setup: _Setup, state: _State, w: str, tau, ref, aff, mom, bias, solve_tol):
    """R18 at one state: the compiled kernels against the robot's methods (``tau``,
    ``ref``, ``aff``, ``mom``, ``bias``: what they returned at ``state``)."""
    from .models import _dynamics as D

    form, led, n, p, call, rtol, fd_bias = setup.form, setup.led, setup.n, setup.p, setup.call, setup.rtol, \
        setup.fd_bias
    rob, f64 = form.record, (lambda z: np.ascontiguousarray(z, dtype=np.float64))
    q, dq, v, a, x, theta = (f64(z) for z in (state.q, state.dq, state.v, state.a, state.x, state.theta))

    def run(check, body):
        try:
            rws = form.workspace()
            D.kinematics(rob, rws, q)
            return body(rws)
        except Exception as e:  # noqa: BLE001
            led.fail(check, f"the kernel raised {_exc(e)}", where=w)
            return None

    if aff is not None:
        def reg(rws):
            Y, y0 = np.zeros((n, p)), np.zeros(n)
            D.regressor(rob, rws, dq, v, a, Y, y0)
            return Y, y0
        out = run("compiled.regressor", reg)
        if out is not None:
            led.value("compiled.regressor", _pair_score(*out, *aff, theta), rtol, w)
    if mom is not None:
        def mm(rws):
            W, w0 = np.zeros((n, p)), np.zeros(n)
            D.momentum(rob, rws, x, W, w0)
            return W, w0
        out = run("compiled.momentum", mm)
        if out is not None:
            led.value("compiled.momentum", _pair_score(*out, *mom, theta), rtol, w)
    if bias is not None:
        def fb(rws):
            W, w0 = np.zeros((n, p)), np.zeros(n)
            D.filter_bias(rob, rws, dq, W, w0)
            return W, w0
        out = run("compiled.filter_bias", fb)
        if out is not None:
            led.value("compiled.filter_bias", _pair_score(*out, *bias, theta),
                      max(rtol, FD_TOL) if fd_bias else rtol, w)
    if tau is not None:
        tau = f64(tau)
        ddq_py = call("forward_dynamics", q, dq, tau, theta, where=w)
        if ddq_py is not None:
            def fw(rws):
                ddq = np.zeros(n)
                D.forward(rob, rws, q, dq, tau, theta, ddq)
                return ddq
            out = run("compiled.forward", fw)
            if out is not None:
                led.value("compiled.forward", _score(out, ddq_py, ddq_py), solve_tol, w)
        extra = _rk4_extra(D.rk4)
        if ref is not None and extra is None:
            led.skip("compiled.rk4", "models._dynamics.rk4 has a signature this checker does not know")
        elif ref is not None:
            def rk(rws):
                qk, dqk = q.copy(), dq.copy()
                D.rk4(rob, rws, qk, dqk, tau, theta, float(ADVANCE_STEP), np.zeros((6, n)), *extra)
                return qk, dqk
            out = run("compiled.rk4", rk)
            if out is not None:
                err = max(_step_score(out[0], ref[0], q), _step_score(out[1], ref[1], dq))
                led.value("compiled.rk4", err, solve_tol, w + f", h = {ADVANCE_STEP}")


# ============================================================================ controller
_CONTROLLER_CHECKS = (
    ("attributes", (), "controller.model has integer n >= 1 and p >= 0, requires_plant_truth is a bool, and init "
                       "and step are callable (controller contract 1)"),
    ("init", ("init",),
     "init(q0, dq0, period) returns a state and leaves its inputs untouched (controller contract 2)"),
    ("init_pure", ("init",), "two calls of init with the same inputs give equal states"),
    ("step_output", ("step",), "step returns (output, state) with tau (n), theta_hat (p), e (n), s (n) and a "
                               "non-negative int candidate (controller contract 3)"),
    ("finite_torque", ("step",), "the torque is finite"),
    ("step_pure", ("step",), "step on equal inputs returns equal outputs and next states (controller contract 3)"),
    ("state_untouched", ("step",), "step does not modify its input state"),
    ("observation_untouched", ("step",), "step does not modify the observation's arrays"),
    ("truth_unused", ("step",), "a controller with requires_plant_truth = False ignores theta_true "
                                "(controller contract 1)"),
    ("replay", ("step",), "continuing from a saved state reproduces the run (the state is a value; "
                          "controller contract 2)"),
)


def _leaves(x, path="", depth=0, seen=None):
    """(path, value) for every leaf of a nested state / output (arrays and scalars)."""
    if x is None or isinstance(x, (str, bytes, bool, int, float, complex, np.generic, np.ndarray)):
        return [(path, x)]
    seen = set() if seen is None else seen
    if depth > 20 or id(x) in seen:
        return [(path, x)]
    seen = seen | {id(x)}
    if isinstance(x, tuple) and hasattr(x, "_fields"):
        items = [(f".{f}", v) for f, v in zip(x._fields, x)]
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        items = [(f".{f.name}", getattr(x, f.name)) for f in dataclasses.fields(x)]
    elif isinstance(x, dict):
        items = [(f"[{k!r}]", v) for k, v in x.items()]
    elif isinstance(x, (tuple, list)):
        items = [(f"[{i}]", v) for i, v in enumerate(x)]
    elif hasattr(x, "__dict__"):
        items = [(f".{k}", v) for k, v in vars(x).items()]
    else:
        return [(path, x)]
    return [leaf for key, v in items for leaf in _leaves(v, path + key, depth + 1, seen)]


def _snapshot(x):
    return [(p, np.array(v, copy=True) if isinstance(v, np.ndarray) else copy.copy(v)) for p, v in _leaves(x)]


def _clone(x):
    try:
        return copy.deepcopy(x)
    except Exception:  # noqa: BLE001 - an uncopyable state is passed as is
        return x


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        try:
            a, b = np.asarray(a), np.asarray(b)
            if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
                return False
            if a.dtype.kind in "fc":
                return bool(np.array_equal(a, b, equal_nan=True))
            return bool(np.array_equal(a, b))
        except Exception:  # noqa: BLE001
            return False
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001
        return a is b


def _difference(a_leaves, b_leaves) -> str | None:
    """None if two snapshots are equal, else which leaf differs (and by how much)."""
    if [p for p, _ in a_leaves] != [p for p, _ in b_leaves]:
        return f"different structure ({len(a_leaves)} vs {len(b_leaves)} leaves)"
    for (path, x), (_, y) in zip(a_leaves, b_leaves):
        if not _same(x, y):
            try:
                d = _amax(np.asarray(x, float) - np.asarray(y, float))
                return f"{path or 'value'} differs (max |difference| = {d:.3g})"
            except Exception:  # noqa: BLE001
                return f"{path or 'value'} differs ({x!r} vs {y!r})"
    return None


def _output_leaves(out):
    fields = ("tau", "theta_hat", "candidate", "e", "s", "switch")
    return [(p, np.array(v, copy=True) if isinstance(v, np.ndarray) else copy.copy(v))
            for f in fields for p, v in _leaves(getattr(out, f, None), f)]


def _check_output(led, res, n, p, where):
    """C4, C5 on what step returned; the ControlOutput and next state, or None."""
    if not (isinstance(res, tuple) and len(res) == 2):
        led.fail("step_output", f"step must return (ControlOutput, state) (got {type(res).__name__})", where=where)
        return None
    out, nxt = res
    problems = []
    for name, shape in (("tau", (n,)), ("theta_hat", (p,)), ("e", (n,)), ("s", (n,))):
        if not hasattr(out, name):
            problems.append(f"the output has no {name}")
            continue
        try:
            arr = np.asarray(getattr(out, name), dtype=float)
        except Exception as e:  # noqa: BLE001
            problems.append(f"{name} is not a float array ({_exc(e)})")
            continue
        if arr.shape != shape:
            problems.append(f"{name} has shape {arr.shape}, expected {shape}")
        elif name == "tau":
            if np.all(np.isfinite(arr)):
                led.ok("finite_torque")
            else:
                led.fail("finite_torque", f"tau = {arr.tolist()} is not finite", where=where)
        elif not np.all(np.isfinite(arr)):
            problems.append(f"{name} = {arr.tolist()} is not finite")
    cand = getattr(out, "candidate", None)
    if isinstance(cand, (bool, np.bool_)) or not isinstance(cand, (int, np.integer)) or cand < 0:
        problems.append(f"candidate must be a non-negative int (got {cand!r})")
    switch = getattr(out, "switch", None)
    if switch is not None and not isinstance(switch, SwitchRecord):
        problems.append(f"switch must be None or an hsmc.SwitchRecord (got {type(switch).__name__})")
    for msg in problems:
        led.fail("step_output", f"{msg}", where=where)
    if not problems:
        led.ok("step_output")
    return out, nxt


def check_controller(controller, *, seed: int = 0, n_steps: int = 150, period: float = 1e-3) -> ConformanceReport:
    """Check ``controller`` against the controller contract (rules C1-C10 of :mod:`hsmc.testing`).

    Returns a :class:`ConformanceReport` when every check passes; raises one
    :class:`ConformanceError` listing every failed check otherwise."""
    try:
        model = controller.model
        subject = f"check_controller({type(controller).__name__} on {model!r})"
    except Exception:  # noqa: BLE001
        model, subject = None, f"check_controller(<{type(controller).__name__}>)"
    led = _Ledger(subject)
    for name, methods, meaning in _CONTROLLER_CHECKS:
        led.declare(name, methods, meaning)
    if model is None:
        led.fail("attributes", "controller.model is missing or raised")
        return led.finish()
    dims = _dims(model, led, owner="controller.model")
    try:
        truth_flag = controller.requires_plant_truth
    except Exception as e:  # noqa: BLE001
        led.fail("attributes", f"requires_plant_truth raised {_exc(e)}")
        truth_flag = None
    if truth_flag is not None and not isinstance(truth_flag, (bool, np.bool_)):
        led.fail("attributes", f"requires_plant_truth must be a bool (got {truth_flag!r})")
        truth_flag = None
    for m in ("init", "step"):
        if not callable(getattr(controller, m, None)):
            led.fail("attributes", f"controller.{m} is missing or not callable")
    if dims is None or truth_flag is None or led.bad("attributes"):
        return led.finish()
    n, p = dims
    needs_truth = bool(truth_flag)
    smp = _Sampler(model, n, p, seed, led)
    theta_true = smp.base.copy()
    # C2, C3
    q0, dq0 = smp.q(), 0.1 * smp.vec()
    states = []
    for _ in range(2):
        a0, b0 = q0.copy(), dq0.copy()
        try:
            states.append(controller.init(a0, b0, period))
        except Exception as e:  # noqa: BLE001
            led.fail("init", f"init(q0, dq0, {period}) raised {_exc(e)}")
            return led.finish()
        if not (np.array_equal(a0, q0) and np.array_equal(b0, dq0)):
            led.fail("init", "init modified q0 or dq0")
    if states[0] is None:
        led.fail("init", "init returned None instead of a state")
        return led.finish()
    led.ok("init")
    diff = _difference(_snapshot(states[0]), _snapshot(states[1]))
    if diff:
        led.fail("init_pure", f"two calls of init(q0, dq0) gave different states: {diff}")
    else:
        led.ok("init_pure")
    # the run: C4-C9 at every sample, then C10
    k0 = int(n_steps) // 2
    saved, observations, outputs = _controller_run(led, controller, smp, states[0], int(n_steps), k0, period,
                                                   needs_truth, theta_true, n, p)
    _controller_replay(led, controller, saved, observations, outputs, k0, int(n_steps), period)
    return led.finish()


def _controller_run(led, controller, smp, state, n_steps, k0, period, needs_truth, theta_true, n, p):
    """C4-C9 at every sample of a run of ``n_steps`` random observations from ``state``;
    returns (the state before sample k0, the observations, each sample's outputs)."""
    saved, observations, outputs = None, [], []
    for k in range(n_steps):
        obs = Observation(k, k * period, smp.q(), smp.vec(), smp.q(), smp.vec(), smp.vec(),
                          theta_true.copy() if needs_truth else None)
        where = f"sample {k}"
        observations.append(_clone(obs))
        if k == k0:
            saved = state
        obs_before, state_before = _snapshot(obs), _snapshot(state)
        state_copy, obs_copy = _clone(state), _clone(obs)
        try:
            res = controller.step(state, obs, period)
        except Exception as e:  # noqa: BLE001
            led.fail("step_output", f"step raised {_exc(e)}" + ("" if needs_truth else " (theta_true = None)"),
                     where=where)
            break
        diff = _difference(_snapshot(state), state_before)
        if diff:
            led.fail("state_untouched", f"step modified its input state: {diff}", where=where)
        else:
            led.ok("state_untouched")
        diff = _difference(_snapshot(obs), obs_before)
        if diff:
            led.fail("observation_untouched", f"step modified the observation: {diff}", where=where)
        else:
            led.ok("observation_untouched")
        checked = _check_output(led, res, n, p, where)
        if checked is None:
            break
        out, nxt = checked
        outputs.append(_output_leaves(out))
        pure = False
        try:
            out2, nxt2 = controller.step(_clone(state_copy), _clone(obs_copy), period)
        except Exception as e:  # noqa: BLE001
            led.fail("step_pure", f"a second call of step on the same inputs raised {_exc(e)}", where=where)
        else:
            diff = _difference(_output_leaves(out), _output_leaves(out2)) or _difference(_snapshot(nxt),
                                                                                        _snapshot(nxt2))
            if diff:
                led.fail("step_pure", f"two calls of step on equal inputs differ: {diff}", where=where)
            else:
                led.ok("step_pure")
                pure = True
        if not needs_truth and pure:  # (an impure step differs anyway: C6 says so)
            try:
                out3, _ = controller.step(_clone(state_copy), _clone(obs_copy)._replace(theta_true=theta_true.copy()),
                                          period)
            except Exception as e:  # noqa: BLE001
                led.fail("truth_unused", f"step with theta_true given raised {_exc(e)}", where=where)
            else:
                diff = _difference(_output_leaves(out), _output_leaves(out3))
                if diff:
                    led.fail("truth_unused", f"the output changed when theta_true was given: {diff}", where=where)
                else:
                    led.ok("truth_unused")
        state = nxt
    if needs_truth:
        led.skip("truth_unused", "the controller requires the plant's truth")
    else:
        led.skip("truth_unused", "not run: step was not pure at any sample (see step_pure)")
    return saved, observations, outputs


def _controller_replay(led, controller, saved, observations, outputs, k0, n_steps, period):
    """C10: replaying the run from the state saved at sample k0 gives the same outputs."""
    if saved is None or len(outputs) < n_steps:
        led.skip("replay", "not run: the run did not reach its end")
        return
    state = saved
    for k in range(k0, n_steps):
        try:
            out, state = controller.step(state, _clone(observations[k]), period)
        except Exception as e:  # noqa: BLE001
            led.fail("replay", f"step raised {_exc(e)} when replaying sample {k} from the state saved at {k0}")
            break
        diff = _difference(_output_leaves(out), outputs[k])
        if diff:
            led.fail("replay", f"replaying from the state saved at sample {k0} differs at sample {k}: {diff}")
            break
    else:
        led.ok("replay")
