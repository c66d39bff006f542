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

from .control import (AdaptiveSMC, CandidateFamily, ClassicalSMC, ComputedTorque, ControlOutput, HybridSMC,
                      Instantaneous, MeasuredCriterion, Observation, OracleCriterion, PreRouted, SwitchRecord)
from .models import CompiledForm, Robot, TwoLinkPlanar
from .sim import (DivergenceError, MeasurementNoise, ParameterJump, PointToPoint, PrefilteredSquareWave, Reference,
                  SampledTrajectory, Sinusoid, Timing, Trajectory, csv_columns, simulate)
from .study import (BatchResult, Components, ConfigError, Scenario, ScenarioConfig, compute_metrics, iae,
                    load_config, rms, run_batch)

from . import testing  # noqa: E402  (hsmc.testing.check_robot, check_controller)

__version__ = "0.2.0"

__all__ = [
    "AdaptiveSMC", "BatchResult", "CandidateFamily", "ClassicalSMC", "CompiledForm", "Components", "ComputedTorque",
    "ConfigError", "ControlOutput", "DivergenceError", "HybridSMC", "Instantaneous", "MeasuredCriterion",
    "MeasurementNoise", "Observation", "OracleCriterion", "ParameterJump", "PointToPoint", "PreRouted",
    "PrefilteredSquareWave",
    "Reference", "Robot", "SampledTrajectory", "Scenario", "ScenarioConfig", "Sinusoid", "SwitchRecord", "Timing",
    "Trajectory", "TwoLinkPlanar", "compute_metrics", "csv_columns", "iae", "load_config", "rms", "run_batch",
    "simulate", "testing",
]
