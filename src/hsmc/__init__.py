"""hsmc: multi-model hybrid sliding mode control for robot manipulators.

Implements Islam & Liu, "Robust Tracking Using Hybrid Control System": classical and
adaptive sliding mode control with parameter projection, and the multi-model hybrid SMC
that resets the adaptive estimate to the candidate model that best approximates the
plant (Algorithm 1, pre-routed; Algorithm 2, instantaneous), with a dwell time.

The layout follows the data (docs/architecture.md): ``models`` (robots) -> ``control``
(laws, candidates, criteria, supervisors) -> ``sim`` (references, the loop, results) ->
``study`` (configs, scenarios, batches, metrics, plots) -> ``paper`` and the CLI.
Entry points: :class:`Scenario` (configs, CLI, notebooks) and :func:`simulate` (any
components).  See README.md and docs/.
"""

from ._lazy import attach

__version__ = "0.2.0"

#: the public names, each imported on first use (``hsmc._lazy``): ``import hsmc`` is cheap
_NAMES = {
    **dict.fromkeys(["AdaptiveSMC", "CandidateFamily", "ClassicalSMC", "ComputedTorque", "ControlOutput", "HybridSMC",
                     "Instantaneous", "MeasuredCriterion", "Observation", "OracleCriterion", "PreRouted",
                     "SwitchRecord"], ".control"),
    **dict.fromkeys(["CompiledForm", "JointFrictionModel", "Robot", "TwoLinkPlanar"], ".models"),
    **dict.fromkeys(["Actuator", "CommandTiming", "DivergenceError", "Friction", "MeasurementNoise", "NonIdealities",
                     "ParameterJump", "PointToPoint", "PrefilteredSquareWave", "Sensors",
                     "Reference", "SampledTrajectory", "Sinusoid", "Timing", "Trajectory", "csv_columns", "simulate"],
                    ".sim"),
    **dict.fromkeys(["BatchResult", "Components", "ConfigError", "Scenario", "ScenarioConfig", "compute_metrics", "iae",
                     "load_config", "rms", "run_batch"], ".study"),
    "testing": ".testing",  # hsmc.testing.check_robot, check_controller
}
__getattr__, __dir__ = attach(globals(), _NAMES)

__all__ = [
    "Actuator", "AdaptiveSMC", "BatchResult", "CandidateFamily", "ClassicalSMC", "CommandTiming", "CompiledForm", "Components", "ComputedTorque",
    "ConfigError", "ControlOutput", "DivergenceError", "Friction", "HybridSMC", "Instantaneous", "JointFrictionModel",
    "MeasuredCriterion", "MeasurementNoise", "NonIdealities", "Observation", "OracleCriterion", "ParameterJump", "PointToPoint", "PreRouted",
    "PrefilteredSquareWave",
    "Reference", "Robot", "SampledTrajectory", "Scenario", "ScenarioConfig", "Sensors", "Sinusoid", "SwitchRecord", "Timing",
    "Trajectory", "TwoLinkPlanar", "compute_metrics", "csv_columns", "iae", "load_config", "rms", "run_batch",
    "simulate", "testing",
]
