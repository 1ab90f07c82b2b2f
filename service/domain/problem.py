"""One conversion step: a validated request -> problem data with fixed dtypes.

*Places* are indexed 0..P-1: the depot at 0, the cargo in request order after it
(together the *stops*, 0..n-1), then the AGV starts and ends that are not the depot,
then one place per transport order's drop (``Cargo.deliver_to``), in request order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.distance import cdist

from service.domain import cost as cm
from service.domain.errors import InvalidRequest
from service.domain.contraction import Contracted, PlacePaths, contract, leg_super_arcs, place_paths
from service.domain.graph import WarehouseGraph, build_graph
from service.domain.schemas import Edge, EdgePosition, Node, NodeId, PlanRequest, Point

DEPOT = "depot"


@dataclass(frozen=True)
class Problem:
    """Everything the solver and the report need, as arrays.

    ``cargo_tensor`` is Eq. 6 per stop: x, y, z, size, weight, special (depot row: its
    position, size 0, weight 0, special 1). The (P, P) matrices are per leg i -> j over
    places; an AGV terminal counts as the depot does in Eq. 7.
    """

    stop_ids: list[NodeId]  # "depot", then cargo ids
    cargo_tensor: np.ndarray  # (n, 6) float64
    distance: np.ndarray  # (P, P)
    congestion: np.ndarray  # (P, P)
    cost: np.ndarray  # (P, P) Eq. 9 leg cost: handling + congestion
    graph: WarehouseGraph | None = None
    stop_nodes: np.ndarray | None = None  # (P,) graph node per place
    contracted: Contracted | None = None  # the graph the searches ran on
    paths: PlacePaths | None = None  # one row per place
    agv_start: np.ndarray | None = None  # (K,) place of each AGV's start (fleet requests)
    agv_end: np.ndarray | None = None  # (K,) place of each AGV's end
    drop_place: np.ndarray | None = None  # (n,) each transport order's drop place, -1 for other stops
    attributes: np.ndarray | None = None  # (P, 3) size, weight, special of each place (Eq. 7)
    owner: np.ndarray | None = None  # (P,) the stop (1..n-1) each cargo place, a drop too, belongs to; else -1
    virtual_edges: dict[int, int] | None = None  # graph edge of an AGV's position -> the request edge it is on

    def cargo_at(self, place: int) -> int:
        """The stop (1..n-1) a cargo place belongs to, its drop included; -1 for a terminal
        or the depot."""
        if self.owner is not None:
            return int(self.owner[place])
        return place if 0 < place < self.n else -1

    def is_drop(self, place: int) -> bool:
        return place >= self.n and self.cargo_at(place) > 0

    @property
    def n(self) -> int:
        """Stops: the depot and the cargo."""
        return len(self.stop_ids)

    @property
    def handling(self) -> np.ndarray:
        """(P, P) 1/H of Eq. 7, as cost - congestion (not kept: at 2,000 stops each such
        matrix is 32 MB)."""
        return self.cost - self.congestion

    @property
    def n_places(self) -> int:
        return self.distance.shape[0]

    def leg_arcs(self, i: int, j: int) -> np.ndarray | None:
        """Original arcs along the leg between places i -> j (its shortest path), or None
        without a graph."""
        if self.paths is None or self.contracted is None:
            return None
        return self.contracted.expand(leg_super_arcs(self.contracted, self.paths, i, j))

    def leg_nodes(self, i: int, j: int) -> list[int] | None:
        """Graph nodes along the leg between places i -> j, both ends included."""
        arcs = self.leg_arcs(i, j)
        if arcs is None:
            return None
        return nodes_of(self.graph, arcs, int(self.stop_nodes[i]))

    def stops(self) -> Problem:
        """The problem over the stops only (the depot and the cargo), as the network reads it."""
        if self.n_places == self.n:
            return self
        n = self.n
        return replace(
            self, distance=self.distance[:n, :n], congestion=self.congestion[:n, :n], cost=self.cost[:n, :n],
            stop_nodes=self.stop_nodes[:n] if self.stop_nodes is not None else None,
            contracted=None, paths=None, agv_start=None, agv_end=None, drop_place=None,
            attributes=self.attributes[:n] if self.attributes is not None else None,
            owner=self.owner[:n] if self.owner is not None else None,
        )


def _metric(request: PlanRequest) -> str:
    if request.metric is not None:
        return request.metric
    if request.warehouse is not None:
        return "graph"
    return "matrix" if request.matrix is not None else "euclidean"


class _Places:
    """Collects places beyond the stops (AGV terminals), one per distinct location."""

    def __init__(self, n: int, depot_key: object):
        self.keys: dict[object, int] = {depot_key: 0}
        self.extra: list[object] = []
        self.n = n

    def add(self, key: object, value: object) -> int:
        if key not in self.keys:
            self.keys[key] = self.n + len(self.extra)
            self.extra.append(value)
        return self.keys[key]


def nodes_of(graph: WarehouseGraph, arcs: np.ndarray, start: int) -> list[int]:
    """The nodes a sequence of arcs visits, from ``start`` (a leg of no arcs: just it)."""
    if len(arcs) == 0:
        return [start]
    return [int(graph.arc_src[arcs[0]]), *graph.weight.indices[arcs].tolist()]


def build_problem(request: PlanRequest, contract_graph: bool = True, single_route: bool | None = None) -> Problem:
    """Build the pair matrices for a request (on the contracted graph unless told not to).
    A single route's request (default: one without AGVs) must reach every cargo from the
    depot and back; a fleet leaves what no AGV reaches unassigned.

    Raises
    ------
    InvalidRequest
        Naming the field: unknown nodes, duplicate cargo ids, unreachable stops, ...
    """
    metric = _metric(request)
    _check_ids(request)
    request, virtual = _positions(request, metric)
    graph = _graph(request, metric)
    if graph is not None:
        _check_path_sums(graph)

    def node_of(nid: NodeId, field: str) -> int:
        assert graph is not None
        if nid not in graph.index:
            raise InvalidRequest("unknown_node", f"unknown node {nid!r}", field)
        return graph.index[nid]

    n = len(request.cargo) + 1
    xyz = np.zeros((n, 3))
    stop_nodes: list[int] = []
    # The depot.
    if metric == "matrix":
        if request.depot is not None:
            raise InvalidRequest(
                "unexpected_field", "with metric 'matrix' row 0 of the matrix is the depot: leave "
                "'depot' out", "depot",
            )
    elif request.depot is None:
        raise InvalidRequest("missing_depot", "the request needs a 'depot'", "depot")
    elif isinstance(request.depot, Point):
        if metric == "graph":
            raise InvalidRequest("depot_not_node", "with metric 'graph' the depot must be a node id", "depot")
        xyz[0] = (request.depot.x, request.depot.y, request.depot.z)
    else:
        if graph is None:
            raise InvalidRequest("missing_warehouse", "a depot node id needs a warehouse", "depot")
        stop_nodes.append(node_of(request.depot, "depot"))
        xyz[0] = graph.xyz[stop_nodes[0]]
    # The cargo.
    for k, c in enumerate(request.cargo):
        field = f"cargo[{k}]"
        if c.node is not None:
            if graph is None:
                raise InvalidRequest("missing_warehouse", "cargo on a node needs a warehouse", f"{field}.node")
            stop_nodes.append(node_of(c.node, f"{field}.node"))
            xyz[k + 1] = graph.xyz[stop_nodes[-1]]
        elif metric == "graph":
            if c.x is None:
                raise InvalidRequest("validation_error", "cargo needs either 'node' or coordinates "
                                     "'x', 'y' (and optional 'z')", field)
            raise InvalidRequest("missing_node", "with metric 'graph' each cargo needs a node", f"{field}.node")
        elif c.x is not None:
            xyz[k + 1] = (c.x, c.y, c.z or 0.0)
        elif metric != "matrix":
            raise InvalidRequest(
                "validation_error", "cargo needs either 'node' or coordinates 'x', 'y' (and optional 'z')", field
            )

    size = np.array([cm.DEPOT_SIZE] + [c.size for c in request.cargo])
    weight = np.array([cm.DEPOT_WEIGHT] + [c.weight for c in request.cargo])
    special = np.array([cm.DEPOT_SPECIAL] + [c.special for c in request.cargo])
    tensor = np.column_stack([xyz, size, weight, special])

    # AGV terminals: the depot's place, or one place per other location.
    depot_key = stop_nodes[0] if stop_nodes else tuple(xyz[0])
    places = _Places(n, depot_key)
    agv_start = agv_end = None
    if request.agvs is not None:
        agv_start = np.empty(len(request.agvs), np.int64)
        agv_end = np.empty(len(request.agvs), np.int64)
        for k, agv in enumerate(request.agvs):
            start = _terminal(agv.start, places, metric, graph, node_of, f"agvs[{k}].start")
            end = start if agv.end is None else _terminal(agv.end, places, metric, graph, node_of, f"agvs[{k}].end")
            agv_start[k], agv_end[k] = start, end

    drop_place = _drops(request, places, metric, graph, node_of)

    paths = contracted = None
    place_nodes = None
    if metric == "graph":
        assert graph is not None
        place_nodes = np.asarray(stop_nodes + places.extra, dtype=np.int64)
        contracted = contract(graph, place_nodes, enabled=contract_graph)
        paths = place_paths(contracted, place_nodes)
        distance, congestion = paths.distance, paths.congestion
        if (request.agvs is None) if single_route is None else single_route:
            _check_reachable(distance, request, drop_place)
    elif metric == "matrix":
        distance, congestion = _given_matrix(request, n)
    else:
        pts = np.vstack([xyz] + [np.asarray(p, float)[None] for p in places.extra])
        distance = cdist(pts, pts, "cityblock" if metric == "manhattan" else "euclidean")  # Eq. 8 / euclidean
        congestion = np.zeros_like(distance)

    extra = len(places.extra)
    c = request.cost_model
    # A terminal counts as the depot in Eq. 7; a transport order's drop as its cargo.
    attributes = np.empty((n + extra, 3))
    attributes[:n] = tensor[:, 3:6]
    attributes[n:] = (cm.DEPOT_SIZE, cm.DEPOT_WEIGHT, cm.DEPOT_SPECIAL)
    orders = np.flatnonzero(drop_place >= 0)
    attributes[drop_place[orders]] = tensor[orders, 3:6]
    hand = cm.handling(distance, attributes[:, 0], attributes[:, 1], attributes[:, 2], c.alpha, c.beta, c.gamma)
    cost = cm.leg_cost(hand, congestion, out=hand)  # in the handling's own buffer
    _check_finite(distance, cost, request, metric, graph)
    for k in orders:
        if not np.isfinite(distance[k, drop_place[k]]):
            raise InvalidRequest("unreachable", f"cargo {request.cargo[k - 1].id!r}: its deliver_to cannot be "
                                 "reached from where it is picked", f"cargo[{k - 1}].deliver_to")
    return Problem(
        stop_ids=[DEPOT] + [cg.id for cg in request.cargo],
        cargo_tensor=tensor,
        distance=distance,
        congestion=congestion,
        cost=cost,
        graph=graph,
        stop_nodes=place_nodes,
        contracted=contracted,
        paths=paths,
        agv_start=agv_start,
        agv_end=agv_end,
        drop_place=drop_place,
        attributes=attributes,
        owner=_owners(n, n + extra, drop_place),
        virtual_edges=virtual or None,
    )


def position_node(agv_id: NodeId) -> str:
    """The node an AGV on an edge starts from (its first leg's first node)."""
    return f"{agv_id}@position"


def _positions(request: PlanRequest, metric: str) -> tuple[PlanRequest, dict[int, int]]:
    """The request with each AGV's ``position`` as its start: a node id as is; a point on an
    edge as a node of its own there, joined to the edge's target by the rest of the edge
    (one way, so the route first finishes it; its length, free-flow time and congestion
    pro rata, its traffic and capacity the edge's). Also: graph edge -> request edge."""
    if not any(a.position is not None for a in request.agvs or []):
        return request, {}
    agvs, nodes, edges, virtual = [], None, None, {}
    for k, agv in enumerate(request.agvs):
        field = f"agvs[{k}].position"
        if not isinstance(agv.position, EdgePosition):  # none, or a node id: its start
            agvs.append(agv if agv.position is None else agv.model_copy(update={"start": agv.position,
                                                                                  "position": None}))
            continue
        if metric != "graph" or request.warehouse is None:
            raise InvalidRequest("position_needs_graph", "a position on an edge needs a warehouse graph", field)
        if nodes is None:
            nodes, edges = list(request.warehouse.nodes), list(request.warehouse.edges)
            base = build_graph(request.warehouse, request.cost_model)
        u, v = agv.position.edge
        hit = [i for i, e in enumerate(request.warehouse.edges)
               if (e.source, e.target) == (u, v) or (not e.directed and (e.target, e.source) == (u, v))]
        if not hit:
            one_way = any((e.target, e.source) == (u, v) for e in request.warehouse.edges)
            raise InvalidRequest("unknown_edge", f"no edge {u!r} -> {v!r}" + (" (that edge is one-way the other way)"
                                 if one_way else ""), f"{field}.edge")
        i = hit[0]
        length, off = float(base.edge_length[i]), agv.position.offset
        if off > length + 1e-9:
            raise InvalidRequest("out_of_range", f"offset {off:g} is beyond the edge's length {length:g}",
                                 f"{field}.offset")
        share = (length - off) / length if length > 0 else 0.0
        a, b = base.xyz[base.index[u]], base.xyz[base.index[v]]
        at = a + (b - a) * (off / length if length > 0 else 1.0)
        name = position_node(agv.id)
        if name in base.index:
            raise InvalidRequest("duplicate_node", f"node id {name!r} is the name of AGV {agv.id!r}'s position",
                                 field)
        e = request.warehouse.edges[i]
        nodes.append(Node(id=name, x=float(at[0]), y=float(at[1]), z=float(at[2])))
        virtual[len(edges)] = i
        edges.append(Edge(source=name, target=v, length=length - off, capacity=e.capacity, traffic=e.traffic,
                          free_flow_time=float(base.edge_time[i]) * share, directed=True))
        # Its route ends where it says, else at the end of the edge it is on.
        agvs.append(agv.model_copy(update={"start": name, "position": None, "end": agv.end or v}))
    update: dict = {"agvs": agvs}
    if nodes is not None:
        update["warehouse"] = request.warehouse.model_copy(update={"nodes": nodes, "edges": edges})
    return request.model_copy(update=update), virtual


def _owners(n: int, places: int, drop_place: np.ndarray) -> np.ndarray:
    owner = np.full(places, -1, np.int64)
    owner[1:n] = np.arange(1, n)
    orders = np.flatnonzero(drop_place >= 0)
    owner[drop_place[orders]] = orders
    return owner


def _drops(request: PlanRequest, places: _Places, metric: str, graph, node_of) -> np.ndarray:
    """(n,) the place of each transport order's drop (one place each, after the terminals),
    -1 for the other stops."""
    out = np.full(len(request.cargo) + 1, -1, np.int64)
    for k, c in enumerate(request.cargo):
        where, field = c.deliver_to, f"cargo[{k}].deliver_to"
        if where is None:
            continue
        if metric == "matrix":
            raise InvalidRequest("unsupported", "transport orders need positions (a warehouse or coordinates): "
                                 "a matrix has no row for their drops", field)
        if isinstance(where, Point):
            if metric == "graph":
                raise InvalidRequest("deliver_to_not_node", "with metric 'graph' deliver_to must be a node id", field)
            out[k + 1] = places.add(("drop", k), (where.x, where.y, where.z))
        elif graph is None:
            raise InvalidRequest("missing_warehouse", "a node id needs a warehouse", field)
        else:
            out[k + 1] = places.add(("drop", k), node_of(where, field))
    return out


def _check_ids(request: PlanRequest) -> None:
    # Legs name the depot, and in fleet plans an AGV's own start and end, by these words.
    reserved = {DEPOT, "start", "end"} if request.agvs is not None else {DEPOT}
    seen: set[NodeId] = set(reserved)
    for k, c in enumerate(request.cargo):
        if c.id in seen:
            what = "is reserved: legs name their ends by it" if c.id in reserved else "appears more than once"
            raise InvalidRequest("duplicate_cargo", f"cargo id {c.id!r} {what}", f"cargo[{k}].id")
        seen.add(c.id)
    agv_ids: set[NodeId] = set()
    for k, agv in enumerate(request.agvs or []):
        if agv.id in agv_ids:
            raise InvalidRequest("duplicate_agv", f"AGV id {agv.id!r} appears more than once", f"agvs[{k}].id")
        agv_ids.add(agv.id)


def _graph(request: PlanRequest, metric: str) -> WarehouseGraph | None:
    if metric == "matrix":
        if request.matrix is None:
            raise InvalidRequest("missing_matrix", "metric 'matrix' needs a 'matrix'", "matrix")
        if request.warehouse is not None:
            raise InvalidRequest("unexpected_field", "metric 'matrix' plans without a warehouse", "warehouse")
    elif request.matrix is not None:
        raise InvalidRequest("unexpected_field", f"a 'matrix' is only read with metric 'matrix', not {metric!r}",
                             "matrix")
    if request.warehouse is not None:
        return build_graph(request.warehouse, request.cost_model)
    if metric == "graph":
        raise InvalidRequest("missing_warehouse", "metric 'graph' needs a warehouse", "warehouse")
    return None


def _terminal(where, places: _Places, metric: str, graph, node_of, field: str) -> int:
    """The place of an AGV's start or end (None: the depot)."""
    if where is None:
        return 0
    if metric == "matrix":
        raise InvalidRequest(
            "unexpected_field", "with metric 'matrix' AGVs start and end at the depot (row 0)", field
        )
    if isinstance(where, Point):
        if metric == "graph":
            raise InvalidRequest("terminal_not_node", "with metric 'graph' this must be a node id", field)
        p = (where.x, where.y, where.z)
        return places.add(p, p)
    if graph is None:
        raise InvalidRequest("missing_warehouse", "a node id needs a warehouse", field)
    node = node_of(where, field)
    return places.add(node, node)


def _given_matrix(request: PlanRequest, n: int) -> tuple[np.ndarray, np.ndarray]:
    m = request.matrix
    assert m is not None
    out = []
    for name, rows in (("distance", m.distance), ("congestion", m.congestion), ("duration", m.duration)):
        if rows is None:
            out.append(np.zeros((n, n)))
            continue
        for i, row in enumerate(rows):
            if len(row) != n:
                raise InvalidRequest(
                    "bad_matrix", f"row {i} has {len(row)} entries; the matrix is over the depot and "
                    f"{n - 1} cargo, so every row needs {n}", f"matrix.{name}[{i}]",
                )
        if len(rows) != n:
            raise InvalidRequest("bad_matrix", f"{len(rows)} rows; the depot and {n - 1} cargo need {n}",
                                 f"matrix.{name}")
        a = np.array(rows, dtype=np.float64)
        np.fill_diagonal(a, 0.0)
        with np.errstate(over="ignore", invalid="ignore"):
            fits = float(np.max(a, initial=0.0)) * 2 * n <= _MAX_PLAN_FIGURE
        if name == "duration" and not fits:  # a route's sum would pass 1e15 (the others: _check_finite)
            row = int(np.argmax(np.max(a, axis=1)))
            raise InvalidRequest("out_of_range", f"matrix.{name} entries so large that a route's sum of them "
                                 "would exceed 1e15", f"matrix.{name}[{row}]")
        out.append(a)
    return out[0], out[1]


# The largest sum of leg figures a plan may reach (see _check_finite).
_MAX_PLAN_FIGURE = 1e15


def _check_path_sums(graph: WarehouseGraph) -> None:
    """A path's length and congestion must stay finite in float64. A shortest path uses
    each arc at most once, so the sums over all arcs bound them; edges of 1e308 each pass
    the check of a number and overflow in a path (which would read as unreachable)."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = float(np.sum(graph.arc_length) + np.sum(graph.arc_congestion))
    if not total * 4 <= _MAX_PLAN_FIGURE:
        raise InvalidRequest("out_of_range", "edge lengths, times or traffic so large that a path's length "
                             "or congestion would overflow float64", "warehouse.edges")


def _check_finite(distance: np.ndarray, cost: np.ndarray, request: PlanRequest, metric: str,
                  graph: WarehouseGraph | None) -> None:
    """Every sum the search and the report make must stay finite and well within float64.

    Coordinates, matrix entries, sizes or weights near 1e308 each pass the finite check of
    a number and overflow in their sums (a leg's distance, a route's cost), and a search on
    infinite costs never ends; nor, as seen, does one on costs near 1e306. A plan adds up
    at most 2 P legs (P places), so the largest leg figure times 2 P must stay within
    ``_MAX_PLAN_FIGURE``, far beyond any warehouse's. In a graph an infinite distance means
    unreachable (checked apart), and a leg's cost is bounded by the sums over all arcs
    (:func:`_check_path_sums`) and the largest handling term."""
    legs = 2 * distance.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        if graph is None:
            largest = max(float(np.max(distance, initial=0.0)), float(np.max(cost, initial=0.0)))
        else:
            c, t = request.cost_model, np.array([(cg.size, cg.weight, cg.special) for cg in request.cargo])
            arcs = float(np.sum(graph.arc_length) + np.sum(graph.arc_congestion))
            extra = float(np.max(c.alpha * t[:, 0] + c.beta * t[:, 1], initial=0.0))
            largest = (arcs + extra) / (c.gamma * min(1.0, float(np.min(t[:, 2], initial=1.0)))) + arcs
        fits = largest * legs <= _MAX_PLAN_FIGURE
    if fits:
        return
    if graph is not None:
        weights = np.array([c.alpha * cg.size + c.beta * cg.weight for cg in request.cargo])
        raise InvalidRequest("out_of_range", "sizes or weights so large that a plan's cost would exceed 1e15",
                             f"cargo[{int(np.argmax(weights))}]")
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~((distance * legs <= _MAX_PLAN_FIGURE) & (cost * legs <= _MAX_PLAN_FIGURE))
    row = int(np.argmax(bad.sum(axis=1) + bad.sum(axis=0)))  # the stop far from all the others
    n = len(request.cargo) + 1
    orders = [k for k, cg in enumerate(request.cargo) if cg.deliver_to is not None]
    first_drop = distance.shape[0] - len(orders)  # the drops' places come last
    field = ("depot" if row == 0 else f"cargo[{row - 1}]" if row < n else
             f"cargo[{orders[row - first_drop]}].deliver_to" if row >= first_drop else "agvs")
    what = "matrix entries" if metric == "matrix" else "coordinates"
    raise InvalidRequest("out_of_range", f"{what} so large that the plan's sums of distances or costs "
                         "would exceed 1e15", field)


def _check_reachable(distance: np.ndarray, request: PlanRequest, drop_place: np.ndarray) -> None:
    # Out from the depot and back to it suffices: every other leg can go via the depot.
    n = len(request.cargo) + 1
    places = [(k + 1, k, "node") for k in range(n - 1)] + [
        (int(drop_place[k + 1]), k, "deliver_to") for k in range(n - 1) if drop_place[k + 1] >= 0]
    for how, reach in (("cannot be reached from", distance[0]), ("cannot return to", distance[:, 0])):
        for place, k, key in places:
            if not np.isfinite(reach[place]):
                what = ("the deliver_to of " if key == "deliver_to" else "") + f"cargo {request.cargo[k].id!r}"
                raise InvalidRequest("unreachable", f"{what} {how} the depot through the warehouse graph",
                                     f"cargo[{k}].{key}")
