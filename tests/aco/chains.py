"""One ruin-and-recreate chain run twice from the same plan and seed: on a solution that
keeps only its links, and on one that also keeps its routes as arrays by position (the
annealing's). Tests compare the two runs: the arrays must change nothing."""

from __future__ import annotations

import numpy as np

from service.aco.route_search import ruin_recreate
from service.aco.routes import FleetData, Sol, copy_sol, new_scratch, new_sol, take


def chain_on_links_and_arrays(data: FleetData, start: Sol, steps: int, avg_removed: float,
                              max_string: int) -> list[tuple[Sol, Sol, int]]:
    """(current, best, improvements) of the chain on the links, then on the arrays."""
    custs = np.flatnonzero(data.priority > 0).astype(np.int32)
    sym = data.cost + data.cost.T
    adj = custs[np.argsort(sym[:, custs], axis=1, kind="stable")].astype(np.int32)
    runs = []
    for by_position in (False, True):
        s, best = new_sol(data, by_position=by_position), new_sol(data)
        take(data, start, s)
        copy_sol(start, best)
        improved = ruin_recreate(data, s, best, new_scratch(data), adj, custs, steps, 5.0, 0.5, avg_removed,
                                 max_string, 0.01, 7, 0.5, 0.01)
        runs.append((s, best, improved))
    return runs
