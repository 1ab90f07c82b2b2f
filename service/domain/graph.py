"""The warehouse graph: validated arrays, one CSR matrix, shortest paths via csgraph.

Figures live per request edge (``edge_*``, index into ``warehouse.edges``); arcs are the
directed ways to drive them (``arc_*``), so flows and reported edges name request edges.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numba as nb
import numpy as np
import scipy.sparse as sp

from service.domain import cost as cm
from service.domain.errors import InvalidRequest
from service.domain.schemas import CostModel, NodeId, Warehouse


@dataclass(frozen=True)
class WarehouseGraph:
    """A warehouse as directed arcs (undirected edges give two), parallel arcs reduced.

    ``weight`` is the CSR matrix of arc routing weights (length + congestion); its
    ``indices``/``indptr`` index the per-arc arrays ``arc_edge``, ``arc_length``,
    ``arc_congestion`` and ``arc_time`` in the same order.
    """

    ids: list[NodeId]
    index: dict[NodeId, int]
    xyz: np.ndarray  # (N, 3) float64
    weight: sp.csr_matrix  # (N, N)
    arc_edge: np.ndarray  # (A,) int64, index into the request's edges
    arc_length: np.ndarray  # (A,) float64
    arc_time: np.ndarray  # (A,) float64
    arc_congestion: np.ndarray  # (A,) float64
    edge_length: np.ndarray  # (E,) float64 per request edge
    edge_time: np.ndarray  # (E,) free-flow time t_e
    edge_traffic: np.ndarray  # (E,) tc_e
    edge_capacity: np.ndarray  # (E,) cap_e
    delta: float  # Eq. 10's congestion adjustment

    def congestion(self, edges, traffic):
        """Eq. 10 on request edges ``edges`` for the traffic each meets (a flow-aware graph:
        the traffic may include the other routes' traversals)."""
        return cm.edge_congestion(self.edge_time[edges], traffic, self.edge_capacity[edges], self.delta)

    @property
    def n_nodes(self) -> int:
        return len(self.ids)

    @cached_property
    def arc_src(self) -> np.ndarray:
        """(A,) tail node of each arc."""
        return np.repeat(np.arange(self.n_nodes, dtype=np.int64), np.diff(self.weight.indptr))

    def arc(self, u: int, v: int) -> int:
        """Index of the arc u -> v in the per-arc arrays (the cheapest of parallel edges)."""
        a = arc_between(self.weight.indptr, self.weight.indices, u, v)
        if a < 0:
            raise KeyError(f"no arc {self.ids[u]!r} -> {self.ids[v]!r}")
        return int(a)


def build_graph(warehouse: Warehouse, costs: CostModel) -> WarehouseGraph:
    """Validate the warehouse and turn it into arrays.

    Raises
    ------
    InvalidRequest
        On duplicate node ids or edges to unknown nodes.
    """
    index: dict[NodeId, int] = {}
    for k, node in enumerate(warehouse.nodes):
        if node.id in index:
            raise InvalidRequest(
                "duplicate_node", f"node id {node.id!r} appears more than once", f"warehouse.nodes[{k}].id"
            )
        index[node.id] = k
    xyz = np.array([(n.x, n.y, n.z) for n in warehouse.nodes], dtype=np.float64)

    edges = warehouse.edges
    m = len(edges)
    # One pass per figure in comprehensions: per-edge getattr loops were a third of the
    # graph's build on 3,000 edges.
    at = index.get
    src = np.array([at(e.source, -1) for e in edges], np.int64)
    dst = np.array([at(e.target, -1) for e in edges], np.int64)
    if m and (src.min() < 0 or dst.min() < 0):
        k = int(np.flatnonzero((src < 0) | (dst < 0))[0])
        end = "source" if src[k] < 0 else "target"
        raise InvalidRequest(
            "unknown_node", f"edge {k} names unknown node {getattr(edges[k], end)!r}", f"warehouse.edges[{k}].{end}"
        )
    # None (not given) reads as NaN, which validation keeps out of the given figures.
    given = np.array([(e.length, e.free_flow_time, e.traffic, e.capacity) for e in edges],
                     dtype=np.float64).reshape(m, 4)
    fill = lambda col, default: np.where(np.isnan(given[:, col]), default, given[:, col])  # noqa: E731
    length = fill(0, cm.manhattan_length(xyz[src], xyz[dst]) if m else np.empty(0))
    time = fill(1, length / costs.speed)
    traffic = fill(2, 0.0)
    capacity = fill(3, costs.default_capacity)
    with np.errstate(over="ignore"):  # an overflow is refused with the field (problem._check_path_sums)
        congestion = cm.edge_congestion(time, traffic, capacity, costs.delta)
    directed = np.array([e.directed for e in warehouse.edges], dtype=bool)

    # Arcs: every edge forwards, undirected ones backwards too.
    back = np.flatnonzero(~directed)
    a_src = np.concatenate([src, dst[back]])
    a_dst = np.concatenate([dst, src[back]])
    a_edge = np.concatenate([np.arange(m), back])
    a_w = (length + congestion)[a_edge]
    # Parallel arcs: keep the cheapest (csgraph would add duplicates up).
    order = np.lexsort((a_w, a_dst, a_src))
    a_src, a_dst, a_edge = a_src[order], a_dst[order], a_edge[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = (a_src[1:] != a_src[:-1]) | (a_dst[1:] != a_dst[:-1])
    a_src, a_dst, a_edge = a_src[first], a_dst[first], a_edge[first]
    # Sorted by (src, dst), so CSR data lines up with the arc arrays.
    n = len(index)
    indptr = np.zeros(n + 1, np.int64)
    np.add.at(indptr, a_src + 1, 1)
    weight = sp.csr_matrix(
        ((length + congestion)[a_edge], a_dst, np.cumsum(indptr)), shape=(n, n)
    )
    return WarehouseGraph(
        ids=[node.id for node in warehouse.nodes],
        index=index,
        xyz=xyz,
        weight=weight,
        arc_edge=a_edge,
        arc_length=length[a_edge],
        arc_time=time[a_edge],
        arc_congestion=congestion[a_edge],
        edge_length=length,
        edge_time=time,
        edge_traffic=traffic,
        edge_capacity=capacity,
        delta=costs.delta,
    )


def undirected_pairs(u: np.ndarray, v: np.ndarray, n: int) -> np.ndarray:
    """(P, 2) int64: the distinct node pairs {u, v} as (lower, higher) rows, sorted, self
    loops dropped. One int64 key per pair: np.unique(axis=0) sorts rows as records, ten
    times slower, and the keys sort in the same order."""
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    keys = np.unique(lo[lo != hi].astype(np.int64) * n + hi[lo != hi])
    return np.stack([keys // n, keys % n], axis=1)


@nb.njit(cache=True, nogil=True)
def arc_between(indptr, indices, u, v):  # pragma: no cover - compiled
    """The CSR position of the arc u -> v, -1 if there is none."""
    for a in range(indptr[u], indptr[u + 1]):
        if indices[a] == v:
            return a
    return -1


@nb.njit(cache=True, nogil=True)
def dijkstra_into(indptr, indices, w, source, target, limit, dist, pred, heap_d, heap_v,
                  arc_a, arc_b, sum_a, sum_b):  # pragma: no cover
    """Dijkstra from ``source`` into the row arrays ``dist`` (inf) and ``pred`` (-1: the
    arc into each node on its path), with a binary heap; stops once ``target`` (-1:
    none) is settled or costs reach ``limit``.

    Where ``sum_a`` / ``sum_b`` are rows (not empty), they receive the sums of the per-arc
    figures ``arc_a`` / ``arc_b`` along each node's path: set with its predecessor, from
    the predecessor's settled sums, so they are exact for the final tree."""
    size = 1
    heap_d[0] = 0.0
    heap_v[0] = source
    dist[source] = 0.0
    summing = sum_a.shape[0] > 0
    if summing:
        sum_a[source] = 0.0
        sum_b[source] = 0.0
    while size > 0:
        d = heap_d[0]
        u = heap_v[0]
        size -= 1  # pop: move the last entry to the root and sift it down
        heap_d[0] = heap_d[size]
        heap_v[0] = heap_v[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and heap_d[c + 1] < heap_d[c]:
                c += 1
            if heap_d[c] >= heap_d[i]:
                break
            heap_d[i], heap_d[c] = heap_d[c], heap_d[i]
            heap_v[i], heap_v[c] = heap_v[c], heap_v[i]
            i = c
        if d > dist[u]:
            continue  # a stale entry
        if d >= limit or u == target:
            break
        for a in range(indptr[u], indptr[u + 1]):
            v = indices[a]
            nd = d + w[a]
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = a
                if summing:
                    sum_a[v] = sum_a[u] + arc_a[a]
                    sum_b[v] = sum_b[u] + arc_b[a]
                j = size  # push and sift up
                size += 1
                heap_d[j] = nd
                heap_v[j] = v
                while j > 0:
                    p = (j - 1) // 2
                    if heap_d[p] <= heap_d[j]:
                        break
                    heap_d[p], heap_d[j] = heap_d[j], heap_d[p]
                    heap_v[p], heap_v[j] = heap_v[j], heap_v[p]
                    j = p


@nb.njit(cache=True, nogil=True)
def first_rows(nodes, n):  # pragma: no cover - compiled
    """Per row k, the first row whose node is ``nodes[k]`` (k itself where it comes first):
    rows from one node share its search, and later ones copy the first's."""
    seen = np.full(n, -1, np.int64)
    out = np.empty(nodes.shape[0], np.int64)
    for k in range(nodes.shape[0]):
        if seen[nodes[k]] < 0:
            seen[nodes[k]] = k
        out[k] = seen[nodes[k]]
    return out


@nb.njit(cache=True, nogil=True)
def dijkstra_places(indptr, indices, w, arc_length, arc_congestion, sources, targets):  # pragma: no cover
    """From each source: length and congestion along its shortest-path tree to each
    target, (S, T) each, and the tree as the arc into every node, (S, N) int32 (-1 at the
    source and where no path arrives). Scratch is one row: the peak is the outputs.

    A node that is the source of several rows (cargo that share a bay) is searched once and
    its rows copied: 332 places on 276 nodes in a re-plan of the shift bench."""
    n = indptr.shape[0] - 1
    s = sources.shape[0]
    t = targets.shape[0]
    length = np.empty((s, t))
    con = np.empty((s, t))
    pred = np.empty((s, n), np.int32)
    dist = np.empty(n)
    row_len = np.empty(n)
    row_con = np.empty(n)
    row_pred = np.empty(n, np.int64)
    heap_d = np.empty(indices.shape[0] + 1)
    heap_v = np.empty(indices.shape[0] + 1, np.int64)
    first = first_rows(sources, n)
    for k in range(s):
        if first[k] < k:
            length[k] = length[first[k]]
            con[k] = con[first[k]]
            pred[k] = pred[first[k]]
            continue
        dist[:] = np.inf
        row_len[:] = np.inf
        row_con[:] = np.inf
        row_pred[:] = -1
        dijkstra_into(indptr, indices, w, sources[k], -1, np.inf, dist, row_pred, heap_d, heap_v,
                  arc_length, arc_congestion, row_len, row_con)
        for q in range(t):
            length[k, q] = row_len[targets[q]]
            con[k, q] = row_con[targets[q]]
        for v in range(n):
            pred[k, v] = row_pred[v]
    return length, con, pred
