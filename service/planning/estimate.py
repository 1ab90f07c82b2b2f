"""What a plan will cost before it is paid for: the time its matrices take, its memory.

Read off the request in one pass over its edges (tens of milliseconds for 50,000), before
it queues: the contracted graph keeps the places and the nodes that do not have exactly
two neighbours (an upper bound of what :func:`service.domain.contraction.contract`
keeps), a search from every place costs about (nodes + arcs) x log2(nodes) steps, and the
plan holds place-by-place matrices, the search trees and the report. The constants were
measured on the development machine (bench/RESULTS.md, "Large warehouses").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.domain.graph import undirected_pairs
from service.domain.schemas import EdgePosition, PlanRequest, Point

# Seconds per search step; per edge read into the graph; per place pair of the matrices
# (with a graph, and from coordinates).
_S_PER_STEP = 3.5e-9
_S_PER_EDGE = 5e-6
_S_PER_PAIR = 3e-8
_S_PER_PAIR_METRIC = 1e-8
# Bytes: per place pair (some ten float64 matrices: costs, heuristic, pheromone, ...); per
# place and kept node (the search trees, int32); per leg edge of the report (objects).
_B_PER_PAIR = 10 * 8
_B_PER_TREE_NODE = 4
_B_PER_REPORT_EDGE = 700
# ... per AGV and place: the annealing's solution keeps each route by position (int32 node,
# int32 place, float64 leg cost per slot).
_B_PER_ROUTE_SLOT = 16


@dataclass(frozen=True)
class Estimate:
    places: int
    nodes: int  # kept nodes (upper bound)
    arcs: int
    matrix_seconds: float
    memory_mb: float


def estimate(request: PlanRequest) -> Estimate:
    """Time to build the stop-to-stop costs and memory of the plan, from the request."""
    terminals = set()
    for agv in request.agvs or []:
        for where in (agv.start, agv.end, agv.position):
            if isinstance(where, EdgePosition):
                terminals.add((*where.edge, where.offset))
            elif where is not None:
                terminals.add((where.x, where.y, where.z) if isinstance(where, Point) else where)
    places = 1 + len(request.cargo) + len(terminals) + sum(c.deliver_to is not None for c in request.cargo)
    routes = _B_PER_ROUTE_SLOT * len(request.agvs or []) * places
    wh = request.warehouse
    if wh is None:
        seconds = _S_PER_PAIR_METRIC * places * places
        memory = _B_PER_PAIR * places * places + _B_PER_REPORT_EDGE * places + routes
        return Estimate(places, 0, 0, seconds, memory / 2**20)
    index = {n.id: k for k, n in enumerate(wh.nodes)}
    n = len(wh.nodes)
    m = len(wh.edges)
    ends = np.fromiter((index.get(v, -1) for e in wh.edges for v in (e.source, e.target)), np.int64, 2 * m)
    ends = ends.reshape(-1, 2) if m else np.zeros((0, 2), np.int64)
    ends = ends[(ends >= 0).all(axis=1)]
    pairs = undirected_pairs(ends[:, 0], ends[:, 1], n)
    degree = np.bincount(pairs.ravel(), minlength=n)
    kept = min(n, int((degree != 2).sum()) + places)
    # Each kept node has about as many super-arcs as neighbours; each direction one.
    arcs = int(2 * max(len(pairs) * kept / max(n, 1), kept))
    steps = places * (kept + arcs) * math.log2(max(kept, 2))
    seconds = _S_PER_STEP * steps + _S_PER_EDGE * m + _S_PER_PAIR * places * places
    # Report: a leg crosses about sqrt(n) edges of a grid-like warehouse between stops.
    report_edges = places * max(1.0, math.sqrt(n) / 2)
    memory = (_B_PER_PAIR * places * places + _B_PER_TREE_NODE * places * kept + _B_PER_REPORT_EDGE * report_edges
              + routes)
    return Estimate(places, kept, arcs, seconds, memory / 2**20)
