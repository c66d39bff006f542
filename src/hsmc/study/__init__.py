"""Studies: configs, scenarios, batches and sweeps, metrics and plots."""

from .batch import BatchResult, run_batch
from .config import ConfigError, ScenarioConfig, load_config
from .metrics import compute_metrics, iae, rms
from .scenario import Components, Scenario

__all__ = ["BatchResult", "Components", "ConfigError", "Scenario", "ScenarioConfig", "compute_metrics", "iae",
           "load_config", "rms", "run_batch"]
