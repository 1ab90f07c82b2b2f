"""Batched ACO (Eq. 2-5) with compiled local search. Pure numerics: numpy and numba, and HiGHS for
the fleet search's route pool."""

from service.aco.colony import ColonyParams, Result, solve, solve_ils, symmetric_costs
from service.aco.stop import (
    Cancelled,
    Coolings,
    MaxIterations,
    MaxRuntime,
    MultipleCriteria,
    NoImprovement,
    StoppingCriterion,
)

__all__ = [
    "Cancelled",
    "ColonyParams",
    "Coolings",
    "MaxIterations",
    "MaxRuntime",
    "MultipleCriteria",
    "NoImprovement",
    "Result",
    "StoppingCriterion",
    "solve",
    "solve_ils",
    "symmetric_costs",
]
