"""Compiled search on multi-route solutions: moves, local search, ruin and recreate.

Moves (granular: u against the k nearest customers v): relocate u after / before v,
relocate a chain of 2-3 customers (forwards or reversed), swap, 2-opt* (exchange route
tails, no reversal, so one-way costs stay exact), intra-route 2-opt (reversal priced
by the backward prefix sums), and moving u into an empty route. Every move checks
each vehicle's capacity (weight, size, items) and distance limit, and is priced by its
exact change of the plan cost from prefix sums (:mod:`service.aco.routes`).

Where time windows or shifts bind, every move and insertion also keeps each route on
time, from the earliest and latest service starts of :mod:`service.aco.routes`.

Ruin and recreate follows SISR (Christiaens & Vanden Berghe 2020): remove strings of
adjacent customers (some split around a run that stays) from a few routes near a random
seed customer, reinsert every removed or unserved customer at its cheapest feasible place
(with blinks), and accept by simulated annealing on the lexicographic objective (unserved
priority, then cost).
"""

from __future__ import annotations

import numpy as np

from service.aco.routes import (
    EPS,
    GREEDY_ROUTES,
    NO_WAY,
    better,
    by_position,
    c,
    copy_sol,
    dd,
    arrive,
    dist_ok,
    fits,
    inline,
    joins,
    kernel,
    legs_only,
    on_time,
    plan_cost,
    refresh,
    refresh_from,
    partner,
    walk,
    within_cap,
)
from service.aco.insertion import (
    best_insertion, best_order_insertion, blink_gap, insert, insert_order, into_empty, remove, scan_route,
)

# Unserved customers beyond the removed ones from which a recreate draws its order from a
# heap instead of sorting them all (see ruin_recreate).
_LAZY_FROM = 32
# Of the recreates that choose among many unserved orders, the share that takes those nearest
# the ruin first: on the re-plan bench's tuning seed, 200 ms plans of the backlog cost
# 1.024 of a 5 s plan with none, 1.0024 with 0.5 and 1.012 with all (the same 5 s plans).
_NEAR_RUIN = 0.5
# ... and the share of them that put back the cheapest insertion of all first, again and
# again (:func:`_greedy_recreate`, ALNS's greedy insertion). On four backlog states of the
# tuning seeds, 10,000 steps from the same plan: 1.0-6.6% cheaper plans with 5% of the
# steps greedy; but a greedy step prices every pending order on every route with room
# (about 100 us against 15 for a step), and 200 ms re-plans of the twelve tuning states
# cost 1.0047-1.0066 of a 5 s plan with 5%, 1.013 with 15%, 1.024 with 30% (1.0066-1.0134
# without).
_GREEDY = 0.05

# ------------------------------------------------------------------ moves


@kernel
def _commit(d, s, r1, r2):  # pragma: no cover
    """After relinking: the prefix sums of the routes it changed."""
    refresh(d, s, r1)
    if r2 != r1:
        refresh(d, s, r2)


@inline
def relocate(d, s, u, v):  # pragma: no cover
    """Move customer u to just after node v (a customer or a start sentinel)."""
    m = d.cost.shape[0]
    ru = s.route[u]
    rv = s.route[v]
    pu = s.pred[u]
    x = s.succ[u]
    if v == u or v == pu or v >= m and (v - m) % 2 == 1:
        return False
    y = s.succ[v]
    lu = d.loc[u]
    delta = c(d, pu, x) - c(d, pu, u) - c(d, u, x) + c(d, v, u) + c(d, u, y) - c(d, v, y)
    if ru != rv:
        if not fits(d, s, rv, d.demand[lu, 0], d.demand[lu, 1], d.demand[lu, 2]):
            return False
        if not dist_ok(d, s, rv, dd(d, v, u) + dd(d, u, y) - dd(d, v, y)):
            return False
        if not dist_ok(d, s, ru, dd(d, pu, x) - dd(d, pu, u) - dd(d, u, x)):
            return False
    elif not dist_ok(d, s, ru, dd(d, pu, x) - dd(d, pu, u) - dd(d, u, x)
                      + dd(d, v, u) + dd(d, u, y) - dd(d, v, y)):
        return False
    if delta > -EPS:
        return False
    if d.timed[0] and not _relocate_on_time(d, s, u, v, pu, x, y, ru != rv):
        return False
    s.succ[pu] = x
    s.pred[x] = pu
    s.succ[v] = u
    s.pred[u] = v
    s.succ[u] = y
    s.pred[y] = u
    s.route[u] = rv
    _commit(d, s, ru, rv)
    return True


@kernel
def _relocate_on_time(d, s, u, v, pu, x, y, apart):  # pragma: no cover
    """Is the plan on time with u moved from between pu and x to between v and y?"""
    pace_u, pace_v = d.v_pace[s.route[u]], d.v_pace[s.route[v]]
    if apart:
        if not joins(d, s, s.ts[pu], pu, x, pace_u):
            return False
        tu = arrive(d, s.ts[v], v, u, pace_v)
        return tu <= d.due[u] + EPS and joins(d, s, tu, u, y, pace_v)
    if s.pos[v] < s.pos[u]:  # ... v, u, y .. pu, x ...
        tu = arrive(d, s.ts[v], v, u, pace_u)
        if tu > d.due[u] + EPS:
            return False
        return joins(d, s, walk(d, s, tu, u, y, pu, False, pace_u), pu, x, pace_u)
    t = walk(d, s, s.ts[pu], pu, x, v, False, pace_u)  # ... pu, x .. v, u, y ...
    tu = arrive(d, t, v, u, pace_u)
    return tu <= d.due[u] + EPS and joins(d, s, tu, u, y, pace_u)


@kernel
def _swap_on_time(d, s, u, v):  # pragma: no cover
    """Is the plan on time with customers u and v (not adjacent) exchanged?"""
    pu, x, pv, y = s.pred[u], s.succ[u], s.pred[v], s.succ[v]
    pace_u, pace_v = d.v_pace[s.route[u]], d.v_pace[s.route[v]]
    if s.route[u] != s.route[v]:
        tv = arrive(d, s.ts[pu], pu, v, pace_u)
        tu = arrive(d, s.ts[pv], pv, u, pace_v)
        return (tv <= d.due[v] + EPS and joins(d, s, tv, v, x, pace_u)
                and tu <= d.due[u] + EPS and joins(d, s, tu, u, y, pace_v))
    if s.pos[u] > s.pos[v]:
        u, v, pu, x, pv, y = v, u, pv, y, pu, x
    tv = arrive(d, s.ts[pu], pu, v, pace_u)  # ... pu, v, x .. pv, u, y ...
    if tv > d.due[v] + EPS:
        return False
    t = walk(d, s, tv, v, x, pv, False, pace_u)
    tu = arrive(d, t, pv, u, pace_u)
    return tu <= d.due[u] + EPS and joins(d, s, tu, u, y, pace_u)


@inline
def exchange(s, x, y):  # pragma: no cover
    """Nodes x and y, not adjacent, trade places (links and routes only)."""
    px, nx, py, ny = s.pred[x], s.succ[x], s.pred[y], s.succ[y]
    s.succ[px] = y
    s.pred[y] = px
    s.succ[y] = nx
    s.pred[nx] = y
    s.succ[py] = x
    s.pred[x] = py
    s.succ[x] = ny
    s.pred[ny] = x
    rx = s.route[x]
    s.route[x] = s.route[y]
    s.route[y] = rx


@inline
def swap(d, s, u, v):  # pragma: no cover
    """Exchange the places of customers u and v (not adjacent)."""
    if u == v or s.succ[u] == v or s.succ[v] == u:
        return False
    ru = s.route[u]
    rv = s.route[v]
    pu = s.pred[u]
    x = s.succ[u]
    pv = s.pred[v]
    y = s.succ[v]
    delta = (c(d, pu, v) + c(d, v, x) + c(d, pv, u) + c(d, u, y)
             - c(d, pu, u) - c(d, u, x) - c(d, pv, v) - c(d, v, y))
    du = dd(d, pu, v) + dd(d, v, x) - dd(d, pu, u) - dd(d, u, x)
    dv = dd(d, pv, u) + dd(d, u, y) - dd(d, pv, v) - dd(d, v, y)
    if ru != rv:
        lu = d.loc[u]
        lv = d.loc[v]
        w0 = d.demand[lv, 0] - d.demand[lu, 0]
        w1 = d.demand[lv, 1] - d.demand[lu, 1]
        w2 = d.demand[lv, 2] - d.demand[lu, 2]
        if not fits(d, s, ru, w0, w1, w2) or not fits(d, s, rv, -w0, -w1, -w2):
            return False
        if not dist_ok(d, s, ru, du) or not dist_ok(d, s, rv, dv):
            return False
    elif not dist_ok(d, s, ru, du + dv):
        return False
    if delta > -EPS:
        return False
    if d.timed[0] and not _swap_on_time(d, s, u, v):
        return False
    exchange(s, u, v)
    _commit(d, s, ru, rv)
    return True


@inline
def two_opt_star(d, s, a, b):  # pragma: no cover
    """Exchange the tails after nodes a and b of two routes (arcs keep their direction).

    New routes: start_a .. a, succ b .. last_b, end_a and start_b .. b, succ a .. last_a,
    end_b."""
    m = d.cost.shape[0]
    ra = s.route[a]
    rb = s.route[b]
    if ra == rb:
        return False
    ea = m + 2 * ra + 1
    eb = m + 2 * rb + 1
    if a == ea or b == eb:
        return False
    xa = s.succ[a]
    xb = s.succ[b]
    empty_a = xa == ea
    empty_b = xb == eb
    if empty_a and empty_b:
        return False
    la = s.pred[ea]
    lb = s.pred[eb]
    if empty_b:
        new_a = s.cc[a] + c(d, a, ea)
        dist_a = s.cd[a] + dd(d, a, ea)
    else:
        new_a = s.cc[a] + c(d, a, xb) + s.cc[lb] - s.cc[xb] + c(d, lb, ea)
        dist_a = s.cd[a] + dd(d, a, xb) + s.cd[lb] - s.cd[xb] + dd(d, lb, ea)
    if empty_a:
        new_b = s.cc[b] + c(d, b, eb)
        dist_b = s.cd[b] + dd(d, b, eb)
    else:
        new_b = s.cc[b] + c(d, b, xa) + s.cc[la] - s.cc[xa] + c(d, la, eb)
        dist_b = s.cd[b] + dd(d, b, xa) + s.cd[la] - s.cd[xa] + dd(d, la, eb)
    if dist_a > d.v_maxdist[ra] + EPS or dist_b > d.v_maxdist[rb] + EPS:
        return False
    for q in range(3):
        if s.cl[a, q] + s.load[rb, q] - s.cl[b, q] > d.v_cap[ra, q] + EPS:
            return False
        if s.cl[b, q] + s.load[ra, q] - s.cl[a, q] > d.v_cap[rb, q] + EPS:
            return False
    delta = new_a + new_b - s.cc[ea] - s.cc[eb]  # the legs' costs (rcost adds soft windows' lateness)
    if delta > -EPS:
        return False
    if d.timed[0] and not (_tail_on_time(d, s, a, xb, lb, ea, empty_b) and _tail_on_time(d, s, b, xa, la, eb, empty_a)):
        return False
    if empty_b:
        s.succ[a] = ea
        s.pred[ea] = a
    else:
        s.succ[a] = xb
        s.pred[xb] = a
        s.succ[lb] = ea
        s.pred[ea] = lb
    if empty_a:
        s.succ[b] = eb
        s.pred[eb] = b
    else:
        s.succ[b] = xa
        s.pred[xa] = b
        s.succ[la] = eb
        s.pred[eb] = la
    _commit(d, s, ra, rb)
    return True


@kernel
def _tail_on_time(d, s, a, first, last, end, empty):  # pragma: no cover
    """Is a's route on time with its tail after a replaced by first..last (another route's
    tail, its nodes' latest starts counted to that route's end) then ``end``?"""
    pace = d.v_pace[s.route[a]]
    if empty:
        return joins(d, s, s.ts[a], a, end, pace)
    other_end = s.succ[last]
    if (d.loc[other_end] == d.loc[end] and d.due[other_end] == d.due[end]
            and d.v_pace[s.route[first]] == pace):
        return joins(d, s, s.ts[a], a, first, pace)  # the same end and pace: the tail's latest starts hold
    return joins(d, s, walk(d, s, s.ts[a], a, first, last, False, pace), last, end, pace)


@kernel
def _reverse_run(s, first, last):  # pragma: no cover
    """Reverse the run first..last of one route in place (links only)."""
    before = s.pred[first]
    after = s.succ[last]
    x = first
    while True:
        nxt = s.succ[x]
        s.succ[x] = s.pred[x]
        s.pred[x] = nxt
        if x == last:
            break
        x = nxt
    s.succ[before] = last
    s.pred[last] = before
    s.succ[first] = after
    s.pred[after] = first


@inline
def two_opt(d, s, u, v):  # pragma: no cover
    """Within one route (u before v): reverse succ u .. v, creating the arc u -> v."""
    r = s.route[u]
    x = s.succ[u]
    if x == v or s.route[v] != r or s.pos[u] >= s.pos[v]:
        return False
    y = s.succ[v]
    delta = (c(d, u, v) + c(d, x, y) - c(d, u, x) - c(d, v, y)
             + s.ccr[v] - s.ccr[x] - s.cc[v] + s.cc[x])
    extra = (dd(d, u, v) + dd(d, x, y) - dd(d, u, x) - dd(d, v, y)
             + s.cdr[v] - s.cdr[x] - s.cd[v] + s.cd[x])
    if not dist_ok(d, s, r, extra):
        return False
    if delta > -EPS:
        return False
    if d.timed[0] and not joins(d, s, walk(d, s, s.ts[u], u, v, x, True, d.v_pace[r]), x, y, d.v_pace[r]):
        return False
    _reverse_run(s, x, v)
    _commit(d, s, r, r)
    return True


@inline
def or_opt(d, s, u, length, v, rev):  # pragma: no cover
    """Move the chain of ``length`` customers from u to just after node v
    (reversed with ``rev``)."""
    m = d.cost.shape[0]
    ru = s.route[u]
    rv = s.route[v]
    z = u
    for _ in range(length - 1):
        z = s.succ[z]
        if z >= m:
            return False
    if v >= m and (v - m) % 2 == 1:
        return False
    if rv == ru and s.pos[u] <= s.pos[v] <= s.pos[z]:
        return False
    pu = s.pred[u]
    nz = s.succ[z]
    if v == pu and not rev:
        return False
    y = s.succ[v]
    if y == u:
        y = nz
    inner = s.cc[z] - s.cc[u]
    inner_d = s.cd[z] - s.cd[u]
    if rev:
        inner_new = s.ccr[z] - s.ccr[u]
        inner_new_d = s.cdr[z] - s.cdr[u]
        first = z
        last = u
    else:
        inner_new = inner
        inner_new_d = inner_d
        first = u
        last = z
    if v == pu:  # reversed in place
        delta = c(d, pu, z) + inner_new + c(d, u, nz) - c(d, pu, u) - inner - c(d, z, nz)
        ext_u = dd(d, pu, z) + inner_new_d + dd(d, u, nz) - dd(d, pu, u) - inner_d - dd(d, z, nz)
        ext_v = 0.0
    else:
        rem = c(d, pu, nz) - c(d, pu, u) - inner - c(d, z, nz)
        ins = c(d, v, first) + inner_new + c(d, last, y) - c(d, v, y)
        delta = rem + ins
        ext_u = dd(d, pu, nz) - dd(d, pu, u) - inner_d - dd(d, z, nz)
        ext_v = dd(d, v, first) + inner_new_d + dd(d, last, y) - dd(d, v, y)
    if ru != rv:
        w0 = s.cl[z, 0] - s.cl[pu, 0]
        w1 = s.cl[z, 1] - s.cl[pu, 1]
        w2 = s.cl[z, 2] - s.cl[pu, 2]
        if not fits(d, s, rv, w0, w1, w2):
            return False
        if not dist_ok(d, s, ru, ext_u) or not dist_ok(d, s, rv, ext_v):
            return False
    elif not dist_ok(d, s, ru, ext_u + ext_v):
        return False
    if delta > -EPS:
        return False
    if d.timed[0] and not _or_opt_on_time(d, s, u, z, v, y, first, last, rev, ru != rv):
        return False
    # Unlink the chain, then link it after v.
    s.succ[pu] = nz
    s.pred[nz] = pu
    if v == pu:
        y = nz
    if rev:
        x = u
        while True:  # flip the chain's own links
            nxt = s.succ[x]
            s.succ[x] = s.pred[x]
            s.pred[x] = nxt
            if x == z:
                break
            x = nxt
    s.succ[v] = first
    s.pred[first] = v
    s.succ[last] = y
    s.pred[y] = last
    x = first
    while True:
        s.route[x] = rv
        if x == last:
            break
        x = s.succ[x]
    _commit(d, s, ru, rv)
    return True


@kernel
def _or_opt_on_time(d, s, u, z, v, y, first, last, rev, apart):  # pragma: no cover
    """Is the plan on time with the chain u..z moved to just after v (``first`` .. ``last``
    in its new order, ``rev``: reversed), before y?"""
    pu = s.pred[u]
    nz = s.succ[z]
    pace_u, pace_v = d.v_pace[s.route[u]], d.v_pace[s.route[v]]
    if apart:
        if not joins(d, s, s.ts[pu], pu, nz, pace_u):
            return False
        return joins(d, s, walk(d, s, s.ts[v], v, first, last, rev, pace_v), last, y, pace_v)
    if v == pu:  # reversed in place: ... pu, z .. u, nz ...
        return joins(d, s, walk(d, s, s.ts[pu], pu, z, u, True, pace_u), u, nz, pace_u)
    if s.pos[v] < s.pos[u]:  # ... v, chain, y .. pu, nz ...
        t = walk(d, s, s.ts[v], v, first, last, rev, pace_u)
        return joins(d, s, walk(d, s, t, last, y, pu, False, pace_u), pu, nz, pace_u)
    t = walk(d, s, s.ts[pu], pu, nz, v, False, pace_u)  # ... pu, nz .. v, chain, y ...
    return joins(d, s, walk(d, s, t, v, first, last, rev, pace_u), last, y, pace_u)


@kernel
def _try_pair(d, s, u, v):  # pragma: no cover
    """The moves between customer u and its neighbour v; True once one improved.

    The moves are inlined, each at one call inside a loop over the places it is tried at
    (relocate at two), in the order they are tried: written out, with or_opt inlined twice
    and two_opt_star three times, the kernel took numba some 23 s to compile. A move that
    does not improve changes nothing, so what is read before it (v's predecessor) holds
    after it."""
    m = d.cost.shape[0]
    pv = s.pred[v]
    for t in range(2):  # u after v, then after v's predecessor
        if t == 1 and pv == u:
            break
        if relocate(d, s, u, v if t == 0 else pv):
            return True
    if swap(d, s, u, v):
        return True
    for length in range(2, 4):
        for back in range(2):
            if or_opt(d, s, u, length, v, back == 1):
                return True
    if s.route[u] != s.route[v]:
        for t in range(3):  # the tails after u and v's predecessor, after v and u's, after u and v
            if t == 0:
                a, b = u, pv
            elif t == 1:
                a, b = v, s.pred[u]
            else:
                a, b = u, v
            if two_opt_star(d, s, a, b):
                return True
    else:
        a, b = (u, v) if s.pos[u] < s.pos[v] else (v, u)
        if two_opt(d, s, a, b):
            return True
    if s.pred[u] >= m and relocate(d, s, v, s.pred[u]):
        return True  # v to the front of u's route
    return False


@inline
def _most_room(d, s, room):  # pragma: no cover
    """room[j]: the most any route has left of capacity dimension j."""
    room[:] = -np.inf
    for r in range(d.v_cap.shape[0]):
        for j in range(3):
            room[j] = max(room[j], d.v_cap[r, j] - s.load[r, j])


@inline
def _fits_nowhere(d, room, w):  # pragma: no cover
    """Is a demand w (3,) beyond every route's room in some dimension? Clear of
    :func:`fits`'s rounding by a margin: where it says yes, fits says no on every route."""
    for j in range(3):
        if w[j] > room[j] + 2.0 * EPS + 1e-9 * (1.0 + abs(room[j]) + w[j]):
            return True
    return False


@kernel
def _empty_routes(d, s, x):  # pragma: no cover
    """x.empties[:count]: start sentinels of one empty route per vehicle class."""
    m = d.cost.shape[0]
    x.seen[:] = False
    k = 0
    for r in range(d.v_cap.shape[0]):
        if s.rlen[r] == 0 and not x.seen[d.v_class[r]]:
            x.seen[d.v_class[r]] = True
            x.empties[k] = m + 2 * r
            k += 1
    return k


@kernel
def local_search(d, s, x, nbr, order, max_rounds):  # pragma: no cover
    """First-improvement descent over the granular neighbourhood until no move improves.

    ``nbr`` (M, k) lists each customer's nearest customers, ``order`` the customers in
    the order to scan them; ``x`` is the scratch space. Returns the moves applied.
    """
    moves = 0
    for _ in range(max_rounds):
        before = moves
        for u in order:
            if s.route[u] < 0:
                continue
            for k in range(nbr.shape[1]):
                v = nbr[u, k]
                if v < 0:
                    break
                if s.route[v] < 0 or s.route[u] < 0:
                    continue
                if _try_pair(d, s, u, v):
                    moves += 1
            if s.route[u] >= 0:
                for q in range(_empty_routes(d, s, x)):
                    if relocate(d, s, u, x.empties[q]):
                        moves += 1
                        break
        if moves == before:
            break
    return moves


@inline
def order_legs(d, s, p, q, p2, q2):  # pragma: no cover
    """Change of the leg costs where pick p and its drop q give their places to p2 and q2."""
    a = s.pred[p]
    b = s.succ[q]
    if s.succ[p] == q:
        return c(d, a, p2) + c(d, p2, q2) + c(d, q2, b) - c(d, a, p) - c(d, p, q) - c(d, q, b)
    n = s.succ[p]
    e = s.pred[q]
    return (c(d, a, p2) + c(d, p2, n) - c(d, a, p) - c(d, p, n)
            + c(d, e, q2) + c(d, q2, b) - c(d, e, q) - c(d, q, b))


@kernel
def _swap_orders(d, s, u, v):  # pragma: no cover
    """Transport orders u and v (picks, on different routes) trade places, each pick at the
    other's pick and each drop at the other's drop, where that keeps both routes feasible and
    lowers their cost. PDP's pair exchange: a relocation moves one order at a time, and where
    routes are full (two pallets on board) no order can leave for another route alone."""
    qu = d.dlv[u]
    qv = d.dlv[v]
    r1 = s.route[u]
    r2 = s.route[v]
    for y in (u, qu, v, qv):
        w = d.pin[d.loc[y]]
        if w >= 0 and w != (r2 if (y == u or y == qu) else r1):
            return False
    if legs_only(d) and order_legs(d, s, u, qu, v, qv) + order_legs(d, s, v, qv, u, qu) >= -EPS:
        return False
    was = s.rcost[r1] + s.rcost[r2]
    exchange(s, u, v)
    exchange(s, qu, qv)
    refresh(d, s, r1)
    refresh(d, s, r2)
    now = s.rcost[r1] + s.rcost[r2]
    if now < was - EPS * max(1.0, abs(was)) and route_ok(d, s, r1) and route_ok(d, s, r2):
        return True
    exchange(s, u, v)
    exchange(s, qu, qv)
    refresh(d, s, r1)
    refresh(d, s, r2)
    return False


@kernel
def order_swaps(d, s, nbr, order):  # pragma: no cover
    """One pass of :func:`_swap_orders`: each order against the orders of its pick's
    neighbours (a neighbour drop stands for its order). Returns the swaps applied."""
    moves = 0
    for u in order:
        if s.route[u] < 0 or d.dlv[u] < 0:
            continue  # unserved, a drop, or an order already on board (no pick to move)
        for k in range(nbr.shape[1]):
            v = nbr[u, k]
            if v < 0:
                break
            if d.pck[v] >= 0:
                v = d.pck[v]
            if d.dlv[v] < 0 or s.route[v] < 0 or s.route[v] == s.route[u]:
                continue
            if _swap_orders(d, s, u, v):
                moves += 1
    return moves


@kernel
def order_descent(d, s, x, nbr, order, max_rounds):  # pragma: no cover
    """The local search of plans with transport orders (``local_search``'s signature; its
    moves would part a pick from its drop): each customer, a transport order as one,
    leaves its place for the cheapest feasible one anywhere, then trades places with a
    neighbouring order on another route (:func:`order_swaps`), first improvement, until
    neither improves. Returns the moves applied."""
    moves = 0
    for _ in range(max_rounds):
        before = moves
        for u in order:
            r = s.route[u]
            if r < 0 or d.pck[u] >= 0:
                continue  # unserved, or a drop: it moves with its pick
            q = d.dlv[u]
            a0 = s.pred[u]
            b0 = -1 if q < 0 else s.pred[q]
            was = s.rcost[r]
            remove(d, s, u)
            if q >= 0:
                remove(d, s, q)
            refresh(d, s, r)
            gain = was - s.rcost[r]
            n_empty = _empty_routes(d, s, x)
            a = -1
            b = -1
            delta = np.inf
            if on_time(d, s, r):  # travel times without the triangle inequality
                if q >= 0:
                    a, b, delta = best_order_insertion(d, s, u, 0.0, n_empty, x.empties)
                else:
                    a, delta = best_insertion(d, s, u, 0.0, n_empty, x.empties)
            if a < 0 or delta >= gain - EPS * max(1.0, abs(gain)):
                a, b = a0, (a0 if b0 == u else b0)  # back where it was
            else:
                moves += 1
            if q >= 0:
                insert_order(d, s, u, a, b)
            else:
                insert(d, s, u, a)
        moves += order_swaps(d, s, nbr, order)
        if moves == before:
            break
    return moves


@kernel
def drop_late_orders(d, s):  # pragma: no cover
    """Make every route feasible by unserving customers from its end (a transport order
    as one) while it carries too much, drives too far or is late: an ant's routes with
    transport orders are built on checks that look one order ahead only."""
    m = d.cost.shape[0]
    for r in range(d.v_cap.shape[0]):
        start = m + 2 * r
        while s.rlen[r] > 0 and not route_ok(d, s, r):
            y = s.pred[start + 1]
            z = partner(d, y)
            remove(d, s, y)
            if z >= 0 and s.route[z] >= 0:
                remove(d, s, z)
            refresh(d, s, r)


@kernel
def route_ok(d, s, r):  # pragma: no cover
    """Route r keeps its vehicle's capacity at every moment, its distance limit, its windows."""
    start = d.cost.shape[0] + 2 * r
    return (within_cap(d, r, s.cm[start, 0], s.cm[start, 1], s.cm[start, 2])
            and s.rdist[r] <= d.v_maxdist[r] + EPS and on_time(d, s, r))


# ------------------------------------------------------------------ ruin and recreate


@kernel
def _recreate_keys(d, pending, keys, np_, how, near):  # pragma: no cover
    """SISR's orders as sort keys: random, largest demand, farthest from / nearest to
    place 0, or (4) nearest to place ``near`` both ways; higher priority always first."""
    for q in range(np_):
        lx = d.loc[pending[q]]
        if how == 0:
            key = np.random.random()
        elif how == 1:
            key = -(d.demand[lx, 0] + d.demand[lx, 1])
        elif how == 2:
            key = -d.cost[0, lx]
        elif how == 3:
            key = d.cost[0, lx]
        else:
            key = d.cost[near, lx] + d.cost[lx, near]
        keys[q] = key - 1e12 * d.priority[lx]


@kernel
def _shell_sort(keys, items, n):  # pragma: no cover
    """items[:n] by increasing keys, in place (no allocation)."""
    gap = n // 2
    while gap > 0:
        for i in range(gap, n):
            k = keys[i]
            p = items[i]
            j = i
            while j >= gap and keys[j - gap] > k:
                keys[j] = keys[j - gap]
                items[j] = items[j - gap]
                j -= gap
            keys[j] = k
            items[j] = p
        gap //= 2


@inline
def _sift_down(keys, items, i, n):  # pragma: no cover
    while True:
        c = 2 * i + 1
        if c >= n:
            return
        if c + 1 < n and keys[c + 1] < keys[c]:
            c += 1
        if keys[c] >= keys[i]:
            return
        keys[i], keys[c] = keys[c], keys[i]
        items[i], items[c] = items[c], items[i]
        i = c


@kernel
def _heapify(keys, items, n):  # pragma: no cover
    """items[:n] as a binary min-heap on keys."""
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(keys, items, i, n)


@inline
def _heap_pop(keys, items, n):  # pragma: no cover
    """The least of the heap items[:n]; it moves to items[n - 1], the heap to items[:n - 1]."""
    top = items[0]
    keys[0], keys[n - 1] = keys[n - 1], keys[0]
    items[0], items[n - 1] = items[n - 1], top
    _sift_down(keys, items, 0, n - 1)
    return top


@kernel
def _least_demand(d, pending, n, least):  # pragma: no cover
    """least[j]: the least demand of dimension j among pending[:n]."""
    least[:] = np.inf
    for q in range(n):
        lx = d.loc[pending[q]]
        for j in range(3):
            least[j] = min(least[j], d.demand[lx, j])


@kernel
def _dedupe(pending, removed, n, mark):  # pragma: no cover
    """Drop from pending[removed:n] the entries already in pending[:removed]."""
    for q in range(removed):
        mark[pending[q]] = True
    k = removed
    for q in range(removed, n):
        if not mark[pending[q]]:
            pending[k] = pending[q]
            k += 1
    for q in range(removed):
        mark[pending[q]] = False
    return k


@inline
def _keep(d, s, x, r, nt):  # pragma: no cover
    """Before route r first changes in a step, keep its nodes (start to end) to undo it;
    returns the number of routes kept."""
    if x.touched[r]:
        return nt
    x.touched[r] = True
    x.trail[nt] = r
    k = x.seq_at[nt]
    y = d.cost.shape[0] + 2 * r  # the route's start sentinel
    end = y + 1
    while y != end:
        x.seq[k] = y
        k += 1
        y = s.succ[y]
    x.seq[k] = end
    x.seq_at[nt + 1] = k + 1
    return nt + 1


@kernel
def _undo(d, s, x, nt, pending, np_, unserved, dropped):  # pragma: no cover
    """Put back the routes kept by :func:`_keep` and unserve what was inserted elsewhere:
    the step's solution becomes the one it started from (every sum refreshed as it was)."""
    for q in range(np_):
        z = pending[q]
        s.route[z] = -1
        s.succ[z] = -1
        s.pred[z] = -1
    for i in range(nt):
        r = x.trail[i]
        for k in range(x.seq_at[i], x.seq_at[i + 1] - 1):
            a = x.seq[k]
            b = x.seq[k + 1]
            s.succ[a] = b
            s.pred[b] = a
            s.route[b] = r
        refresh(d, s, r)
    s.obj[0] = unserved
    s.obj[1] = dropped


@kernel
def _with_room(d, s, x, pending, np_, n_empty):  # pragma: no cover
    """x.perm[:count]: the routes that have room for the least demand among pending[:np_]
    (non-empty ones, and one empty route per vehicle class); count, or -1 where more than
    GREEDY_ROUTES have."""
    _least_demand(d, pending, np_, x.least)
    count = 0
    for r in range(d.v_cap.shape[0]):
        if s.rlen[r] > 0 and fits(d, s, r, x.least[0], x.least[1], x.least[2]):
            if count == GREEDY_ROUTES:
                return -1
            x.perm[count] = r
            count += 1
    for q in range(n_empty):
        r = s.route[x.empties[q]]
        if fits(d, s, r, x.least[0], x.least[1], x.least[2]):
            if count == GREEDY_ROUTES:
                return -1
            x.perm[count] = r
            count += 1
    return count


# A kernel, not inlined: a route's whole insertion scan, which inlined twice into
# _greedy_recreate took 29-36 s to compile (bench/RESULTS.md, "Compile time"); a greedy step
# prices whole routes, so the call costs nothing measurable.
@kernel
def _price_on(d, s, x, q, z, j, r, gap, log_keep, arrays, timed, soft, changing):  # pragma: no cover
    """x.g_delta / g_place[q, j]: customer z's cheapest place on route r (inf: none)."""
    lz = d.loc[z]
    x.g_delta[q, j] = np.inf
    x.g_place[q, j] = -1
    if (d.pin[lz] >= 0 and d.pin[lz] != r) or not fits(d, s, r, d.demand[lz, 0], d.demand[lz, 1], d.demand[lz, 2]):
        return gap
    if s.rlen[r] == 0:
        delta = into_empty(d, s, r, z, timed, soft, changing)
        if delta < NO_WAY:
            x.g_delta[q, j] = delta
            x.g_place[q, j] = d.cost.shape[0] + 2 * r
        return gap
    a, delta, gap = scan_route(d, s, r, z, -1, NO_WAY, gap, log_keep, arrays, timed, False, soft, changing)
    if a >= 0:
        x.g_delta[q, j] = delta
        x.g_place[q, j] = a
    return gap


@kernel
def _greedy_recreate(d, s, x, pending, np_, nr, log_keep, nt):  # pragma: no cover
    """Recreate pending[:np_] (customers alone, no transport orders) on the nr routes of
    x.perm (:func:`_with_room`) by cheapest insertion of all, again and again; returns the
    routes kept for the undo (:func:`_keep`).

    A table keeps every customer's cheapest place on each of those routes (blinked as
    SISR's recreate is), and after an insertion into route r only r's column is priced
    again: where a full fleet has room on a few routes only, one step prices about
    (customers x routes with room x their positions) once and r again per insertion. An
    empty route taken is not replaced by another of its class within the step. The set
    pending[:np_] stays, as :func:`_undo` needs it (the inserted ones at its end)."""
    timed = d.timed[0]
    soft = d.soft[0]
    changing = d.chg_w[0] > 0
    arrays = by_position(s)
    no_blink = blink_gap(0.0)  # not the literal: a second compile of _price_on for it
    for q in range(np_):
        gap = blink_gap(log_keep)
        for j in range(nr):
            gap = _price_on(d, s, x, q, pending[q], j, x.perm[j], gap, log_keep, arrays, timed, soft, changing)
    n = np_
    while n > 0:
        top = -1
        top_j = 0
        top_key = np.inf
        for q in range(n):  # higher priority first, then the cheapest
            bonus = 1e12 * d.priority[d.loc[pending[q]]]
            for j in range(nr):
                if x.g_delta[q, j] < np.inf and x.g_delta[q, j] - bonus < top_key:
                    top, top_j, top_key = q, j, x.g_delta[q, j] - bonus
        if top < 0:
            break  # nothing left fits
        z = pending[top]
        r = x.perm[top_j]
        nt = _keep(d, s, x, r, nt)
        insert(d, s, z, x.g_place[top, top_j])
        n -= 1
        pending[top] = pending[n]
        pending[n] = z
        for j in range(nr):
            x.g_delta[top, j] = x.g_delta[n, j]
            x.g_place[top, j] = x.g_place[n, j]
        for q in range(n):
            _price_on(d, s, x, q, pending[q], top_j, r, no_blink, log_keep, arrays, timed, soft, changing)
    return nt


# Position scans the greedy of insert_unserved may make at most (candidates x candidates x
# positions): past it, one scan per candidate ranks them all (a 1,000-cargo re-plan with 500
# new orders would otherwise price 150 million positions).
_GREEDY_SCANS = 2e7


@kernel
def _place(d, s, x, z, a, b, n_empty):  # pragma: no cover
    """Serve z after node a (its drop after b, b >= 0); the empty routes' list, refreshed."""
    opened = s.rlen[s.route[a]] == 0
    if b >= 0:
        insert_order(d, s, z, a, b)
    else:
        insert(d, s, z, a)
    return _empty_routes(d, s, x) if opened else n_empty


@kernel
def _cheapest(d, s, x, z, n_empty):  # pragma: no cover
    """z's cheapest place (a, b, delta), a transport order's pick and drop (b = -1: none)."""
    if d.dlv[z] >= 0:
        return best_order_insertion(d, s, z, 0.0, n_empty, x.empties)
    a, delta = best_insertion(d, s, z, 0.0, n_empty, x.empties)
    return a, -1, delta


@kernel
def insert_unserved(d, s, x, custs):  # pragma: no cover
    """Serve what fits of ``s``'s unserved customers, each at its cheapest place (no
    blinks), the cheapest insertion of all first, again and again. Returns how many it
    placed.

    A warm start is the baseline less the orders that are new since it: without them it
    loses to any ant's plan on the objective's first key (cargo served), and the search
    would start from the ants' instead. Repaired, it keeps the baseline's routes. Where the
    fleet cannot serve them all, the greedy chooses which, and an order placed makes its
    neighbours cheap to place beside it (bench/RESULTS.md, issue 23: largest demand first,
    one of SISR's recreate orders, made 200 ms re-plans of full fleets worse, and one
    ranking of the candidates by their cost in the plan as it was, better but not as good).
    Where that greedy would price too many positions, the one ranking it is."""
    n = 0
    n_empty = _empty_routes(d, s, x)
    positions = 0
    for r in range(d.v_cap.shape[0]):
        positions += s.rlen[r] + 1
    for q in range(custs.shape[0]):
        z = custs[q]
        if s.route[z] < 0 and d.pck[z] < 0:  # a drop goes in with its pick
            a, b, delta = _cheapest(d, s, x, z, n_empty)
            if a >= 0:  # one that fits nowhere now never will: the plan only fills up
                x.pending[n] = z
                x.keys[n] = delta - 1e12 * d.priority[d.loc[z]]
                n += 1
    placed = 0
    if float(n) * n * positions > _GREEDY_SCANS:
        _shell_sort(x.keys, x.pending, n)
        for q in range(n):
            z = x.pending[q]
            a, b, _delta = _cheapest(d, s, x, z, n_empty)
            if a >= 0:
                n_empty = _place(d, s, x, z, a, b, n_empty)
                placed += 1
        return placed
    while n > 0:
        best_q, best_a, best_b, best_key = -1, -1, -1, np.inf
        q = 0
        while q < n:
            z = x.pending[q]
            a, b, delta = _cheapest(d, s, x, z, n_empty)
            if a < 0:
                n -= 1
                x.pending[q] = x.pending[n]
                continue
            key = delta - 1e12 * d.priority[d.loc[z]]
            if key < best_key:
                best_q, best_a, best_b, best_key = q, a, b, key
            q += 1
        if best_q < 0:
            break
        n_empty = _place(d, s, x, x.pending[best_q], best_a, best_b, n_empty)
        placed += 1
        n -= 1
        x.pending[best_q] = x.pending[n]
    return placed


@kernel
def ruin_recreate(d, s, best, x, adj, custs, iters, t_start, t_end,
                  avg_removed, max_string, blink, seed, split_rate, split_depth):  # pragma: no cover
    """A simulated-annealing chain of SISR ruin-and-recreate steps from ``s``.

    The temperature falls geometrically from ``t_start`` to ``t_end`` over the chain.
    ``best`` (which must hold a solution no worse than ``s``) receives any better one;
    ``s`` ends at the chain's current solution. ``adj`` (M, n) lists each customer's
    customers by increasing cost, itself first; ``x`` is the scratch space. Returns
    the number of improvements of ``best``. A ``seed`` < 0 continues the random stream
    of the previous call (on the same thread). ``split_rate`` and ``split_depth`` are
    SISR's split strings (alpha, beta); a split_rate of 0 ruins plain strings only.

    A rejected step is undone route by route (the few it changed) rather than by copying
    the whole solution back: on 200 customers and 72 vehicles the two copies of every
    step took about a quarter of its time.
    """
    if seed >= 0:
        np.random.seed(seed)
    m = d.cost.shape[0]
    k = d.v_cap.shape[0]
    paired = d.paired[0]
    ruined = x.ruined
    pending = x.pending
    best_unserved = best.obj[0]
    best_cost = plan_cost(best)
    improved = 0
    log_keep = np.log(1.0 - blink) if blink > 0.0 else 0.0  # of keeping a position: SISR's blinks
    for it in range(iters):
        temp = t_start * (t_end / t_start) ** (it / max(1, iters - 1)) if t_start > 0 else 0.0
        cur_unserved = s.obj[0]
        cur_dropped = s.obj[1]
        cur_cost = plan_cost(s)
        np_ = 0
        nt = 0
        late = False
        # Ruin: strings from routes near a random served customer.
        served = 0
        nonempty = 0
        seed_c = -1
        for r in range(k):
            served += s.rlen[r]
            if s.rlen[r] > 0:
                nonempty += 1
        if served > 0:
            ls_max = min(float(max_string), served / nonempty)
            ks_max = 4.0 * avg_removed / (1.0 + ls_max) - 1.0
            ks = int(np.random.random() * ks_max) + 1
            while seed_c < 0:
                cand = custs[np.random.randint(custs.shape[0])]
                if s.route[cand] >= 0:
                    seed_c = cand
            ruined[:] = False
            count = 0
            for q in range(adj.shape[1]):
                if count >= ks:
                    break
                z = adj[seed_c, q]
                if z < 0:
                    break
                r = s.route[z]
                if r < 0 or ruined[r]:
                    continue
                lmax = min(float(s.rlen[r]), ls_max)
                length = int(np.random.random() * lmax) + 1
                # SISR's split string (with probability split_rate): a window of length +
                # kept customers loses `length` of them and keeps a run of `kept`, which
                # grows one customer at a time until it stops, with probability split_depth
                # (SISR's beta) each time, or reaches the route's end.
                # A split string takes customers from both sides of a run that stays, a
                # change no plain string makes. Transport orders take plain strings.
                kept = 0
                keep_at = 0
                if not paired and length < s.rlen[r] and np.random.random() < split_rate:
                    kept = 1
                    while length + kept < s.rlen[r] and np.random.random() < 1.0 - split_depth:
                        kept += 1
                    keep_at = np.random.randint(length + 1)
                window = length + kept
                # A window of `window` customers holding z, at a random offset.
                p = s.pos[z]
                lo = max(1, p - window + 1)
                hi = min(p, s.rlen[r] - window + 1)
                first_pos = lo + np.random.randint(hi - lo + 1)
                y = z
                while s.pos[y] > first_pos:
                    y = s.pred[y]
                nt = _keep(d, s, x, r, nt)
                # Nothing before the string changes, but a removed drop's pick may lie before it.
                before = s.pred[y] if not paired else d.cost.shape[0] + 2 * r
                for i in range(window):
                    if y >= m:
                        break  # a string that took drops with it ran into the route's end
                    nxt = s.succ[y]
                    if keep_at <= i < keep_at + kept:
                        y = nxt
                        continue
                    remove(d, s, y)
                    pending[np_] = y
                    np_ += 1
                    z = partner(d, y)
                    if paired and z >= 0 and s.route[z] >= 0:  # a transport order leaves whole
                        if z == nxt:
                            nxt = s.succ[z]
                        remove(d, s, z)
                        pending[np_] = z
                        np_ += 1
                    y = nxt
                refresh_from(d, s, r, before)
                if not on_time(d, s, r):  # travel times without the triangle inequality
                    late = True
                ruined[r] = True
                count += 1
        # Recreate: every removed and every unserved customer, cheapest place first.
        removed = np_
        for q in range(custs.shape[0]):
            z = custs[q]
            if s.route[z] < 0:
                pending[np_] = z
                np_ += 1
        # The removed customers are unserved now too: keep the first copy of each.
        np_ = _dedupe(pending, removed, np_, x.mark)
        r_ = np.random.random() * 11.0
        how = 0 if r_ < 4 else (1 if r_ < 8 else (2 if r_ < 10 else 3))
        lazy = not paired and np_ - removed >= _LAZY_FROM
        # Where the fleet cannot serve every order, the recreate chooses which to serve,
        # and SISR's orders put back whichever come first wherever they fit: half the
        # steps take those nearest the ruin's seed first instead, which trades an order for
        # its neighbours on the routes just ruined. (Where a few are unserved for their
        # windows, as on Solomon's R1, the same order made plans worse.)
        if lazy and seed_c >= 0 and np.random.random() < _NEAR_RUIN:
            how = 4
        nr = -1
        if lazy and np.random.random() < _GREEDY:
            nr = _with_room(d, s, x, pending, np_, _empty_routes(d, s, x))
        if nr >= 0:
            nt = _greedy_recreate(d, s, x, pending, np_, nr, log_keep, nt)
        else:
            _recreate_keys(d, pending, x.keys, np_, how, d.loc[seed_c] if seed_c >= 0 else 0)
            # Where the fleet is full, most of the unserved fit no route: a step of a 300-order
            # re-plan on 30 AGVs sorted 190 pending customers to insert about ten (72 us a step
            # against 8 on a fleet that serves all). With many unserved the order is drawn
            # lazily from a heap and ends once no route has room for any customer left; a
            # step with few sorts them, as before.
            if lazy:
                _heapify(x.keys, pending, np_)
                _least_demand(d, pending, np_, x.least)
            else:
                _shell_sort(x.keys, pending, np_)
            n_empty = _empty_routes(d, s, x)
            if lazy:
                _most_room(d, s, x.room)
            for q in range(np_):
                if lazy:
                    z = _heap_pop(x.keys, pending, np_ - q)  # to pending[np_ - q - 1]: the set stays for _undo
                    if _fits_nowhere(d, x.room, d.demand[d.loc[z]]):
                        blink_gap(log_keep)  # as best_insertion would: the same random stream
                        continue
                else:
                    z = pending[q]
                if d.pck[z] >= 0:
                    continue  # a drop goes in with its pick
                if d.dlv[z] >= 0:
                    a, b, _delta = best_order_insertion(d, s, z, log_keep, n_empty, x.empties)
                else:
                    a, _delta = best_insertion(d, s, z, log_keep, n_empty, x.empties)
                    b = -1
                if a < 0:
                    continue
                r = s.route[a]
                opened = s.rlen[r] == 0
                nt = _keep(d, s, x, r, nt)
                if b >= 0:
                    insert_order(d, s, z, a, b)
                else:
                    insert(d, s, z, a)
                if opened:  # the empty routes' list changes only when one of them is taken
                    n_empty = _empty_routes(d, s, x)
                if lazy:
                    _most_room(d, s, x.room)
                    if _fits_nowhere(d, x.room, x.least):
                        break  # nothing left fits anywhere
        new_unserved = s.obj[0]
        new_cost = plan_cost(s)
        accept = False
        if late:
            pass  # a removal left a route late: never accepted
        elif new_unserved < cur_unserved - EPS:
            accept = True
        elif new_unserved <= cur_unserved + EPS:
            accept = new_cost < cur_cost - temp * np.log(1.0 - np.random.random())
        if accept:
            if better(new_unserved, new_cost, best_unserved, best_cost):
                copy_sol(s, best)
                best_unserved = new_unserved
                best_cost = new_cost
                improved += 1
        else:
            _undo(d, s, x, nt, pending, np_, cur_unserved, cur_dropped)
        for i in range(nt):
            x.touched[x.trail[i]] = False
    return improved


# ------------------------------------------------------------------ construction (Eq. 2)


@inline
def _on_time_next(d, t, cur, j, end, pace):  # pragma: no cover
    """From ``cur`` (service started at t), can j be served on time and the end reached?"""
    tj = arrive(d, t, cur, j, pace)
    return tj <= d.due[j] + EPS and arrive(d, tj, j, end, pace) <= d.due[end] + EPS


@inline
def _drop_reachable(d, t, cur, p, pace):  # pragma: no cover
    """From ``cur`` (service started at t), can pick p and then its drop be served on time?"""
    tp = arrive(d, t, cur, p, pace)
    return arrive(d, tp, p, d.dlv[p], pace) <= d.due[d.dlv[p]] + EPS


@kernel
def construct(d, s, x, tau, eta_b, cand, custs, seed):  # pragma: no cover
    """One ant builds routes vehicle by vehicle (vehicles in random order).

    Eq. 2 with alpha = 1: from the current place the ant picks the next customer with
    probability proportional to tau * eta_b among the unvisited customers of the place's
    candidate list that fit the vehicle's remaining capacity and distance; only when none
    does it draw over all such customers; when there are none it closes the route.
    With transport orders a drop is a candidate once its pick is on board, a pick only
    where its drop could follow it on time, and a route closes only once all it picked
    is dropped (drops it cannot make on time are then unserved by :func:`drop_late_orders`).
    ``s`` must be cleared; its sums are counted by the caller (``recount``).
    """
    np.random.seed(seed)
    m = d.cost.shape[0]
    k = d.v_cap.shape[0]
    vehicles = x.perm
    for q in range(k):
        vehicles[q] = q
    for q in range(k - 1, 0, -1):  # Fisher-Yates
        j = np.random.randint(q + 1)
        t = vehicles[q]
        vehicles[q] = vehicles[j]
        vehicles[j] = t
    ncust = custs.shape[0]
    timed = d.timed[0]
    paired = d.paired[0]
    w = x.w
    left = ncust
    for r in vehicles:
        if left == 0:
            break
        cur = m + 2 * r
        end = cur + 1
        t = d.ready[cur]
        load0 = d.v_load0[r, 0]
        load1 = d.v_load0[r, 1]
        load2 = d.v_load0[r, 2]
        dist = 0.0
        on_board = 0  # transport orders picked (or started with) and not yet dropped
        if paired:
            for q in range(ncust):
                if d.pin[custs[q]] == r:
                    on_board += 1
        while left > 0:
            lc = d.loc[cur]
            nxt = -1
            for phase in range(2):
                total = 0.0
                size = cand.shape[1] if phase == 0 else ncust
                for q in range(size):
                    j = cand[lc, q] if phase == 0 else custs[q]
                    wt = 0.0
                    if j >= 0 and s.route[j] < 0 and d.priority[j] > 0 and (
                            not paired or d.pck[j] < 0 or s.route[d.pck[j]] == r) and (  # a drop: its pick on board
                            d.pin[j] < 0 or d.pin[j] == r):  # an order this vehicle started with
                        if (within_cap(d, r, load0 + d.demand[j, 0], load1 + d.demand[j, 1], load2 + d.demand[j, 2])
                                and dist + d.dist[lc, j] + d.dist[j, d.loc[end]] <= d.v_maxdist[r] + EPS
                                and d.cost[lc, j] < NO_WAY and d.cost[j, d.loc[end]] < NO_WAY
                                and (not timed or _on_time_next(d, t, cur, j, end, d.v_pace[r]))
                                and (not paired or d.dlv[j] < 0 or _drop_reachable(d, t, cur, j, d.v_pace[r]))):
                            wt = tau[lc, j] * eta_b[lc, j] + 1e-300
                    w[q] = wt
                    total += wt
                if total > 0.0:
                    u = np.random.random() * total
                    for q in range(size):
                        u -= w[q]
                        if u <= 0.0 and w[q] > 0.0:
                            nxt = cand[lc, q] if phase == 0 else custs[q]
                            break
                    if nxt < 0:
                        for q in range(size - 1, -1, -1):
                            if w[q] > 0.0:
                                nxt = cand[lc, q] if phase == 0 else custs[q]
                                break
                    break
            if nxt < 0 and on_board > 0:  # drops it cannot make on time: the caller unserves them
                for q in range(ncust):
                    j = custs[q]
                    if s.route[j] < 0 and (d.pck[j] >= 0 and s.route[d.pck[j]] == r or d.pin[j] == r):
                        nxt = j
                        break
            if nxt < 0:
                break
            if paired:
                on_board += 1 if d.dlv[nxt] >= 0 else (-1 if d.pck[nxt] >= 0 or d.pin[nxt] >= 0 else 0)
            if timed:
                t = arrive(d, t, cur, nxt, d.v_pace[r])
            s.succ[cur] = nxt
            s.pred[nxt] = cur
            s.route[nxt] = r
            load0 += d.demand[nxt, 0]
            load1 += d.demand[nxt, 1]
            load2 += d.demand[nxt, 2]
            dist += d.dist[lc, nxt]
            cur = nxt
            left -= 1
        s.succ[cur] = end
        s.pred[end] = cur
