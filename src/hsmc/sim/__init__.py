"""Simulation: references, the sampled-data loop (general and compiled), trajectories."""

from .references import PointToPoint, PrefilteredSquareWave, Reference, SampledTrajectory, Sinusoid
from .results import Trajectory, csv_columns
from .simulator import DivergenceError, MeasurementNoise, ParameterJump, Timing, simulate

__all__ = ["DivergenceError", "MeasurementNoise", "ParameterJump", "PointToPoint", "PrefilteredSquareWave", "Reference",
           "SampledTrajectory", "Sinusoid", "Timing", "Trajectory", "csv_columns", "simulate"]
