"""Studies: configs, scenarios, batches and sweeps, metrics and plots."""


from .._lazy import attach

_NAMES = {
    "BatchResult": ".batch",
    "run_batch": ".batch",
    "ConfigError": ".config",
    "ScenarioConfig": ".config",
    "load_config": ".config",
    "compute_metrics": ".metrics",
    "iae": ".metrics",
    "rms": ".metrics",
    "Components": ".scenario",
    "Scenario": ".scenario",
}


__all__ = sorted(n for n in _NAMES if not n.startswith("_"))
__getattr__, __dir__ = attach(globals(), _NAMES)
