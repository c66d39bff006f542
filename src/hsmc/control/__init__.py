"""Control: the laws of Sections II and III, their settings, and the compiled control sample."""


from .._lazy import attach

_NAMES = {
    "CandidateFamily": ".candidates",
    "AdaptiveSMC": ".controllers",
    "ClassicalSMC": ".controllers",
    "ComputedTorque": ".controllers",
    "ControlOutput": ".controllers",
    "HybridSMC": ".controllers",
    "Observation": ".controllers",
    "SwitchRecord": ".controllers",
    "sliding_variables": ".controllers",
    "MeasuredCriterion": ".criteria",
    "OracleCriterion": ".criteria",
    "Instantaneous": ".supervisors",
    "PreRouted": ".supervisors",
}


__all__ = sorted(n for n in _NAMES if not n.startswith("_"))
__getattr__, __dir__ = attach(globals(), _NAMES)
