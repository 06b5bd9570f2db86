"""Experiments: reach, occupancy, frontier, fallback, noise. Each builds arms on shared seeds and runs them."""

from .common import ExperimentError, Interrupted, RunResult, Settings, run_arms
from .commands import Plan, fallback, frontier, noise, occupancy, reach, run_plan

__all__ = ["ExperimentError", "Interrupted", "Plan", "RunResult", "Settings", "fallback", "frontier", "noise", "occupancy",
           "reach", "run_arms", "run_plan"]
