"""One conversion step: a validated request -> problem data with fixed dtypes.

Stops are indexed 0..n-1 with the depot at 0 and cargo in request order after it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.domain import cost as cm
from service.domain.errors import InvalidRequest
from service.domain.graph import StopPaths, WarehouseGraph, build_graph, node_path, shortest_paths
from service.domain.schemas import NodeId, PlanRequest, Point

DEPOT = "depot"


@dataclass(frozen=True)
class Problem:
    """Everything the solver and the report need, as arrays.

    ``cargo_tensor`` is Eq. 6 per stop: x, y, z, size, weight, special (depot row:
    its position, size 0, weight 0, special 1). The (n, n) matrices are per leg i -> j.
    """

    stop_ids: list[NodeId]  # "depot", then cargo ids
    cargo_tensor: np.ndarray  # (n, 6) float64
    distance: np.ndarray  # (n, n)
    congestion: np.ndarray  # (n, n)
    handling: np.ndarray  # (n, n) 1/H of Eq. 7
    cost: np.ndarray  # (n, n) Eq. 9 leg cost
    graph: WarehouseGraph | None = None
    stop_nodes: np.ndarray | None = None  # (n,) graph node per stop
    paths: StopPaths | None = None

    @property
    def n(self) -> int:
        return len(self.stop_ids)

    def leg_nodes(self, i: int, j: int) -> list[int] | None:
        """Graph nodes along leg i -> j, or None without a graph."""
        if self.paths is None or self.stop_nodes is None:
            return None
        return node_path(self.paths, i, int(self.stop_nodes[j]))


def _metric(request: PlanRequest) -> str:
    if request.metric is not None:
        return request.metric
    return "graph" if request.warehouse is not None else "euclidean"


def build_problem(request: PlanRequest) -> Problem:
    """Build the pair matrices for a request.

    Raises
    ------
    InvalidRequest
        Naming the field: unknown nodes, duplicate cargo ids, unreachable stops, ...
    """
    metric = _metric(request)
    seen: dict[NodeId, int] = {DEPOT: -1}
    for k, c in enumerate(request.cargo):
        if c.id in seen:
            what = "is reserved for the depot" if c.id == DEPOT else "appears more than once"
            raise InvalidRequest("duplicate_cargo", f"cargo id {c.id!r} {what}", f"cargo[{k}].id")
        seen[c.id] = k

    graph = None
    if request.warehouse is not None:
        graph = build_graph(request.warehouse, request.cost_model)
    elif metric == "graph":
        raise InvalidRequest("missing_warehouse", "metric 'graph' needs a warehouse", "warehouse")

    def node_of(nid: NodeId, field: str) -> int:
        assert graph is not None
        if nid not in graph.index:
            raise InvalidRequest("unknown_node", f"unknown node {nid!r}", field)
        return graph.index[nid]

    # Positions and graph nodes of the stops.
    stop_nodes: list[int] = []
    xyz = np.empty((len(request.cargo) + 1, 3))
    if isinstance(request.depot, Point):
        if metric == "graph":
            raise InvalidRequest("depot_not_node", "with metric 'graph' the depot must be a node id", "depot")
        xyz[0] = (request.depot.x, request.depot.y, request.depot.z)
    else:
        if graph is None:
            raise InvalidRequest("missing_warehouse", "a depot node id needs a warehouse", "depot")
        stop_nodes.append(node_of(request.depot, "depot"))
        xyz[0] = graph.xyz[stop_nodes[0]]
    for k, c in enumerate(request.cargo):
        if c.node is not None:
            if graph is None:
                raise InvalidRequest("missing_warehouse", "cargo on a node needs a warehouse", f"cargo[{k}].node")
            stop_nodes.append(node_of(c.node, f"cargo[{k}].node"))
            xyz[k + 1] = graph.xyz[stop_nodes[-1]]
        elif metric == "graph":
            raise InvalidRequest("missing_node", "with metric 'graph' each cargo needs a node", f"cargo[{k}].node")
        else:
            xyz[k + 1] = (c.x, c.y, c.z or 0.0)

    size = np.array([cm.DEPOT_SIZE] + [c.size for c in request.cargo])
    weight = np.array([cm.DEPOT_WEIGHT] + [c.weight for c in request.cargo])
    special = np.array([cm.DEPOT_SPECIAL] + [c.special for c in request.cargo])
    tensor = np.column_stack([xyz, size, weight, special])

    paths = None
    if metric == "graph":
        assert graph is not None
        nodes = np.asarray(stop_nodes, dtype=np.int64)
        paths = shortest_paths(graph, nodes)
        distance = paths.distance[:, nodes]
        congestion = paths.congestion[:, nodes]
        _check_reachable(distance, request)
    elif metric == "manhattan":
        distance = cm.manhattan_length(xyz[:, None, :], xyz[None, :, :])
        congestion = np.zeros_like(distance)
    else:
        distance = np.sqrt(((xyz[:, None, :] - xyz[None, :, :]) ** 2).sum(-1))
        congestion = np.zeros_like(distance)

    c = request.cost_model
    hand = cm.handling(distance, size, weight, special, c.alpha, c.beta, c.gamma)
    return Problem(
        stop_ids=[DEPOT] + [cg.id for cg in request.cargo],
        cargo_tensor=tensor,
        distance=distance,
        congestion=congestion,
        handling=hand,
        cost=cm.leg_cost(hand, congestion),
        graph=graph,
        stop_nodes=np.asarray(stop_nodes, dtype=np.int64) if paths is not None else None,
        paths=paths,
    )


def _check_reachable(distance: np.ndarray, request: PlanRequest) -> None:
    # Out from the depot and back to it suffices: every other leg can go via the depot.
    out, back = ~np.isfinite(distance[0, 1:]), ~np.isfinite(distance[1:, 0])
    for bad, how in ((out, "cannot be reached from"), (back, "cannot return to")):
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InvalidRequest(
                "unreachable",
                f"cargo {request.cargo[k].id!r} {how} the depot through the warehouse graph",
                f"cargo[{k}].node",
            )
