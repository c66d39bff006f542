"""hsmc.testing: the conformance checkers pass on every built-in component and fail, naming
the right check, on deliberately broken ones (without a traceback out of the checker)."""

import functools

import numpy as np
import pytest

import hsmc
from hsmc.testing import ConformanceError, ConformanceReport, check_controller, check_robot

TWO_LINK = hsmc.TwoLinkPlanar()


# ----------------------------------------------------------------------------------------
# components
# ----------------------------------------------------------------------------------------


class RegressorOnly(hsmc.Robot):
    """A user robot with only ``regressor``: the 2-link physics, every other method the
    base class's defaults (general path, finite-difference filter regressors)."""

    n = 2
    p = 2

    def regressor(self, q, dq, v, a):
        return TWO_LINK.regressor(q, dq, v, a)


class PrintedCoriolis(RegressorOnly):
    """The paper's printed C for the 2-link arm: c11 = -2 h dq2, c12 = -h dq2, c21 = h dq1,
    c22 = 0 (h = theta2 sin q2).  C dq is the same as the Christoffel C's, so the dynamics
    and the regressor are consistent, but dM/dt - 2C is not skew."""

    def regressor(self, q, dq, v, a):
        c, s = np.cos(q[1]), np.sin(q[1])
        return np.array([[a[0], (2 + 2 * c) * a[0] + (1 + c) * a[1] - s * (2 * dq[1] * v[0] + dq[1] * v[1])],
                         [0.0, (1 + c) * a[0] + a[1] + s * dq[0] * v[0]]])


class AsymmetricMass(RegressorOnly):
    """m12 gets an extra 0.3 theta2, m21 not: M is not symmetric (regressor consistent)."""

    def regressor(self, q, dq, v, a):
        y = TWO_LINK.regressor(q, dq, v, a)
        y[0, 1] += 0.3 * a[1]
        return y


class WrongShapeRegressor(RegressorOnly):
    def regressor(self, q, dq, v, a):
        return np.hstack([TWO_LINK.regressor(q, dq, v, a), np.zeros((2, 1))])  # n x (p + 1)


class RaisingGravity(hsmc.TwoLinkPlanar):
    def gravity(self, q, theta):
        raise RuntimeError("no gravity today")


class MutatingMass(hsmc.TwoLinkPlanar):
    def mass_matrix(self, q, theta):
        out = super().mass_matrix(q, theta)
        q[0] = 0.0
        return out


class WrongMomentum(hsmc.TwoLinkPlanar):
    """The Python momentum regressor is twice the compiled kernel's (and than M x)."""

    def momentum_regressor(self, q, x):
        w, w0 = super().momentum_regressor(q, x)
        return 2.0 * w, w0


class BrokenForm(hsmc.TwoLinkPlanar):
    def compiled(self):
        form = super().compiled()
        return hsmc.CompiledForm((form.record[0], form.record[1].astype(np.int32), form.record[2]), 2)


class NegativeNominal(RegressorOnly):
    def nominal_theta(self):
        return np.array([-1.0, 1.0])


class NoJoints(RegressorOnly):
    n = 0


class LongStep(hsmc.TwoLinkPlanar):
    def advance(self, q, dq, tau, theta, h):
        return super().advance(q, dq, tau, theta, 2 * h)


@functools.lru_cache(maxsize=None)
def example_chain(name):
    pytest.importorskip("pinocchio")
    pytest.importorskip("example_robot_data")
    from hsmc.models.serial_chain import SerialChain

    return SerialChain.example(name)


def controller(kind, **extra):
    return hsmc.Scenario.from_dict({"controller": {"kind": kind, **extra}}).components().controller


class Wrapped:
    """A user controller delegating to a built-in one (``hsmc.AdaptiveSMC`` on the arm)."""

    def __init__(self, inner=None):
        self.inner = inner or hsmc.AdaptiveSMC(TWO_LINK)
        self.model = self.inner.model
        self.requires_plant_truth = self.inner.requires_plant_truth

    def init(self, q0, dq0, period):
        return self.inner.init(q0, dq0, period)

    def step(self, state, obs, period):
        return self.inner.step(state, obs, period)


class MutatesObservation(Wrapped):
    def step(self, state, obs, period):
        out = super().step(state, obs, period)
        obs.q[0] += 1.0
        return out


class MutatesState(Wrapped):
    def step(self, state, obs, period):
        out = super().step(state, obs, period)
        state.theta_hat[:] = 0.5
        return out


class HiddenCounter(Wrapped):
    """Impure: a counter kept in the object, not in the state."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def step(self, state, obs, period):
        out, nxt = super().step(state, obs, period)
        self.count += 1
        return out._replace(tau=out.tau + 1e-3 * self.count), nxt


class NaNTorque(Wrapped):
    def step(self, state, obs, period):
        out, nxt = super().step(state, obs, period)
        tau = out.tau.copy()
        tau[0] = np.nan
        return out._replace(tau=tau), nxt


class ReadsTruth(Wrapped):
    """Declares requires_plant_truth = False but uses theta_true when it is there."""

    def step(self, state, obs, period):
        out, nxt = super().step(state, obs, period)
        if obs.theta_true is not None:
            out = out._replace(tau=out.tau + obs.theta_true[0])
        return out, nxt


class WrongThetaHat(Wrapped):
    def step(self, state, obs, period):
        out, nxt = super().step(state, obs, period)
        return out._replace(theta_hat=np.zeros(3)), nxt


class RaisingStep(Wrapped):
    def step(self, state, obs, period):
        if obs.k == 5:
            raise RuntimeError("sample 5")
        return super().step(state, obs, period)


def failed(exc_info) -> tuple:
    return exc_info.value.failed


# ----------------------------------------------------------------------------------------
# built-in robots pass
# ----------------------------------------------------------------------------------------

CORE = ("slotine_li", "regressor_linearity", "mass_symmetric", "mass_positive_definite", "forward_dynamics",
        "momentum_regressor", "bias_regressor", "christoffel_skew", "validate_theta")
KERNELS = ("compiled.form", "compiled.regressor", "compiled.momentum", "compiled.filter_bias", "compiled.forward",
           "compiled.rk4")


@pytest.mark.parametrize("name", ["two_link", "regressor_only", "ur5", "panda"])
def test_robots_conform(name):
    robot = {"two_link": lambda: hsmc.TwoLinkPlanar(), "regressor_only": RegressorOnly,
             "ur5": lambda: example_chain("ur5"), "panda": lambda: example_chain("panda")}[name]()
    report = check_robot(robot)
    assert isinstance(report, ConformanceReport) and report.passed
    for check in CORE:
        assert check in report.checks_run, check
    compiled = robot.compiled() is not None
    for check in KERNELS:
        assert (check in report.checks_run) == compiled, check
    assert ("advance" in report.checks_run) == hasattr(robot, "advance")
    # the exact identities hold to roundoff, far inside the tolerance
    for check in ("slotine_li", "momentum_regressor", "forward_dynamics", "mass_symmetric"):
        assert report[check].max_error < 1e-12, (check, report[check])
    assert report["mass_positive_definite"].max_error < 0  # -lambda_min / lambda_max
    assert "slotine_li" in str(report)


def test_mujoco_plant_conforms():
    """advance by another integrator (MuJoCo's RK4) agrees with RK4 of forward_dynamics."""
    pytest.importorskip("mujoco")
    from hsmc.models.mujoco_plant import MujocoTwoLink

    report = check_robot(MujocoTwoLink())
    assert "advance" in report.checks_run and report["advance"].max_error < 1e-6


def test_report_is_deterministic_in_the_seed():
    a, b = check_robot(RegressorOnly(), seed=3), check_robot(RegressorOnly(), seed=3)
    assert a.max_errors == b.max_errors
    assert check_robot(RegressorOnly(), seed=4, n_states=2)["slotine_li"].count == 2


# ----------------------------------------------------------------------------------------
# broken robots fail, naming the check
# ----------------------------------------------------------------------------------------


def test_printed_coriolis_fails_the_skew_check_only_where_it_should():
    with pytest.raises(ConformanceError) as err:
        check_robot(PrintedCoriolis())
    names = failed(err)
    assert "christoffel_skew" in names
    # C dq is right, so the dynamics are consistent: the identities that use C dq hold
    for ok in ("slotine_li", "forward_dynamics", "inverse_dynamics", "momentum_regressor", "mass_symmetric"):
        assert ok not in names, ok
    msg = str(err.value)
    assert "christoffel_skew" in msg and "tolerance" in msg and "mass_matrix, coriolis_matrix" in msg
    assert isinstance(err.value, AssertionError)
    assert err.value.report["christoffel_skew"].max_error > 1e-2


def test_asymmetric_mass_matrix_fails():
    with pytest.raises(ConformanceError) as err:
        check_robot(AsymmetricMass())
    assert "mass_symmetric" in failed(err)
    assert err.value.report["mass_symmetric"].max_error > 0.1


def test_wrong_shape_regressor_is_reported_not_raised():
    with pytest.raises(ConformanceError) as err:
        check_robot(WrongShapeRegressor())
    assert "outputs.regressor" in failed(err)
    assert "has shape (2, 3), expected (2, 2)" in str(err.value)
    # what depends on it is not run, and not reported as a failure of its own
    assert "slotine_li" not in failed(err) and err.value.report["slotine_li"].skipped


def test_raising_method_is_reported_not_raised():
    with pytest.raises(ConformanceError) as err:
        check_robot(RaisingGravity())
    assert failed(err) == ("outputs.gravity",)
    assert "RuntimeError: no gravity today" in str(err.value)


def test_method_mutating_its_input_fails():
    with pytest.raises(ConformanceError) as err:
        check_robot(MutatingMass())
    assert "inputs_untouched" in failed(err)
    assert "mass_matrix modified its argument q" in str(err.value)


def test_python_methods_disagreeing_with_the_compiled_kernels_fail():
    with pytest.raises(ConformanceError) as err:
        check_robot(WrongMomentum())
    assert {"momentum_regressor", "compiled.momentum"} <= set(failed(err))
    assert "compiled.regressor" not in failed(err)


def test_malformed_compiled_form_fails_without_running_the_kernels():
    with pytest.raises(ConformanceError) as err:
        check_robot(BrokenForm())
    assert failed(err) == ("compiled.form",)
    assert "int64" in str(err.value)


def test_non_positive_definite_mass_matrix_fails():
    with pytest.raises(ConformanceError) as err:
        check_robot(NegativeNominal())
    assert "mass_positive_definite" in failed(err)
    assert "lambda_min" in str(err.value)


def test_bad_attributes_fail():
    with pytest.raises(ConformanceError) as err:
        check_robot(NoJoints())
    assert failed(err) == ("attributes",)
    assert "robot.n must be an integer >= 1" in str(err.value)


def test_advance_of_the_wrong_length_fails():
    with pytest.raises(ConformanceError) as err:
        check_robot(LongStep())
    assert failed(err) == ("advance",)


def test_every_failure_is_listed():
    """One error lists all failed checks, each with its numbers."""
    with pytest.raises(ConformanceError) as err:
        check_robot(PrintedCoriolis())
    msg = str(err.value)
    assert msg.count("\n  - ") == len(failed(err)) >= 2  # skew, and the bias regressor (-C^T dq)
    for name in failed(err):
        assert name in msg


# ----------------------------------------------------------------------------------------
# controllers
# ----------------------------------------------------------------------------------------

CONTROLLERS = {
    "computed_torque": {"kind": "computed_torque"},
    "smc": {"kind": "smc"},
    "adaptive_smc": {"kind": "adaptive_smc"},
    **{f"hybrid_{a}_{c}": {"kind": "hybrid", "supervisor": {"algorithm": a}, "criterion": {"kind": c}}
       for a in ("alg1", "alg2") for c in ("measured", "oracle")},
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_builtin_controllers_conform(name):
    ctrl = controller(**CONTROLLERS[name])
    report = check_controller(ctrl)
    assert report.passed
    expected = {"attributes", "init", "init_pure", "step_output", "finite_torque", "step_pure", "state_untouched",
                "observation_untouched", "replay"}
    assert expected <= set(report.checks_run)
    # theta_true = None is what those that do not need the truth were run with
    assert ("truth_unused" in report.checks_run) == (not ctrl.requires_plant_truth)


def test_adaptive_smc_on_ur5_conforms():
    check_controller(hsmc.AdaptiveSMC(example_chain("ur5")), n_steps=60)


def test_controller_on_a_python_robot_conforms():
    check_controller(hsmc.AdaptiveSMC(RegressorOnly()), n_steps=40)  # the general path of step


@pytest.mark.parametrize("broken, check", [
    (MutatesObservation, "observation_untouched"),
    (MutatesState, "state_untouched"),
    (HiddenCounter, "step_pure"),
    (NaNTorque, "finite_torque"),
    (ReadsTruth, "truth_unused"),
    (WrongThetaHat, "step_output"),
    (RaisingStep, "step_output"),
])
def test_broken_controllers_fail(broken, check):
    with pytest.raises(ConformanceError) as err:
        check_controller(broken(), n_steps=30)
    assert check in failed(err), str(err.value)


def test_hidden_state_breaks_replay_too():
    with pytest.raises(ConformanceError) as err:
        check_controller(HiddenCounter(), n_steps=30)
    assert {"step_pure", "replay"} <= set(failed(err))
    assert "tau differs" in str(err.value)


def test_a_plain_wrapper_conforms():
    assert check_controller(Wrapped(), n_steps=30).passed
