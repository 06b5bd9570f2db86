"""Experiments: reach, occupancy, frontier, fallback, noise. Each builds arms on shared seeds and runs them."""

from .common import ExperimentError, Interrupted, RunResult, Settings, run_arms
from .commands import Plan, fallback, frontier, noise, occupancy, reach, run_plan
from .refine import Refinement, next_refinement, refine_frontier
from .study import Protocol, ProtocolError, StudyPlan, estimate, load_protocol, plan_study, run_study

__all__ = ["ExperimentError", "Interrupted", "Plan", "Protocol", "ProtocolError", "RunResult", "Settings", "StudyPlan",
           "estimate", "fallback", "frontier", "load_protocol", "noise", "occupancy", "plan_study", "reach", "Refinement", "next_refinement", "refine_frontier", "run_arms",
           "run_plan", "run_study"]
