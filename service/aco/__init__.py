"""Batched ACO (Eq. 2-5) with compiled local search. Pure numerics: numpy and numba only."""

from service.aco.colony import ColonyParams, Result, solve, solve_ils
from service.aco.stop import MaxIterations, MaxRuntime, MultipleCriteria, NoImprovement, StoppingCriterion

__all__ = [
    "ColonyParams",
    "MaxIterations",
    "MaxRuntime",
    "MultipleCriteria",
    "NoImprovement",
    "Result",
    "StoppingCriterion",
    "solve",
    "solve_ils",
]
