"""Control: the laws of Sections II and III, their settings, and the compiled control sample."""

from .candidates import CandidateFamily
from .controllers import (AdaptiveSMC, ClassicalSMC, ComputedTorque, ControlOutput, HybridSMC, Observation,
                          SwitchRecord, sliding_variables)
from .criteria import MeasuredCriterion, OracleCriterion
from .supervisors import Instantaneous, PreRouted

__all__ = ["AdaptiveSMC", "CandidateFamily", "ClassicalSMC", "ComputedTorque", "ControlOutput", "HybridSMC",
           "Instantaneous", "MeasuredCriterion", "Observation", "OracleCriterion", "PreRouted", "SwitchRecord",
           "sliding_variables"]
