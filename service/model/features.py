"""Instance features for the network: stops as nodes, candidate legs as edges.

Everything is normalised per instance (positions by the instance's extent, costs by
the mean candidate-leg cost, size and weight by their means), so a model trained on
small warehouses reads large ones. Features depend on the stops as a set: permuting
the cargo permutes the rows and edges, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba as nb
import numpy as np

from service.aco.colony import candidate_lists
from service.domain.problem import Problem

FEATURE_VERSION = 1
# A fleet model reads the route features and, per stop, what a fleet plan needs beyond them
# (the kind "fleet" of a manifest's feature spec, versioned on its own).
FLEET_FEATURE_VERSION = 1
NODE_FEATURES = ("x", "y", "z", "size", "weight", "log_special", "is_depot")
EDGE_FEATURES = ("distance", "congestion", "handling", "cost", "rel_expert_h")
DYNAMIC_FEATURES = ("leg_congestion_share_mean", "leg_congestion_share_max", "leg_congestion_mean")
FLEET_NODE_FEATURES = NODE_FEATURES + (
    "weight_share", "size_share", "item_share", "lift_distance", "local_traffic", "start_cost", "fleet_load")
KINDS = {"route": FEATURE_VERSION, "fleet": FLEET_FEATURE_VERSION}


@dataclass(frozen=True)
class Features:
    """Inputs of the network for one instance (float32 / int64 for torch)."""

    nodes: np.ndarray  # (n, len(NODE_FEATURES))
    edge_index: np.ndarray  # (2, n*k) int64: rows are source i, target j of leg i -> j
    edges: np.ndarray  # (n*k, len(EDGE_FEATURES))
    dynamic: np.ndarray  # (n, len(DYNAMIC_FEATURES))


def spec(k: int, kind: str = "route") -> dict:
    """The feature spec recorded in a model's manifest (``kind`` route or fleet)."""
    fleet = kind == "fleet"
    return {
        "kind": kind,
        "version": KINDS[kind],
        "k": k,
        "node": list(FLEET_NODE_FEATURES if fleet else NODE_FEATURES),
        "edge": list(EDGE_FEATURES),
        "dynamic": list(DYNAMIC_FEATURES),
        "normalisation": "positions by instance extent; costs by mean candidate-leg cost; "
        "size and weight by their means" + ("; demands by the AGVs' mean capacity per dimension; "
                                            "start costs by their mean" if fleet else ""),
    }


def _by_mean(v: np.ndarray) -> np.ndarray:
    m = float(np.mean(v))
    return v / m if m > 0 else np.zeros_like(v)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _leg_features(cost: np.ndarray, distance: np.ndarray, congestion: np.ndarray,
                  cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """EDGE_FEATURES per candidate leg i -> cand[i, m] and DYNAMIC_FEATURES per stop, in
    two passes (the means first). Costs are scaled by the mean candidate-leg cost,
    distances by the mean candidate-leg distance (either 1 where that mean is 0); a leg of
    cost 0 has the row's best relative heuristic (1) and no congestion share."""
    n, k = cand.shape
    cost_sum, dist_sum = 0.0, 0.0
    for i in range(n):
        for m in range(k):
            cost_sum += cost[i, cand[i, m]]
            dist_sum += distance[i, cand[i, m]]
    scale = cost_sum / (n * k) if cost_sum > 0 else 1.0
    dist_scale = dist_sum / (n * k) if dist_sum > 0 else 1.0
    edges = np.empty((n * k, 5), np.float32)
    dynamic = np.empty((n, 3), np.float32)
    for i in range(n):
        row_min = np.inf
        for m in range(k):
            row_min = min(row_min, cost[i, cand[i, m]])
        share_sum, share_max, con_sum = 0.0, -np.inf, 0.0
        for m in range(k):
            j = cand[i, m]
            c, con = cost[i, j], congestion[i, j]
            share = con / c if c > 0 else 0.0
            e = i * k + m
            edges[e, 0] = distance[i, j] / dist_scale
            edges[e, 1] = con / scale
            edges[e, 2] = (c - con) / scale  # handling, on the candidate legs only
            edges[e, 3] = c / scale
            edges[e, 4] = row_min / c if c > 0 else 1.0
            share_sum += share
            share_max = max(share_max, share)
            con_sum += con / scale
        dynamic[i, 0] = share_sum / k
        dynamic[i, 1] = share_max
        dynamic[i, 2] = con_sum / k
    return edges, dynamic


def _positions(t: np.ndarray) -> tuple[np.ndarray, float]:
    """Stop positions from the instance's corner, and the extent they are scaled by."""
    xyz = t[:, :3] - t[:, :3].min(axis=0)
    return xyz, float(xyz.max()) or 1.0


def stop_demand(problem: Problem) -> np.ndarray:
    """(n, 3) each stop's weight, size and item (the depot's 0), as AGV capacities count them."""
    t = problem.cargo_tensor
    return np.column_stack([t[:, 4], t[:, 3], np.r_[0.0, np.ones(problem.n - 1)]])


def build(problem: Problem, k: int) -> Features:
    """Features of a problem with a k-nearest candidate graph by leg cost."""
    n = problem.n
    t = problem.cargo_tensor
    xyz, extent = _positions(t)
    is_depot = np.zeros(n)
    is_depot[0] = 1.0
    nodes = np.column_stack(
        [xyz / extent, _by_mean(t[:, 3]), _by_mean(t[:, 4]), np.log(t[:, 5]), is_depot]
    )

    cand = candidate_lists(problem.cost, k, largest=False)  # (n, k)
    kk = cand.shape[1]
    src = np.repeat(np.arange(n), kk)
    dst = cand.reshape(-1).astype(np.int64)
    edges, dynamic = _leg_features(problem.cost, problem.distance, problem.congestion, cand)
    return Features(
        nodes=nodes.astype(np.float32),
        edge_index=np.stack([src, dst]).astype(np.int64),
        edges=edges,
        dynamic=dynamic,
    )


def fleet_nodes(problem: Problem, capacity: np.ndarray) -> np.ndarray:
    """(n, 7) FLEET_NODE_FEATURES beyond the route ones, per stop of a fleet problem
    (``capacity``: (K, 3) weight, size, items per AGV, inf where unlimited):

    - each cargo's weight, size and item over the AGVs' mean capacity in that dimension
      (0 where no AGV has a limit in it): how much of a route it fills;
    - the horizontal distance to the nearest lift (an arc between levels), by the extent;
    - the background traffic over capacity on the arcs leaving its node (Eq. 10's load);
    - the cheapest leg from any AGV's start to it, by the mean of those;
    - the wave's demand over the fleet's capacity in its tightest dimension (every row).

    Without a warehouse graph the lift and traffic columns are 0."""
    n = problem.n
    t = problem.cargo_tensor
    demand = stop_demand(problem)
    out = np.zeros((n, 7))
    load = 0.0
    for d in range(3):
        cap = capacity[:, d]
        finite = cap[np.isfinite(cap)]
        if finite.size:
            out[:, d] = demand[:, d] / finite.mean()
        if np.isfinite(cap).all():
            load = max(load, demand[:, d].sum() / cap.sum())
    out[:, 6] = load
    g, nodes = problem.graph, problem.stop_nodes
    if g is not None and nodes is not None:
        extent = _positions(t)[1]
        src, dst = g.arc_src, g.weight.indices
        between = g.xyz[src, 2] != g.xyz[dst, 2]
        lifts = np.unique(np.concatenate([src[between], dst[between]]))
        if lifts.size:
            gap = t[:, None, :2] - g.xyz[None, lifts, :2]
            out[:, 3] = np.sqrt((gap ** 2).sum(-1)).min(axis=1) / extent
        ratio = g.edge_traffic[g.arc_edge] / g.edge_capacity[g.arc_edge]
        per_node = np.bincount(src, weights=ratio, minlength=g.n_nodes) / np.maximum(
            np.bincount(src, minlength=g.n_nodes), 1)
        out[:, 4] = per_node[nodes[:n]]
    if problem.agv_start is not None:
        start = problem.cost[problem.agv_start][:, :n].min(axis=0)
        out[:, 5] = _by_mean(np.where(np.isfinite(start), start, 0.0))
    return out


def build_fleet(problem: Problem, capacity: np.ndarray, k: int) -> Features:
    """Features of a fleet problem's stops: the route features, nodes widened by
    :func:`fleet_nodes`."""
    f = build(problem.stops(), k)
    return replace(f, nodes=np.hstack([f.nodes, fleet_nodes(problem, capacity)]).astype(np.float32))


OFF_CANDIDATE = 1e-4  # heuristic scale of legs outside the candidate graph


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _off_candidate(cost: np.ndarray) -> np.ndarray:
    flat_cost = cost.ravel()
    least = np.inf  # the least positive cost: 1 / least is the largest finite 1 / c, rounding being monotone
    for c in flat_cost:
        if c > 0.0:
            least = min(least, c)
    top = 1.0 / least if least < np.inf else 1.0
    out = np.empty(cost.shape)
    flat = out.ravel()
    for i in range(flat.size):
        c = flat_cost[i]
        h = min((1.0 / c) / top, 1.0)
        flat[i] = OFF_CANDIDATE * (h if c > 0.0 else 1.0) + 1e-12
    return out


def off_candidate(cost: np.ndarray) -> np.ndarray:
    """(n, n) heuristic of the legs the network does not score: near zero, but ranked
    by the expert heuristic (Eq. 7, scaled to the largest finite value), so an ant whose
    candidates are all visited still prefers a near stop to a far one (in training and
    in the service alike). Zero-cost legs, whose expert heuristic is infinite, rank top."""
    return _off_candidate(np.ascontiguousarray(cost, dtype=np.float64))


def to_matrix(cost: np.ndarray, edge_index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(n, n) heuristic: the network's values on candidate legs, near zero elsewhere."""
    eta = off_candidate(cost)
    eta[edge_index[0], edge_index[1]] = np.maximum(values, OFF_CANDIDATE)
    return eta
