"""The sampled system S_d (paper, Section VI-B): its states, trajectories and T_d, the greedy
construction of trajectories, and the implementation of a trajectory as a plan."""

from planner.discrete.construction import construct_candidates, iter_candidates
from planner.discrete.system import SampledSystem, build_sampled_system
from planner.discrete.to_plan import trajectory_to_plan
from planner.discrete.trajectory import DiscreteTrajectory, UavAction, UavStep, UgvStep

__all__ = [
    "DiscreteTrajectory",
    "SampledSystem",
    "UavAction",
    "UavStep",
    "UgvStep",
    "build_sampled_system",
    "construct_candidates",
    "iter_candidates",
    "trajectory_to_plan",
]
