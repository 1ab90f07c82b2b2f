"""Whole trips moved between routes, priced by the exact congestion between routes.

The search prices the congestion routes cause each other linearly, one price per
traversal of a chain for every route (a plain matrix of leg costs). The plan's induced
congestion is sum_e w_e (F_e^2 - sum_r f_re^2): a route does not congest itself, so one
more traversal of e by route r adds 2 w_e (F_e - f_re), the less the more r drives e
already. No move priced by one matrix can see that a plan is cheaper where each lift is
driven by fewer routes, and on warehouse transport orders that is most of what is left
(bench/RESULTS.md). Here a *trip* (what a route drives from a moment it carries nothing
to the next) moves to another route, or two trips of two routes trade places, and two
transport orders of two routes trade places, each priced by the change of the static leg
costs plus the exact change of the induced congestion.

Legs follow :class:`LegPaths`: each place's tree of arcs (the leg i -> j is the path to
j's node in i's tree), each arc in a chain, a chain's traversals one count with weight
``w``. Pure numerics: numpy and numba only.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from service.aco.routes import (
    EPS, FleetData, c, get_routes, inline, kernel, legs_only, new_sol, refresh, set_routes,
)
from service.aco.route_search import exchange, order_legs, route_ok

# The load on board that counts as nothing: sums of picks and drops of real weights
# leave rounding residue.
_EMPTY = 1e-6
# Improving moves of a trip tried, cheapest first, until one keeps both routes feasible:
# on the transport families' tuning seeds (1, 2, 5, 6 of each, 5 s) 4 cost 0.5% less than
# the cheapest alone (5 of 8 plans cheaper), the cheapest often being late.
TRIES = 4
# Orders nearest an order's pick that it may trade places with (exactly priced): all of
# them cost 0.1-0.6 s a phase at 200 orders, more than the trades earned.
NEAR = 20


class LegPaths(NamedTuple):
    """The paths the legs between places drive, and what congests on them."""

    pred: np.ndarray  # (M, N) int32: the arc into each node on place i's tree (-1: none)
    tail: np.ndarray  # (A,) int64 the node each arc leaves
    chain: np.ndarray  # (A,) int32 the chain of each arc
    nodes: np.ndarray  # (M,) int64 each place's node
    w: np.ndarray  # (C,) float64 a chain's weight: induced congestion per pair of traversals by two routes
    fixed: np.ndarray  # (K, C) float64 traversals each route drives before its start (committed stops)


class _Work(NamedTuple):
    flow: np.ndarray  # (K, C) traversals per route and chain
    total: np.ndarray  # (C,)
    d1: np.ndarray  # (C,) a move's change of the first route's traversals
    d2: np.ndarray  # (C,) ... of the second's
    seen: np.ndarray  # (C,) bool
    touched: np.ndarray  # (C,) int64 the chains a move changes
    # The cheapest improving moves of a trip: change, kind (0: relocate after c_x; 1: trade
    # with the trip c_x..c_y), the other route.
    c_delta: np.ndarray  # (T,) float64
    c_kind: np.ndarray  # (T,) int64
    c_x: np.ndarray  # (T,) int64
    c_y: np.ndarray  # (T,) int64
    c_r: np.ndarray  # (T,) int64
    near: np.ndarray  # (M, NEAR) int64 the picks nearest each pick (-1 after the last)


@kernel
def _mark(g, i, j, sign, acc, w, nt):  # pragma: no cover
    """Add ``sign`` to ``acc`` on every chain of the leg place i -> place j, listing the
    chains not touched yet after the ``nt`` in ``w.touched``; returns the new count."""
    v = g.nodes[j]
    target = g.nodes[i]
    while v != target:
        a = g.pred[i, v]
        if a < 0:
            break
        e = g.chain[a]
        if not w.seen[e]:
            w.seen[e] = True
            w.touched[nt] = e
            nt += 1
        acc[e] += sign
        v = g.tail[a]
    return nt


@kernel
def _route_flow(d, s, g, r, out):  # pragma: no cover
    """out := route r's traversals per chain (its fixed prefix included)."""
    m = d.cost.shape[0]
    for e in range(out.shape[0]):
        out[e] = g.fixed[r, e]
    x = m + 2 * r
    while x != m + 2 * r + 1:
        y = s.succ[x]
        if _parked(d, x, y):
            break
        i = d.loc[x]
        v = g.nodes[d.loc[y]]
        while v != g.nodes[i]:
            a = g.pred[i, v]
            if a < 0:
                break
            out[g.chain[a]] += 1.0
            v = g.tail[a]
        x = y


@kernel
def _offer(w, n, delta, kind, x, y, r):  # pragma: no cover
    """Keep a move among the cheapest improving ones (w.c_*, the first n of them, cheapest
    first); returns how many are kept."""
    if delta >= -EPS:
        return n
    cap = w.c_delta.shape[0]
    q = n if n < cap else cap - 1
    if n == cap and delta >= w.c_delta[q]:
        return n
    while q > 0 and w.c_delta[q - 1] > delta:
        w.c_delta[q] = w.c_delta[q - 1]
        w.c_kind[q] = w.c_kind[q - 1]
        w.c_x[q] = w.c_x[q - 1]
        w.c_y[q] = w.c_y[q - 1]
        w.c_r[q] = w.c_r[q - 1]
        q -= 1
    w.c_delta[q] = delta
    w.c_kind[q] = kind
    w.c_x[q] = x
    w.c_y[q] = y
    w.c_r[q] = r
    return n + 1 if n < cap else n


@kernel
def _sum_flows(w):  # pragma: no cover
    """w.total := the plan's traversals per chain."""
    for e in range(w.total.shape[0]):
        t = 0.0
        for r in range(w.flow.shape[0]):
            t += w.flow[r, e]
        w.total[e] = t


@kernel
def _reflow(d, s, g, w, r):  # pragma: no cover
    """Route r's traversals and the plan's after r changed (counts: exact in floats)."""
    for e in range(w.total.shape[0]):
        w.total[e] -= w.flow[r, e]
    _route_flow(d, s, g, r, w.flow[r])
    for e in range(w.total.shape[0]):
        w.total[e] += w.flow[r, e]


@kernel
def _induced(g, w, r1, r2, nt):  # pragma: no cover
    """The exact change of the induced congestion where routes r1 and r2 change their
    traversals by w.d1 and w.d2 on the ``nt`` chains of w.touched; clears them.

    With F the plan's traversals, f1, f2 the routes' and x, y their changes, a chain's
    w (F^2 - sum_r f_r^2) changes by w (2 (F - f1) x + 2 (F - f2) y + 2 x y)."""
    out = 0.0
    for q in range(nt):
        e = w.touched[q]
        x = w.d1[e]
        y = w.d2[e]
        big = w.total[e]
        out += g.w[e] * (2.0 * (big - w.flow[r1, e]) * x + 2.0 * (big - w.flow[r2, e]) * y + 2.0 * x * y)
        w.d1[e] = 0.0
        w.d2[e] = 0.0
        w.seen[e] = False
    return out


@inline
def _parked(d, a, b):  # pragma: no cover
    """Is a -> b an empty route whose vehicle stays where it is (free, so it drives nothing)?"""
    m = d.cost.shape[0]
    return a >= m and b >= m and c(d, a, b) == 0.0


@kernel
def _leg(d, g, w, a, b, sign, acc, nt):  # pragma: no cover
    """Mark the leg node a -> node b with ``sign`` into ``acc``, the first route's change
    (w.d1) or the second's (w.d2). A kernel, not inlined: the change kernels mark up to 28
    legs each, and inlined they compiled for 20-47 s."""
    if _parked(d, a, b):
        return nt
    return _mark(g, d.loc[a], d.loc[b], sign, acc, w, nt)


@inline
def _inner(d, s, g, w, f, l, sign, acc, nt):  # pragma: no cover
    """Mark the legs inside the trip f..l."""
    x = f
    while x != l:
        y = s.succ[x]
        nt = _leg(d, g, w, x, y, sign, acc, nt)
        x = y
    return nt


@inline
def _empty_after(s, x):  # pragma: no cover
    """Does the route carry nothing after node x?"""
    return abs(s.cl[x, 0]) <= _EMPTY and abs(s.cl[x, 1]) <= _EMPTY and abs(s.cl[x, 2]) <= _EMPTY


@kernel
def _boundary(s, x, end):  # pragma: no cover
    """The first node from x on after which its route carries nothing (``end`` where none)."""
    while x != end and not _empty_after(s, x):
        x = s.succ[x]
    return x


@kernel
def _trip_end(d, s, f, end):  # pragma: no cover
    """The last node of the trip that starts at customer f (the first node after which
    nothing is on board), or -1 where the route never empties again or a node of it may
    not leave its vehicle (an order on board at the start, a cargo that rides to the end)."""
    x = f
    while x != end:
        lx = d.loc[x]
        if d.pin[lx] >= 0 or (d.dlv[lx] < 0 and d.pck[lx] < 0):
            return -1
        if _empty_after(s, x):
            return x
        x = s.succ[x]
    return -1


@kernel
def _relocate_change(d, s, g, w, f, l, at, r1, r2):  # pragma: no cover
    """Static plus induced change of the plan where trip f..l of r1 moves after node at of r2."""
    p1 = s.pred[f]
    q1 = s.succ[l]
    b = s.succ[at]
    static = c(d, p1, q1) - c(d, p1, f) - c(d, l, q1) + c(d, at, f) + c(d, l, b) - c(d, at, b)
    nt = _leg(d, g, w, p1, f, -1.0, w.d1, 0)
    nt = _leg(d, g, w, l, q1, -1.0, w.d1, nt)
    nt = _leg(d, g, w, p1, q1, 1.0, w.d1, nt)
    nt = _inner(d, s, g, w, f, l, -1.0, w.d1, nt)
    nt = _leg(d, g, w, at, b, -1.0, w.d2, nt)
    nt = _leg(d, g, w, at, f, 1.0, w.d2, nt)
    nt = _leg(d, g, w, l, b, 1.0, w.d2, nt)
    nt = _inner(d, s, g, w, f, l, 1.0, w.d2, nt)
    return static + _induced(g, w, r1, r2, nt)


@kernel
def _exchange_change(d, s, g, w, f1, l1, f2, l2, r1, r2):  # pragma: no cover
    """Static plus induced change where trip f1..l1 of r1 and trip f2..l2 of r2 trade places."""
    p1 = s.pred[f1]
    q1 = s.succ[l1]
    p2 = s.pred[f2]
    q2 = s.succ[l2]
    static = (c(d, p1, f2) + c(d, l2, q1) + c(d, p2, f1) + c(d, l1, q2)
              - c(d, p1, f1) - c(d, l1, q1) - c(d, p2, f2) - c(d, l2, q2))
    nt = _leg(d, g, w, p1, f1, -1.0, w.d1, 0)
    nt = _leg(d, g, w, l1, q1, -1.0, w.d1, nt)
    nt = _leg(d, g, w, p1, f2, 1.0, w.d1, nt)
    nt = _leg(d, g, w, l2, q1, 1.0, w.d1, nt)
    nt = _inner(d, s, g, w, f1, l1, -1.0, w.d1, nt)
    nt = _inner(d, s, g, w, f2, l2, 1.0, w.d1, nt)
    nt = _leg(d, g, w, p2, f2, -1.0, w.d2, nt)
    nt = _leg(d, g, w, l2, q2, -1.0, w.d2, nt)
    nt = _leg(d, g, w, p2, f1, 1.0, w.d2, nt)
    nt = _leg(d, g, w, l1, q2, 1.0, w.d2, nt)
    nt = _inner(d, s, g, w, f2, l2, -1.0, w.d2, nt)
    nt = _inner(d, s, g, w, f1, l1, 1.0, w.d2, nt)
    return static + _induced(g, w, r1, r2, nt)


@inline
def _splice(s, a, f, l, b):  # pragma: no cover
    """Link a -> f .. l -> b."""
    s.succ[a] = f
    s.pred[f] = a
    s.succ[l] = b
    s.pred[b] = l


@kernel
def _apply(d, s, kind, f1, l1, x2, y2, r1, r2):  # pragma: no cover
    """Apply a move (kind 0: trip f1..l1 after node x2; 1: trade with trip x2..y2) and
    refresh both routes; returns what :func:`_undo` needs (p1, q1, p2, q2)."""
    p1 = s.pred[f1]
    q1 = s.succ[l1]
    if kind == 0:
        b = s.succ[x2]
        s.succ[p1] = q1
        s.pred[q1] = p1
        _splice(s, x2, f1, l1, b)
        p2, q2 = x2, b
    else:
        p2 = s.pred[x2]
        q2 = s.succ[y2]
        _splice(s, p1, x2, y2, q1)
        _splice(s, p2, f1, l1, q2)
    refresh(d, s, r1)
    refresh(d, s, r2)
    return p1, q1, p2, q2


@kernel
def _undo(d, s, kind, f1, l1, x2, y2, r1, r2, p1, q1, p2, q2):  # pragma: no cover
    if kind == 0:
        s.succ[p2] = q2
        s.pred[q2] = p2
    else:
        _splice(s, p2, x2, y2, q2)
    _splice(s, p1, f1, l1, q1)
    refresh(d, s, r1)
    refresh(d, s, r2)


@inline
def _order_marks(d, s, g, w, p, q, p2, q2, acc, nt):  # pragma: no cover
    """Mark the legs of one route where its order p -> q gives its places to p2 -> q2 (the
    legs :func:`~service.aco.route_search.order_legs` prices); returns the chains touched so far."""
    a = s.pred[p]
    b = s.succ[q]
    if s.succ[p] == q:
        nt = _leg(d, g, w, a, p, -1.0, acc, nt)
        nt = _leg(d, g, w, p, q, -1.0, acc, nt)
        nt = _leg(d, g, w, q, b, -1.0, acc, nt)
        nt = _leg(d, g, w, a, p2, 1.0, acc, nt)
        nt = _leg(d, g, w, p2, q2, 1.0, acc, nt)
        return _leg(d, g, w, q2, b, 1.0, acc, nt)
    n = s.succ[p]
    e = s.pred[q]
    nt = _leg(d, g, w, a, p, -1.0, acc, nt)
    nt = _leg(d, g, w, p, n, -1.0, acc, nt)
    nt = _leg(d, g, w, e, q, -1.0, acc, nt)
    nt = _leg(d, g, w, q, b, -1.0, acc, nt)
    nt = _leg(d, g, w, a, p2, 1.0, acc, nt)
    nt = _leg(d, g, w, p2, n, 1.0, acc, nt)
    nt = _leg(d, g, w, e, q2, 1.0, acc, nt)
    return _leg(d, g, w, q2, b, 1.0, acc, nt)


@kernel
def _trade_change(d, s, g, w, u, v, r1, r2):  # pragma: no cover
    """Static plus induced change where transport orders u and v (picks on routes r1 and r2)
    trade places, each pick at the other's pick and each drop at the other's drop."""
    qu = d.dlv[u]
    qv = d.dlv[v]
    static = order_legs(d, s, u, qu, v, qv) + order_legs(d, s, v, qv, u, qu)
    nt = _order_marks(d, s, g, w, u, qu, v, qv, w.d1, 0)
    nt = _order_marks(d, s, g, w, v, qv, u, qu, w.d2, nt)
    return static + _induced(g, w, r1, r2, nt)


@kernel
def _trade(d, s, u, v, r1, r2):  # pragma: no cover
    """Orders u and v trade places (its own undo)."""
    exchange(s, u, v)
    exchange(s, d.dlv[u], d.dlv[v])
    refresh(d, s, r1)
    refresh(d, s, r2)


@kernel
def _order_trades(d, s, g, w):  # pragma: no cover
    """Each transport order against every order on another route: the cheapest trades of
    places (:func:`_trade_change`) tried until one keeps both routes feasible. Returns the
    trades applied."""
    m = d.cost.shape[0]
    moves = 0
    for u in range(m):
        r1 = s.route[u]
        if r1 < 0 or d.dlv[u] < 0:
            continue  # unserved, or not an order's pick
        n = 0
        for j in range(w.near.shape[1]):
            v = w.near[u, j]
            if v < 0:
                break
            r2 = s.route[v]
            if r2 < 0 or r2 == r1:
                continue
            n = _offer(w, n, _trade_change(d, s, g, w, u, v, r1, r2), 2, v, -1, r2)
        for q in range(n):
            v = w.c_x[q]
            r2 = w.c_r[q]
            _trade(d, s, u, v, r1, r2)
            if route_ok(d, s, r1) and route_ok(d, s, r2):
                moves += 1
                _reflow(d, s, g, w, r1)
                _reflow(d, s, g, w, r2)
                break
            _trade(d, s, u, v, r1, r2)
    return moves


@kernel
def trip_descent(d, s, g, w, max_rounds):  # pragma: no cover
    """Best improvement per trip, first over trips: each trip of each route against every
    place between two trips of another route (an empty route's start included) and every
    trip there, the cheapest change applied where both routes stay feasible (load on
    board, distance, windows); then each order trades places with an order of another
    route (:func:`_order_trades`), until a round applies none. Returns the moves applied."""
    m = d.cost.shape[0]
    k = d.v_cap.shape[0]
    if not d.paired[0] or not legs_only(d):
        return 0
    for r in range(k):
        _route_flow(d, s, g, r, w.flow[r])
    _sum_flows(w)
    moves = 0
    for _ in range(max_rounds):
        before = moves
        for r1 in range(k):
            end1 = m + 2 * r1 + 1
            x = _boundary(s, m + 2 * r1, end1)
            while x != end1 and s.succ[x] != end1:
                f1 = s.succ[x]
                l1 = _trip_end(d, s, f1, end1)
                if l1 < 0:
                    break
                n = 0
                for r2 in range(k):
                    if r2 == r1:
                        continue
                    end2 = m + 2 * r2 + 1
                    y = _boundary(s, m + 2 * r2, end2)
                    while y != end2:
                        n = _offer(w, n, _relocate_change(d, s, g, w, f1, l1, y, r1, r2), 0, y, -1, r2)
                        if s.succ[y] == end2:
                            break
                        f2 = s.succ[y]
                        l2 = _trip_end(d, s, f2, end2)
                        if l2 < 0:
                            break
                        n = _offer(w, n, _exchange_change(d, s, g, w, f1, l1, f2, l2, r1, r2), 1, f2, l2, r2)
                        y = l2
                x = l1
                for q in range(n):  # the cheapest first, until one keeps both routes feasible
                    kind, bx, by, br = w.c_kind[q], w.c_x[q], w.c_y[q], w.c_r[q]
                    p1, q1, p2, q2 = _apply(d, s, kind, f1, l1, bx, by, r1, br)
                    if route_ok(d, s, r1) and route_ok(d, s, br):
                        moves += 1
                        _reflow(d, s, g, w, r1)
                        _reflow(d, s, g, w, br)
                        x = _boundary(s, m + 2 * r1, end1)  # r1's trips have changed: scan it again
                        break
                    _undo(d, s, kind, f1, l1, bx, by, r1, br, p1, q1, p2, q2)
        moves += _order_trades(d, s, g, w)
        if moves == before:
            break
    return moves


def _near_picks(data: FleetData) -> np.ndarray:
    """(M, NEAR): for each transport order's pick, the picks nearest it both ways."""
    m = data.cost.shape[0]
    out = np.full((m, NEAR), -1, np.int64)
    picks = np.flatnonzero(data.dlv >= 0)
    k = min(NEAR, len(picks) - 1)
    if k > 0:
        both = data.cost[np.ix_(picks, picks)] + data.cost[np.ix_(picks, picks)].T
        np.fill_diagonal(both, np.inf)
        nearest = np.argsort(both, axis=1, kind="stable")[:, :k]
        out[picks, :k] = picks[nearest]
    return out


class TripDescent:
    """:func:`trip_descent` over the plans of one problem, its buffers made once: a fleet
    search calls it after each of its phases."""

    def __init__(self, data: FleetData, paths: LegPaths):
        n_chains = paths.w.shape[0]
        k = data.v_cap.shape[0]
        self.data, self.paths, self.sol = data, paths, new_sol(data)
        self.work = _Work(flow=np.zeros((k, n_chains)), total=np.zeros(n_chains), d1=np.zeros(n_chains),
                          d2=np.zeros(n_chains), seen=np.zeros(n_chains, np.bool_),
                          touched=np.zeros(n_chains, np.int64), c_delta=np.zeros(TRIES),
                          c_kind=np.zeros(TRIES, np.int64), c_x=np.zeros(TRIES, np.int64),
                          c_y=np.zeros(TRIES, np.int64), c_r=np.zeros(TRIES, np.int64), near=_near_picks(data))

    def __call__(self, routes: list[list[int]], max_rounds: int = 20) -> tuple[list[list[int]], int]:
        """Routes (customer places per vehicle, as :func:`~service.aco.routes.set_routes`
        takes them) after the descent, and the moves it applied."""
        set_routes(self.data, self.sol, routes)
        moves = trip_descent(self.data, self.sol, self.paths, self.work, max_rounds)
        return get_routes(self.data, self.sol), int(moves)
