"""Where a customer, or a transport order's pick and drop, can go: cheapest feasible
insertion, insertion and removal on multi-route solutions.

A customer inserted after node a raises the load on board from a to its route's end; a
transport order (pick p after a, its drop q after b, b at or after a) raises it only
between them; a drop alone (an order the vehicle started with) lowers it from a on, and
only its vehicle may serve it (``FleetData.pin``). Without transport orders the load
only grows along a route, so a route's final load bounds every moment and one check per
route suffices; with them each node
keeps the most on board from it to the end (``Sol.cm``), and an order's insertion walks
b forwards from a, carrying the largest load and the pushed service starts between the
two, so every pair of positions of a route is priced and checked in O(len^2) (the
standard pair insertion of pickup-and-delivery heuristics). Pure numerics (numba).
"""

from __future__ import annotations

import numpy as np

from service.aco.routes import (
    EPS, NO_WAY, arrive, by_position, c, change_at, dd, dropped_at, dist_ok, fits, inline, joins, kernel, late_cost, refresh_from,
    within_cap,
)


@kernel
def remove(d, s, x):  # pragma: no cover
    """Unserve customer x (its route's sums are refreshed by the caller)."""
    p = s.pred[x]
    y = s.succ[x]
    s.succ[p] = y
    s.pred[y] = p
    s.route[x] = -1
    s.succ[x] = -1
    s.pred[x] = -1
    s.obj[0] += d.priority[d.loc[x]]
    if d.chg_w[0] > 0:
        s.obj[1] += dropped_at(d, d.loc[x])


@kernel
def _link(d, s, x, a):  # pragma: no cover
    """Serve customer x just after node a (links only)."""
    r = s.route[a]
    b = s.succ[a]
    s.succ[a] = x
    s.pred[x] = a
    s.succ[x] = b
    s.pred[b] = x
    s.route[x] = r
    s.obj[0] -= d.priority[d.loc[x]]
    if d.chg_w[0] > 0:
        s.obj[1] -= dropped_at(d, d.loc[x])


@kernel
def insert(d, s, x, a):  # pragma: no cover
    """Serve customer x just after node a."""
    _link(d, s, x, a)
    refresh_from(d, s, s.route[a], a)


@kernel
def insert_order(d, s, p, a, b):  # pragma: no cover
    """Serve pick p just after node a and its drop just after node b (b == a: right after p)."""
    _link(d, s, p, a)
    _link(d, s, d.dlv[p], p if b == a else b)
    refresh_from(d, s, s.route[a], a)


@inline
def fits_between(d, s, a, x, b, pace):  # pragma: no cover
    """Is the route (driven at ``pace``) on time with x served between its adjacent nodes a and b?"""
    tx = arrive(d, s.ts[a], a, x, pace)
    return tx <= d.due[x] + EPS and joins(d, s, tx, x, b, pace)


@inline
def room_after(d, s, r, a, w0, w1, w2):  # pragma: no cover
    """With transport orders: is there room for (w0, w1, w2) more on board from node a of
    route r to its end?"""
    return within_cap(d, r, s.cm[a, 0] + w0, s.cm[a, 1] + w1, s.cm[a, 2] + w2)


@kernel
def blink_gap(log_keep):  # pragma: no cover
    """Positions to take before the next blink: geometric with P(blink) = 1 - e^log_keep."""
    if log_keep == 0.0:
        return 1 << 62
    return int(np.log(1.0 - np.random.random()) / log_keep)


@inline
def scan_route(d, s, r, x, best, best_delta, gap, log_keep, arrays, timed, paired, soft, changing):  # pragma: no cover
    """:func:`best_insertion`'s scan of route r's positions for customer x: the cheapest
    (node, delta) so far and the blink countdown, carried on."""
    lx = d.loc[x]
    w0 = d.demand[lx, 0]
    w1 = d.demand[lx, 1]
    w2 = d.demand[lx, 2]
    pinned = d.pin[lx]
    limited = d.v_maxdist[r] < np.inf
    pace = d.v_pace[r]
    a = d.cost.shape[0] + 2 * r  # the node before position i (walked along the links without arrays)
    h0 = 0.0
    h1 = 0.0
    h2 = 0.0
    for i in range(s.rlen[r] + 1):
        if arrays:
            a = s.at[r, i]
        if pinned >= 0:
            # A drop alone: everything up to it carries its order, so the most on board
            # up to a must fit; past the first node that does not, nothing can.
            h0 = max(h0, s.cl[a, 0])
            h1 = max(h1, s.cl[a, 1])
            h2 = max(h2, s.cl[a, 2])
            if not within_cap(d, r, h0, h1, h2):
                break
        b = -1 if arrays else s.succ[a]
        gap -= 1
        if gap < 0:
            gap = blink_gap(log_keep)
            a = b
            continue
        if arrays:
            b = s.at[r, i + 1]
            la = s.at_loc[r, i]
            lb = s.at_loc[r, i + 1]
            leg = s.arc[r, i]
        else:
            la = d.loc[a]
            lb = d.loc[b]
            leg = d.cost[la, lb]
        delta = d.cost_t[lx, la] + d.cost[lx, lb] - leg
        if soft:
            delta += late_at(d, s.ts[a], a, x, pace)
        if changing:
            delta += change_at(d, r, a, x, b)
        if delta < best_delta and (
            not limited or dist_ok(d, s, r, d.dist[la, lx] + d.dist[lx, lb] - d.dist[la, lb])
        ) and (not timed or fits_between(d, s, a, x, b, pace)) and (
                not paired or room_after(d, s, r, a, w0, w1, w2)):
            best_delta = delta
            best = a
        a = b
    return best, best_delta, gap


@kernel
def best_insertion(d, s, x, log_keep, n_empty, empties):  # pragma: no cover
    """Cheapest feasible node to insert customer x after (-1: none), and its delta.

    Each position is skipped with SISR's blink rate, given as ``log_keep``, the log of
    the chance to keep a position (0: no blinks; the caller takes the log once, not once
    a customer); the gaps between blinks are drawn geometrically, one random number per
    blink."""
    m = d.cost.shape[0]
    lx = d.loc[x]
    w0 = d.demand[lx, 0]
    w1 = d.demand[lx, 1]
    w2 = d.demand[lx, 2]
    best = -1
    best_delta = NO_WAY  # never a place whose legs no path drives (an AGV that cannot reach x)
    timed = d.timed[0]
    paired = d.paired[0]
    soft = d.soft[0]
    changing = d.chg_w[0] > 0
    gap = blink_gap(log_keep)
    pinned = d.pin[lx]
    # A solution that keeps its routes as arrays by position (the annealing's) is scanned
    # along them: independent loads instead of a chain of links. The same nodes in the
    # same order and the same sums, so the same answer either way. Where only the legs'
    # cost and distance price a position, a bare loop over the arrays (the fleets' and
    # CVRP's hot loop; the general scan's flags cost it 2-7%).
    arrays = by_position(s)
    plain = arrays and not (timed or paired or soft or changing)
    for r in range(d.v_cap.shape[0]):
        if s.rlen[r] == 0 or not (paired or fits(d, s, r, w0, w1, w2)) or (pinned >= 0 and r != pinned):
            continue
        if not plain:
            best, best_delta, gap = scan_route(d, s, r, x, best, best_delta, gap, log_keep,
                                                arrays, timed, paired, soft, changing)
            continue
        limited = d.v_maxdist[r] < np.inf
        for i in range(s.rlen[r] + 1):
            gap -= 1
            if gap < 0:
                gap = blink_gap(log_keep)
                continue
            la = s.at_loc[r, i]
            lb = s.at_loc[r, i + 1]
            delta = d.cost_t[lx, la] + d.cost[lx, lb] - s.arc[r, i]
            if delta < best_delta and (
                    not limited or dist_ok(d, s, r, d.dist[la, lx] + d.dist[lx, lb] - d.dist[la, lb])):
                best_delta = delta
                best = s.at[r, i]
    if pinned >= 0 and s.rlen[pinned] == 0:  # its vehicle's empty route, whatever the class
        n_empty = 1
        empties[0] = m + 2 * pinned
    for q in range(n_empty):
        a = empties[q]
        r = s.route[a]
        if not fits(d, s, r, w0, w1, w2) or (pinned >= 0 and r != pinned):
            continue
        delta = into_empty(d, s, r, x, timed, soft, changing)
        if delta < best_delta:
            best_delta = delta
            best = a
    return best, best_delta


@inline
def into_empty(d, s, r, x, timed, soft, changing):  # pragma: no cover
    """The delta of customer x alone on route r, empty (inf where its distance limit or the
    clock forbids it; its capacity is the caller's to check)."""
    a = d.cost.shape[0] + 2 * r
    b = a + 1
    delta = c(d, a, x) + c(d, x, b)
    if soft:
        delta += late_at(d, s.ts[a], a, x, d.v_pace[r])
    if changing:
        delta += change_at(d, r, a, x, b)
    if dist_ok(d, s, r, dd(d, a, x) + dd(d, x, b)) and (not timed or fits_between(d, s, a, x, b, d.v_pace[r])):
        return delta
    return np.inf


@kernel
def best_order_insertion(d, s, p, log_keep, n_empty, empties):  # pragma: no cover
    """Cheapest feasible places for a transport order: (a, b, delta), its pick to go after
    node a and its drop after node b (b == a: right after the pick); a = -1: none.

    For each a (blinked as in :func:`best_insertion`) b walks forwards while the load
    between the two (raised by the order's) fits and the pushed service starts stay in
    their windows: once either fails, no later b can succeed."""
    m = d.cost.shape[0]
    q = d.dlv[p]
    w0 = d.demand[p, 0]
    w1 = d.demand[p, 1]
    w2 = d.demand[p, 2]
    best_a = -1
    best_b = -1
    best_delta = NO_WAY  # never a place whose legs no path drives (an AGV that cannot reach x)
    timed = d.timed[0]
    soft = d.soft[0]
    changing = d.chg_w[0] > 0
    gap = blink_gap(log_keep)
    for r in range(d.v_cap.shape[0]):
        if s.rlen[r] == 0:
            continue
        pace = d.v_pace[r]
        a = m + 2 * r
        end = a + 1
        while a != end:
            sa = s.succ[a]
            gap -= 1
            if gap < 0:
                gap = blink_gap(log_keep)
                a = sa
                continue
            h0 = s.cl[a, 0]
            h1 = s.cl[a, 1]
            h2 = s.cl[a, 2]
            if not within_cap(d, r, h0 + w0, h1 + w1, h2 + w2):
                a = sa
                continue
            tp = 0.0
            if timed:
                tp = arrive(d, s.ts[a], a, p, pace)
                if tp > d.due[p] + EPS:
                    a = sa
                    continue
            pick = c(d, a, p) + c(d, p, sa) - c(d, a, sa)
            if soft:
                pick += late_cost(d, p, tp)
            if changing:  # an order's change is priced at its pick
                pick += change_at(d, r, a, p, sa)
            if pick >= best_delta:
                # Where costs keep the triangle inequality the drop adds no less than 0
                # wherever it goes, so no b can do better: skipping is exact there (Li &
                # Lim plans hash the same), a sound guess on the warehouse's handling
                # costs. A step on 400 pallets and 30 AGVs: 1.5 ms -> 1.0 ms.
                a = sa
                continue
            pick_dist = dd(d, a, p) + dd(d, p, sa) - dd(d, a, sa)
            # The drop right after the pick.
            delta = c(d, a, p) + c(d, p, q) + c(d, q, sa) - c(d, a, sa)
            if soft:
                delta += late_cost(d, p, tp) + late_at(d, tp, p, q, pace)
            if changing:
                delta += change_at(d, r, a, p, sa)
            if delta < best_delta and dist_ok(d, s, r, dd(d, a, p) + dd(d, p, q) + dd(d, q, sa) - dd(d, a, sa)):
                if not timed or _drop_fits(d, s, tp, p, q, sa, pace):
                    best_delta = delta
                    best_a = a
                    best_b = a
            # The drop after a later node b.
            t = tp
            prev = p
            b = sa
            while b != end:
                h0 = max(h0, s.cl[b, 0])
                h1 = max(h1, s.cl[b, 1])
                h2 = max(h2, s.cl[b, 2])
                if not within_cap(d, r, h0 + w0, h1 + w1, h2 + w2):
                    break
                if timed:
                    t = arrive(d, t, prev, b, pace)
                    if t > d.due[b] + EPS:
                        break
                sb = s.succ[b]
                delta = pick + c(d, b, q) + c(d, q, sb) - c(d, b, sb)
                if soft:
                    delta += late_at(d, t, b, q, pace)
                if delta < best_delta and dist_ok(d, s, r, pick_dist + dd(d, b, q) + dd(d, q, sb) - dd(d, b, sb)):
                    if not timed or _drop_fits(d, s, t, b, q, sb, pace):
                        best_delta = delta
                        best_a = a
                        best_b = b
                prev = b
                b = sb
            a = sa
    for k in range(n_empty):
        a = empties[k]
        r = s.route[a]
        if not fits(d, s, r, w0, w1, w2):
            continue
        e = a + 1
        delta = c(d, a, p) + c(d, p, q) + c(d, q, e) - c(d, a, e)
        tp = arrive(d, s.ts[a], a, p, d.v_pace[r]) if timed else 0.0
        if soft:
            delta += late_cost(d, p, tp) + late_at(d, tp, p, q, d.v_pace[r])
        if changing:
            delta += change_at(d, r, a, p, e)
        if delta < best_delta and dist_ok(d, s, r, dd(d, a, p) + dd(d, p, q) + dd(d, q, e) - dd(d, a, e)):
            if not timed or (tp <= d.due[p] + EPS and _drop_fits(d, s, tp, p, q, e, d.v_pace[r])):
                best_delta = delta
                best_a = a
                best_b = a
    return best_a, best_b, best_delta


@inline
def late_at(d, t, a, x, pace):  # pragma: no cover
    """Soft windows: the lateness cost of x served right after node a, whose service
    started at t. What x's insertion pushes later is left to the route's exact cost, which
    every annealing step compares (and the fleet colony's descents, on soft windows)."""
    return late_cost(d, x, arrive(d, t, a, x, pace))


@inline
def _drop_fits(d, s, t, prev, q, nxt, pace):  # pragma: no cover
    """After ``prev`` (service started at t), is drop q on time, and the rest of the route from ``nxt``?"""
    tq = arrive(d, t, prev, q, pace)
    return tq <= d.due[q] + EPS and joins(d, s, tq, q, nxt, pace)
