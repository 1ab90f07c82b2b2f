"""Graph contraction: chains of degree-2 nodes that hold no place become single arcs.

The bays of an aisle between two picks are a chain: a search from every stop need not
walk them one by one. A node is *kept* when a place (stop or AGV terminal) sits on it or
it does not have exactly two neighbours; every maximal path between kept nodes through
the others becomes one super-arc per direction it can be driven (every edge along it
must allow that direction), carrying the sums of its arcs' length, congestion and
routing weight, and the sequence of the original arcs it stands for. Both directions of
a chain share one chain id: a traversal either way counts on the same edges, as flows do.

Nothing is approximated: a shortest path on the contracted graph, expanded, is a
shortest path on the original one, and the reported paths and per-edge figures are the
original arcs'. With ``enabled`` False every node is kept (the original graph, as
super-arcs of one arc each), which is how the tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from service.domain.graph import (
    WarehouseGraph, arc_between, dijkstra_into, dijkstra_places, first_rows, undirected_pairs,
)


@dataclass(frozen=True)
class Contracted:
    """The contracted graph: kept nodes, super-arcs in CSR order, their original arcs."""

    kept: np.ndarray  # (N',) int64 original node of each kept node
    index: np.ndarray  # (N,) int64 kept index of each original node, -1 if contracted away
    indptr: np.ndarray  # (N'+1,) int64 CSR over kept nodes
    indices: np.ndarray  # (A',) int64 head (kept index) of each super-arc
    tail: np.ndarray  # (A',) int64 tail (kept index) of each super-arc
    weight: np.ndarray  # (A',) float64 routing weight: length + congestion
    length: np.ndarray  # (A',) float64
    congestion: np.ndarray  # (A',) float64
    chain: np.ndarray  # (A',) int32 chain id, shared by the two directions of a chain
    arc_ptr: np.ndarray  # (A'+1,) int64 original arcs of super-arc a: arcs[arc_ptr[a]:arc_ptr[a+1]]
    arcs: np.ndarray  # (sum,) int64 original arc indices in travel order
    n_chains: int

    @property
    def n_nodes(self) -> int:
        return len(self.kept)

    def expand(self, super_arcs: np.ndarray | list[int]) -> np.ndarray:
        """Original arc indices of a sequence of super-arcs, in travel order."""
        if len(super_arcs) == 0:
            return np.zeros(0, np.int64)
        return np.concatenate([self.arcs[self.arc_ptr[a]:self.arc_ptr[a + 1]] for a in super_arcs])

    def chain_edges(self, graph: WarehouseGraph) -> tuple[np.ndarray, np.ndarray]:
        """(chain id, request edge) for every original arc of one direction of each chain."""
        first = np.full(self.n_chains, -1, np.int64)
        order = np.arange(len(self.chain))[::-1]
        first[self.chain[order]] = order  # one super-arc per chain (the lowest index)
        rows = np.flatnonzero(first >= 0)
        starts, ends = self.arc_ptr[first[rows]], self.arc_ptr[first[rows] + 1]
        counts = ends - starts
        # Each chain's run of original arcs, gathered in one pass.
        at = np.repeat(starts - (np.cumsum(counts) - counts), counts) + np.arange(counts.sum())
        return np.repeat(rows, counts), graph.arc_edge[self.arcs[at]]

    def per_chain(self, graph: WarehouseGraph, per_edge: np.ndarray) -> np.ndarray:
        """(chains,) the sum of a per-request-edge figure over each chain's edges."""
        rows, edges = self.chain_edges(graph)
        return np.bincount(rows, weights=per_edge[edges], minlength=self.n_chains)


def contract(graph: WarehouseGraph, places: np.ndarray, enabled: bool = True) -> Contracted:
    """Contract ``graph`` keeping the nodes of ``places`` (original node indices)."""
    n = graph.n_nodes
    indptr = graph.weight.indptr.astype(np.int64)
    indices = graph.weight.indices.astype(np.int64)
    src = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
    # Undirected neighbour lists (distinct neighbours, no self loops).
    pairs = undirected_pairs(src, indices, n)
    u = np.concatenate([pairs[:, 0], pairs[:, 1]])
    v = np.concatenate([pairs[:, 1], pairs[:, 0]])
    order = np.lexsort((v, u))
    u, v = u[order], v[order]
    nbr_ptr = np.zeros(n + 1, np.int64)
    np.add.at(nbr_ptr, u + 1, 1)
    nbr_ptr = np.cumsum(nbr_ptr)
    keep = np.ones(n, np.bool_) if not enabled else (np.diff(nbr_ptr) != 2)
    keep[np.asarray(places, dtype=np.int64)] = True
    kept = np.flatnonzero(keep).astype(np.int64)
    index = np.full(n, -1, np.int64)
    index[kept] = np.arange(len(kept))
    tails, heads, chain, arc_ptr, arcs, n_chains = _chains(
        indptr, indices, nbr_ptr, v, keep, index, kept)
    # Super-arcs in CSR order of their tails; their figures are sums over original arcs.
    order = np.lexsort((heads, tails))
    tails, heads, chain = tails[order], heads[order], chain[order]
    lengths = np.diff(arc_ptr)[order]
    starts = arc_ptr[:-1][order]
    new_ptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    new_arcs = np.concatenate([arcs[s:s + k] for s, k in zip(starts, lengths)]) if len(order) else arcs[:0]
    owner = np.repeat(np.arange(len(order)), lengths)
    w = graph.weight.data.astype(np.float64)
    sums = lambda per_arc: np.bincount(owner, weights=per_arc[new_arcs], minlength=len(order))  # noqa: E731
    csr_ptr = np.zeros(len(kept) + 1, np.int64)
    np.add.at(csr_ptr, tails + 1, 1)
    return Contracted(
        kept=kept, index=index, indptr=np.cumsum(csr_ptr), indices=heads, tail=tails,
        weight=sums(w), length=sums(graph.arc_length), congestion=sums(graph.arc_congestion),
        chain=chain.astype(np.int32), arc_ptr=new_ptr, arcs=new_arcs, n_chains=int(n_chains),
    )


@nb.njit(cache=True, nogil=True)
def _chains(indptr, indices, nbr_ptr, nbr, keep, index, kept):  # pragma: no cover - compiled
    """Walk every chain from a kept node to the next; emit a super-arc per drivable direction."""
    n_arcs = indices.shape[0]
    tails = np.empty(2 * n_arcs + 2, np.int64)
    heads = np.empty(2 * n_arcs + 2, np.int64)
    chain = np.empty(2 * n_arcs + 2, np.int64)
    arc_ptr = np.zeros(2 * n_arcs + 3, np.int64)
    arcs = np.empty(2 * n_arcs + 2, np.int64)
    seq = np.empty(indptr.shape[0], np.int64)
    n_super = 0
    n_out = 0
    n_chain = 0
    for k in range(kept.shape[0]):
        a = kept[k]
        for q in range(nbr_ptr[a], nbr_ptr[a + 1]):
            seq[0] = a
            length = 1
            prev = a
            cur = nbr[q]
            while not keep[cur]:  # degree 2: go on to the neighbour we did not come from
                seq[length] = cur
                length += 1
                nxt = nbr[nbr_ptr[cur]]
                if nxt == prev:
                    nxt = nbr[nbr_ptr[cur] + 1]
                prev = cur
                cur = nxt
            seq[length] = cur
            length += 1
            b = cur
            # Each chain is met from both ends: take it from its lower end. A loop back to
            # a (b == a) is never on a shortest path, and holds no place: drop it.
            if b <= a:
                continue
            for direction in range(2):
                ok = True
                start = n_out
                for i in range(length - 1):
                    x = seq[i] if direction == 0 else seq[length - 1 - i]
                    y = seq[i + 1] if direction == 0 else seq[length - 2 - i]
                    arc = arc_between(indptr, indices, x, y)
                    if arc < 0:
                        ok = False
                        break
                    arcs[n_out] = arc
                    n_out += 1
                if not ok:
                    n_out = start
                    continue
                tails[n_super] = index[seq[0]] if direction == 0 else index[b]
                heads[n_super] = index[b] if direction == 0 else index[seq[0]]
                chain[n_super] = n_chain
                n_super += 1
                arc_ptr[n_super] = n_out
            n_chain += 1
    return tails[:n_super], heads[:n_super], chain[:n_super], arc_ptr[:n_super + 1], arcs[:n_out], n_chain


@dataclass(frozen=True)
class PlacePaths:
    """Shortest paths (length + congestion) between places, over the contracted graph.

    Row and column k belong to place k. ``pred`` is each source's tree: the super-arc
    into every kept node (-1 at the source and where no path arrives)."""

    distance: np.ndarray  # (P, P) float64 sum of arc lengths along the path
    congestion: np.ndarray  # (P, P) float64 sum of arc congestion along the path
    pred: np.ndarray  # (P, N') int32
    nodes: np.ndarray  # (P,) int64 kept index of each place's node


def place_paths(c: Contracted, place_nodes: np.ndarray) -> PlacePaths:
    """A search from every place, keeping the place-to-place figures and the trees."""
    nodes = c.index[np.asarray(place_nodes, dtype=np.int64)]
    dist, con, pred = dijkstra_places(c.indptr, c.indices, c.weight, c.length, c.congestion, nodes, nodes)
    return PlacePaths(distance=dist, congestion=con, pred=pred, nodes=nodes)


def leg_super_arcs(c: Contracted, paths: PlacePaths, i: int, j: int) -> np.ndarray:
    """Super-arcs of the leg place i -> place j along i's tree, in travel order."""
    out = []
    v = paths.nodes[j]
    target = paths.nodes[i]
    row = paths.pred[i]
    while v != target:
        a = int(row[v])
        if a < 0:  # a plan with a leg no path drives would otherwise loop here, filling memory
            raise ValueError(f"no path from place {i} to place {j}")
        out.append(a)
        v = c.tail[a]
    return np.asarray(out[::-1], dtype=np.int64)


@nb.njit(cache=True, nogil=True)
def tree_sums(pred, tail, value, nodes):  # pragma: no cover
    """(P, P): the per-super-arc ``value`` summed along each place's tree (``pred``, as
    :class:`PlacePaths` keeps it) to every place's node; inf where no path arrives.

    Each node's sum is its tree predecessor's plus its arc's, from the source outward, as
    the search that grew the tree summed its figures: the same numbers as searching again
    on the same weights, in one pass over the tree instead of a search. A node listed twice
    is summed once and its row copied: ``pred`` holds one tree per node, as
    :func:`dijkstra_places` gives it."""
    s, n = pred.shape
    t = nodes.shape[0]
    out = np.empty((s, t))
    acc = np.empty(n)
    known = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    first = first_rows(nodes, n)
    for k in range(s):
        if first[k] < k:
            out[k] = out[first[k]]
            continue
        known[:] = False
        acc[nodes[k]] = 0.0
        known[nodes[k]] = True
        for q in range(t):
            v = nodes[q]
            top = 0
            while not known[v]:
                a = pred[k, v]
                stack[top] = v
                top += 1
                if a < 0:  # no path arrives: neither here nor below it
                    acc[v] = np.inf
                    known[v] = True
                    top -= 1
                    break
                v = tail[a]
            while top > 0:
                top -= 1
                u = stack[top]
                acc[u] = acc[tail[pred[k, u]]] + value[pred[k, u]]
                known[u] = True
            out[k, q] = acc[nodes[q]]
    return out


@nb.njit(cache=True, nogil=True)
def best_response_legs(indptr, indices, tail, length, congestion, priced, divisor, sources, targets,
                       leg_ptr, leg_arcs, route_length, max_length, eps,
                       timed, super_time, leg_times, places, ready, due, service, t_start, t_end,
                       pace):  # pragma: no cover
    """One best-response sweep over one route's legs on the contracted graph.

    Leg k (super-arcs ``leg_arcs[leg_ptr[k]:leg_ptr[k + 1]]``, from kept node
    ``sources[k]`` to ``targets[k]``) takes a cheapest path under the weight per super-arc
    ``length / divisor[k] + congestion + priced`` (its own handling and congestion, and
    what it adds to the other routes), where that path is cheaper than its current one
    by more than ``eps``, keeps the route within ``max_length`` (its length now
    ``route_length``) and, where ``timed``, keeps every stop of ``places`` inside its
    window and the route inside its shift (``leg_times`` the legs' travel times,
    updated, each super-arc taking ``super_time``). The other routes' flows do not change
    within the sweep, so the legs are independent but for the length and the clock.

    Returns the route's legs as (pointer, super-arcs), whether any leg changed, and the
    route's new length."""
    n = indptr.shape[0] - 1
    n_arcs = indices.shape[0]
    n_legs = sources.shape[0]
    w = np.empty(n_arcs)
    dist = np.empty(n)
    pred = np.empty(n, np.int64)
    heap_d = np.empty(n_arcs + 1)
    heap_v = np.empty(n_arcs + 1, np.int64)
    path = np.empty(n, np.int64)
    none = np.zeros(0)
    out = np.empty(max(16, 2 * leg_arcs.shape[0]), np.int64)
    out_ptr = np.zeros(n_legs + 1, np.int64)
    changed = False
    for k in range(n_legs):
        lo, hi = leg_ptr[k], leg_ptr[k + 1]
        s, t = sources[k], targets[k]
        taken = False
        k_len = 0
        if s != t:
            for a in range(n_arcs):
                w[a] = length[a] / divisor[k] + congestion[a] + priced[a]
            limit = 0.0
            old_len = 0.0
            for q in range(lo, hi):
                limit += w[leg_arcs[q]]
                old_len += length[leg_arcs[q]]
            limit -= eps
            dist[:] = np.inf
            pred[:] = -1
            dijkstra_into(indptr, indices, w, s, t, limit, dist, pred, heap_d, heap_v, none, none, none, none)
            if dist[t] < limit:
                v = t
                while v != s:
                    path[k_len] = pred[v]
                    k_len += 1
                    v = tail[pred[v]]
                new_len = 0.0
                new_time = 0.0
                for q in range(k_len):
                    new_len += length[path[q]]
                    new_time += super_time[path[q]]
                taken = route_length + (new_len - old_len) <= max_length + eps
                if taken and timed:  # the route's clock with the new leg, put back where it is late
                    old_time, leg_times[k] = leg_times[k], new_time
                    taken = route_on_time(places, leg_times, ready, due, service, t_start, t_end, pace, eps)
                    if not taken:
                        leg_times[k] = old_time
                if taken:
                    leg_times[k] = new_time
                    route_length += new_len - old_len
                    changed = True
        size = k_len if taken else hi - lo
        if out_ptr[k] + size > out.shape[0]:
            grown = np.empty(2 * (out.shape[0] + size), np.int64)
            grown[:out_ptr[k]] = out[:out_ptr[k]]
            out = grown
        at = out_ptr[k]
        if taken:
            for q in range(k_len):  # the path was read back from the target
                out[at + q] = path[k_len - 1 - q]
        else:
            out[at:at + size] = leg_arcs[lo:hi]
        out_ptr[k + 1] = at + size
    return out_ptr, out[:out_ptr[n_legs]].copy(), changed, route_length


@nb.njit(cache=True, nogil=True)
def route_on_time(places, leg_times, ready, due, service, t_start, t_end, pace, eps):  # pragma: no cover
    """Is a route through ``places``, its legs taking ``leg_times``, inside every stop's
    window (waiting allowed) and back by ``t_end``?"""
    t = t_start
    for q in range(1, places.shape[0] - 1):
        p = places[q]
        t = max(ready[p], t + pace * leg_times[q - 1])
        if t > due[p] + eps:
            return False
        t += service[p]
    return t + pace * leg_times[leg_times.shape[0] - 1] <= t_end + eps
