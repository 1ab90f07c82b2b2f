"""Instance features for the network: stops as nodes, candidate legs as edges.

Everything is normalised per instance (positions by the instance's extent, costs by
the mean candidate-leg cost, size and weight by their means), so a model trained on
small warehouses reads large ones. Features depend on the stops as a set: permuting
the cargo permutes the rows and edges, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.aco.colony import candidate_lists
from service.domain.cost import expert_heuristic
from service.domain.problem import Problem

FEATURE_VERSION = 1
NODE_FEATURES = ("x", "y", "z", "size", "weight", "log_special", "is_depot")
EDGE_FEATURES = ("distance", "congestion", "handling", "cost", "rel_expert_h")
DYNAMIC_FEATURES = ("leg_congestion_share_mean", "leg_congestion_share_max", "leg_congestion_mean")


@dataclass(frozen=True)
class Features:
    """Inputs of the network for one instance (float32 / int64 for torch)."""

    nodes: np.ndarray  # (n, len(NODE_FEATURES))
    edge_index: np.ndarray  # (2, n*k) int64: rows are source i, target j of leg i -> j
    edges: np.ndarray  # (n*k, len(EDGE_FEATURES))
    dynamic: np.ndarray  # (n, len(DYNAMIC_FEATURES))


def spec(k: int) -> dict:
    """The feature spec recorded in a model's manifest."""
    return {
        "version": FEATURE_VERSION,
        "k": k,
        "node": list(NODE_FEATURES),
        "edge": list(EDGE_FEATURES),
        "dynamic": list(DYNAMIC_FEATURES),
        "normalisation": "positions by instance extent; costs by mean candidate-leg cost; "
        "size and weight by their means",
    }


def _by_mean(v: np.ndarray) -> np.ndarray:
    m = float(np.mean(v))
    return v / m if m > 0 else np.zeros_like(v)


def build(problem: Problem, k: int) -> Features:
    """Features of a problem with a k-nearest candidate graph by leg cost."""
    n = problem.n
    t = problem.cargo_tensor
    xyz = t[:, :3] - t[:, :3].min(axis=0)
    extent = float(xyz.max()) or 1.0
    is_depot = np.zeros(n)
    is_depot[0] = 1.0
    nodes = np.column_stack(
        [xyz / extent, _by_mean(t[:, 3]), _by_mean(t[:, 4]), np.log(t[:, 5]), is_depot]
    )

    cand = candidate_lists(problem.cost, k, largest=False)  # (n, k)
    kk = cand.shape[1]
    src = np.repeat(np.arange(n), kk)
    dst = cand.reshape(-1).astype(np.int64)
    cost = problem.cost[src, dst]
    scale = float(cost.mean()) or 1.0
    row_min = cost.reshape(n, kk).min(axis=1).repeat(kk)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_h = np.where(cost > 0, row_min / cost, 1.0)
        share = np.where(cost > 0, problem.congestion[src, dst] / cost, 0.0)
    edges = np.column_stack(
        [
            problem.distance[src, dst] / (float(problem.distance[src, dst].mean()) or 1.0),
            problem.congestion[src, dst] / scale,
            (cost - problem.congestion[src, dst]) / scale,  # handling, on the candidate legs only
            cost / scale,
            rel_h,
        ]
    )
    share = share.reshape(n, kk)
    con = (problem.congestion[src, dst] / scale).reshape(n, kk)
    dynamic = np.column_stack([share.mean(axis=1), share.max(axis=1), con.mean(axis=1)])
    return Features(
        nodes=nodes.astype(np.float32),
        edge_index=np.stack([src, dst]).astype(np.int64),
        edges=edges.astype(np.float32),
        dynamic=dynamic.astype(np.float32),
    )


OFF_CANDIDATE = 1e-4  # heuristic scale of legs outside the candidate graph


def off_candidate(cost: np.ndarray) -> np.ndarray:
    """(n, n) heuristic of the legs the network does not score: near zero, but ranked
    by the expert heuristic, so an ant whose candidates are all visited still prefers
    a near stop to a far one (in training and in the service alike)."""
    h = expert_heuristic(cost)
    finite = h[np.isfinite(h)]
    top = finite.max() if finite.size else 1.0
    return OFF_CANDIDATE * np.minimum(np.where(np.isfinite(h), h / top, 1.0), 1.0) + 1e-12


def to_matrix(cost: np.ndarray, edge_index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """(n, n) heuristic: the network's values on candidate legs, near zero elsewhere."""
    eta = off_candidate(cost)
    eta[edge_index[0], edge_index[1]] = np.maximum(values, OFF_CANDIDATE)
    return eta
