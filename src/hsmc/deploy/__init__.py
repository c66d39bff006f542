"""Deployment: the simulator's controller on a real arm (docs/deploy.md).

``RealtimeController`` steps the compiled control sample from a robot's own loop;
``SafetyLayer`` wraps it with the limits, the safe actions and a watchdog; ``ur``,
``franka`` map the robots' interfaces onto it (optional extras); ``rehearsal`` runs it
against a MuJoCo plant in another process, paced to wall-clock time (``hsmc rehearse``).

This package sits above ``study`` (it builds from scenarios) and below ``cli.py``;
nothing but the CLI and the benchmarks imports it.
"""

from .realtime import RealtimeController, RingLog, describe_trip, unsupported_reason
from .safety import Reason, SafetyLayer, SafetyLimits, Watchdog

__all__ = ["RealtimeController", "RingLog", "describe_trip", "unsupported_reason", "Reason", "SafetyLayer",
           "SafetyLimits", "Watchdog"]
