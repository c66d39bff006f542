"""Simulation: references, the sampled-data loop (general and compiled), trajectories."""


from .._lazy import attach

_NAMES = {
    "PointToPoint": ".references",
    "PrefilteredSquareWave": ".references",
    "Reference": ".references",
    "SampledTrajectory": ".references",
    "Sinusoid": ".references",
    "Actuator": ".nonideal",
    "CommandTiming": ".nonideal",
    "Friction": ".nonideal",
    "NonIdealities": ".nonideal",
    "Sensors": ".nonideal",
    "Trajectory": ".results",
    "csv_columns": ".results",
    "DivergenceError": ".simulator",
    "MeasurementNoise": ".simulator",
    "ParameterJump": ".simulator",
    "Timing": ".simulator",
    "simulate": ".simulator",
}


__all__ = sorted(n for n in _NAMES if not n.startswith("_"))
__getattr__, __dir__ = attach(globals(), _NAMES)
