"""hsmc: multi-model hybrid sliding mode control for robot manipulators.

Implements Islam & Liu, "Robust Tracking Using Hybrid Control System": classical and
adaptive sliding mode control with parameter projection, and the multi-model hybrid SMC
that resets the adaptive estimate to the candidate model that best approximates the
plant (Algorithm 1, pre-routed; Algorithm 2, instantaneous), with a dwell time.

Entry points: :class:`Scenario` (configs, CLI, notebooks) and :func:`simulate` (any
components, the general path).  See README.md and docs/.
"""

from .batch import BatchResult, run_batch
from .candidates import CandidateFamily
from .config import ConfigError, ScenarioConfig, load_config
from .controllers import (AdaptiveSMC, ClassicalSMC, ComputedTorque, ControlOutput, HybridSMC, Observation,
                          SwitchRecord)
from .criteria import MeasuredCriterion, OracleCriterion
from .metrics import compute_metrics, iae, rms
from .references import PrefilteredSquareWave, Reference, SampledTrajectory, Sinusoid
from .results import Trajectory, csv_columns
from .robots import Robot, TwoLinkPlanar
from .scenario import Scenario
from .simulator import DivergenceError, ParameterJump, Timing, simulate
from .supervisors import Instantaneous, PreRouted

__version__ = "0.1.0"

__all__ = [
    "AdaptiveSMC", "BatchResult", "CandidateFamily", "ClassicalSMC", "ComputedTorque", "ConfigError", "ControlOutput",
    "DivergenceError", "HybridSMC", "Instantaneous", "MeasuredCriterion", "Observation", "OracleCriterion",
    "ParameterJump", "PreRouted", "PrefilteredSquareWave", "Reference", "Robot", "SampledTrajectory",
    "Scenario", "ScenarioConfig", "Sinusoid", "SwitchRecord", "Timing", "Trajectory", "TwoLinkPlanar",
    "compute_metrics", "csv_columns", "iae", "load_config", "rms", "run_batch", "simulate",
]
