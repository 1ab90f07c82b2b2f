"""Multi-route solutions on cost matrices: state and route aggregates.

*Places* are matrix indices: customers and terminals (where vehicles start and end).
A solution is a set of doubly linked routes over *nodes*: a customer's node is its
place; route r owns two sentinel nodes, its start ``S_r = M + 2r`` and end
``E_r = M + 2r + 1`` (M places), whose places are the vehicle's start and end
(``FleetData.loc``). Every route always exists; an empty one is ``S_r -> E_r``.

Per node, ``refresh`` keeps prefix sums along its route (load, distance, cost, and the
reversed cost and distance for segment reversal), so a move is priced from a few
lookups, like the segment concatenation of HGS/PyVRP. Where time windows or shifts bind
(``FleetData.timed``) it also keeps each node's earliest service start (``ts``, from the
route's start) and latest one (``tl``, from its end: the rest of the route stays on
time), so inserting a node anywhere is checked in O(1) and a move that rearranges a
run of nodes walks only that run (:func:`walk`, :func:`joins`). The congestion routes cause each
other is priced into the leg costs by the caller (``service.planning.fleet``), so a
plan's cost is the sum of its legs. Pure numerics: numpy and numba only.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

EPS = 1e-9
# Unreachable legs cost UNREACHABLE (finite, so deltas never become inf - inf). No
# plan's sums reach 1e15 (service.domain.problem refuses such requests), so a leg or an
# insertion that costs NO_WAY or more drives a leg no path drives.
UNREACHABLE = 1e18
NO_WAY = 1e17

# The kernels run without numba's reference counting (``_nrt=False``): every helper
# reads a dozen arrays out of the state tuples, and counting those references cost
# about a microsecond per call, 20x the work itself. Without NRT a kernel cannot
# allocate (numba refuses to compile one that tries), so scratch space is passed in.
kernel = nb.njit(cache=True, nogil=True, _nrt=False)
inline = nb.njit(cache=True, nogil=True, _nrt=False, inline="always")


class FleetData(NamedTuple):
    """A capacitated multi-route problem on M places and K vehicles (fixed dtypes).

    ``demand`` columns are (weight, size, items); ``v_cap`` the same, ``inf`` where a
    dimension is unlimited. ``priority`` > 0 marks the customers to plan (0 for
    terminals and for customers left out before the search).
    """

    cost: np.ndarray  # (M, M) float64 leg cost
    # ... transposed (C-contiguous): an insertion scan prices cost[a, x] for every position a
    # of a customer x, a column of cost (a cache line per position); as cost_t[x, a] it reads
    # one row, as it reads cost[x, b] for the leg out of x.
    cost_t: np.ndarray  # (M, M) float64
    dist: np.ndarray  # (M, M) float64 leg distance (for max_distance)
    demand: np.ndarray  # (M, 3) float64
    priority: np.ndarray  # (M,) float64
    loc: np.ndarray  # (M + 2K,) int32 place of each node
    v_cap: np.ndarray  # (K, 3) float64
    v_maxdist: np.ndarray  # (K,) float64
    v_class: np.ndarray  # (K,) int32 vehicles alike share a class
    time: np.ndarray  # (M, M) float64 travel time; (1, 1) where nothing is timed
    ready: np.ndarray  # (M + 2K,) earliest service start per node (a start sentinel: its shift's start)
    due: np.ndarray  # (M + 2K,) latest service start per node (an end sentinel: its shift's end)
    svc: np.ndarray  # (M + 2K,) service time per node
    timed: np.ndarray  # (1,) bool: windows or shifts bind, so the kernels keep the clock
    v_pace: np.ndarray  # (K,) float64 each vehicle's travel time per unit of ``time`` (1 / its speed)
    dlv: np.ndarray  # (M,) int32 a transport order's pick: the place of its drop; -1 otherwise
    pck: np.ndarray  # (M,) int32 a transport order's drop: the place of its pick; -1 otherwise
    paired: np.ndarray  # (1,) bool: transport orders, so load on board rises and falls along a route
    pin: np.ndarray  # (M,) int32 the vehicle that must serve a customer (the drop of an order it has on board); -1: any
    v_load0: np.ndarray  # (K, 3) on board at each vehicle's start (orders it carries, dropped on its route)
    late_w: np.ndarray  # (M + 2K,) soft windows: cost per unit of time service starts after soft_due
    soft_due: np.ndarray  # (M + 2K,) ... the due it is late after (inf: none)
    soft: np.ndarray  # (1,) bool: some node has a soft window, so a route's cost holds its lateness
    base_v: np.ndarray  # (M,) int32 the vehicle a customer had in the baseline plan; -1: none (new)
    base_i: np.ndarray  # (M,) int32 ... and its rank on that vehicle's baseline route
    chg_w: np.ndarray  # (1,) float64 change penalty: per customer on another vehicle or unserved, half per one reordered


class Sol(NamedTuple):
    """One solution; every array is updated in place by the kernels."""

    succ: np.ndarray  # (V,) int32
    pred: np.ndarray  # (V,) int32
    route: np.ndarray  # (V,) int32, -1: customer not served
    pos: np.ndarray  # (V,) int32 position in its route (start sentinel 0)
    cl: np.ndarray  # (V, 3) load from the start up to and including the node
    cd: np.ndarray  # (V,) distance from the start to the node
    cdr: np.ndarray  # (V,) the same arcs' distance backwards
    cc: np.ndarray  # (V,) cost from the start to the node
    ccr: np.ndarray  # (V,) the same arcs' cost backwards
    load: np.ndarray  # (K, 3)
    rdist: np.ndarray  # (K,)
    rcost: np.ndarray  # (K,) sum of leg costs (and its lateness with soft windows, its change penalty with a baseline)
    rlen: np.ndarray  # (K,) int32 customers on the route
    obj: np.ndarray  # (2,) unserved priority; the change penalty of the baseline's customers unserved
    ts: np.ndarray  # (V,) earliest service start at the node (timed problems)
    tl: np.ndarray  # (V,) latest service start at the node that keeps the rest on time
    cm: np.ndarray  # (V, 3) most on board from the node to its route's end (problems with transport orders)
    tails: np.ndarray  # (V,) int32 scratch of a route's order count against its baseline (change penalty)
    # Each route as arrays by position (0: its start sentinel, rlen + 1: its end), kept by
    # the refreshes beside the links, in the annealing's solution only (K x L each: the
    # ants' would cost as much again per ant): an insertion scan reads them in order
    # instead of chasing links, twice as fast per position (bench/RESULTS.md). (1, 1) where
    # a solution has none.
    at: np.ndarray  # (K, L) int32 the node at each position
    at_loc: np.ndarray  # (K, L) int32 ... its place
    arc: np.ndarray  # (K, L) float64 cost of the leg from each position to the next


def make_data(
    cost: np.ndarray,
    dist: np.ndarray,
    demand: np.ndarray,
    priority: np.ndarray,
    v_start: np.ndarray,
    v_end: np.ndarray,
    v_cap: np.ndarray,
    v_maxdist: np.ndarray,
    moving: np.ndarray | None = None,
    time: np.ndarray | None = None,
    ready: np.ndarray | None = None,
    due: np.ndarray | None = None,
    service: np.ndarray | None = None,
    v_shift: np.ndarray | None = None,
    v_speed: np.ndarray | None = None,
    drop_of: np.ndarray | None = None,
    pin: np.ndarray | None = None,
    v_load0: np.ndarray | None = None,
    late_weight: np.ndarray | None = None,
    soft_due: np.ndarray | None = None,
    base_vehicle: np.ndarray | None = None,
    base_rank: np.ndarray | None = None,
    change_penalty: float = 0.0,
) -> FleetData:
    """Check and pack a problem. ``moving`` marks vehicles that drive from their start to
    their end even with no customer (cargo on board, stops already committed): their
    empty route costs its leg; any other's is parked, and free.

    Time (all optional): ``time`` (M, M) travel times, per place ``ready`` / ``due`` (the
    window service must start in) and ``service`` (its duration), per vehicle ``v_shift``
    (K, 2) (leaves its start no earlier, is back at its end no later) and ``v_speed`` (K,)
    (a leg takes ``time`` / speed). Without a window or a shift nothing is timed and the
    kernels keep no clock. Soft windows: per place ``late_weight`` (M,), the cost per unit
    of time its service starts after ``soft_due`` (M,); a route's cost then holds its
    lateness (at the earliest service starts, which no later start beats), and ``due``
    should leave such places free.

    Stable re-plans: ``base_vehicle`` (M,) names the vehicle each customer had in the
    plan being executed (-1: none) and ``base_rank`` (M,) its rank on that route. A
    route's cost then holds ``change_penalty`` per customer it took from another vehicle
    and half of it per customer of its own it serves out of the baseline's order (those
    outside a longest run kept in that order); a baseline customer left unserved costs
    it too (``Sol.obj[1]``, in :func:`plan_cost`). Each vehicle is then a class of its own.

    Transport orders: ``drop_of`` (M,) gives a pick's drop place (-1 for every other place).
    The pick and its drop are served by one vehicle, the pick first; the drop's ``demand``
    is the pick's negated, so a route's prefix loads are what it has on board, and
    capacity holds at every moment. An order a vehicle already carries is its load at the
    start (``v_load0`` (K, 3)) and a drop alone, ``pin``-ned (M,) to that vehicle.

    Raises
    ------
    ValueError
        Naming the array whose shape or values are wrong.
    """
    m = cost.shape[0]
    k = len(v_start)
    if cost.shape != (m, m) or dist.shape != (m, m):
        raise ValueError(f"cost and dist must be square and alike, got {cost.shape}, {dist.shape}")
    if demand.shape != (m, 3) or priority.shape != (m,):
        raise ValueError(f"demand must be ({m}, 3) and priority ({m},)")
    if k < 1 or v_end.shape != (k,) or v_cap.shape != (k, 3) or v_maxdist.shape != (k,):
        raise ValueError("vehicle arrays must describe the same K >= 1 vehicles")
    for name, places in (("v_start", v_start), ("v_end", v_end)):
        if places.min() < 0 or places.max() >= m:
            raise ValueError(f"{name} names places outside 0..{m - 1}")
    if (priority[np.concatenate([v_start, v_end])] > 0).any():
        raise ValueError("a vehicle terminal cannot also be a customer (priority > 0)")
    loc = np.empty(m + 2 * k, np.int32)
    loc[:m] = np.arange(m)
    loc[m::2] = v_start
    loc[m + 1 :: 2] = v_end
    shift = np.tile([-np.inf, np.inf], (k, 1)) if v_shift is None else np.asarray(v_shift, np.float64)
    ready = np.full(m, -np.inf) if ready is None else np.asarray(ready, np.float64)
    due = np.full(m, np.inf) if due is None else np.asarray(due, np.float64)
    service = np.zeros(m) if service is None else np.asarray(service, np.float64)
    if shift.shape != (k, 2) or ready.shape != (m,) or due.shape != (m,) or service.shape != (m,):
        raise ValueError(f"v_shift must be ({k}, 2) and ready, due, service ({m},)")
    if (ready > due).any() or (shift[:, 0] > shift[:, 1]).any() or (service < 0).any():
        raise ValueError("windows and shifts must have start <= end, service times be >= 0")
    late_w = np.zeros(m) if late_weight is None else np.asarray(late_weight, np.float64)
    s_due = np.full(m, np.inf) if soft_due is None else np.asarray(soft_due, np.float64)
    if late_w.shape != (m,) or s_due.shape != (m,) or (late_w < 0).any():
        raise ValueError(f"late_weight must be ({m},) and >= 0, soft_due ({m},)")
    soft = bool((late_w[np.isfinite(s_due)] > 0).any())
    timed = bool(np.isfinite(ready).any() or np.isfinite(due).any() or np.isfinite(shift).any() or soft)
    if timed and (time is None or time.shape != (m, m)):
        raise ValueError(f"windows and shifts need a ({m}, {m}) time matrix")
    speed = np.ones(k) if v_speed is None else np.asarray(v_speed, np.float64)
    if speed.shape != (k,) or not (speed > 0).all():
        raise ValueError(f"v_speed must be ({k},) and > 0")
    dlv, pck = _pairs(drop_of, demand, priority, m)
    pin = np.full(m, -1, np.int32) if pin is None else np.asarray(pin, np.int32)
    load0 = np.zeros((k, 3)) if v_load0 is None else np.asarray(v_load0, np.float64)
    if pin.shape != (m,) or pin.max(initial=-1) >= k or load0.shape != (k, 3):
        raise ValueError(f"pin must be ({m},) with vehicles below {k} or -1, v_load0 ({k}, 3)")
    if ((pin >= 0) & ((dlv >= 0) | (pck >= 0) | (demand > 0).any(axis=1))).any():
        raise ValueError("only a drop alone (an order on board: demand <= 0) is pinned to a vehicle")
    if (load0 > v_cap + EPS).any():
        raise ValueError("a vehicle carries more at its start than its capacity")
    base_v = np.full(m, -1, np.int32) if base_vehicle is None else np.asarray(base_vehicle, np.int32)
    base_i = np.zeros(m, np.int32) if base_rank is None else np.asarray(base_rank, np.int32)
    if base_v.shape != (m,) or base_i.shape != (m,) or base_v.max(initial=-1) >= k or change_penalty < 0:
        raise ValueError(f"base_vehicle and base_rank must be ({m},) with vehicles below {k} or -1, "
                         "change_penalty >= 0")
    changing = change_penalty > 0 and bool((base_v >= 0).any())
    keys = np.column_stack([v_start, v_end, v_cap, v_maxdist, shift, speed])
    _, v_class = np.unique(keys, axis=0, return_inverse=True)
    if changing:  # alike vehicles are not interchangeable: their baseline stops differ
        v_class = np.arange(k)
    big = np.float64(UNREACHABLE)
    terminals = np.unique(np.concatenate([v_start, v_end]))

    def clean(a: np.ndarray) -> np.ndarray:
        a = np.where(np.isfinite(a), a, big)
        kept = a[v_start, v_end]
        # An arc between two terminals is a parked vehicle (an empty route): free.
        a[np.ix_(terminals, terminals)] = 0.0
        if moving is not None:
            a[v_start[moving], v_end[moving]] = kept[moving]
        return np.ascontiguousarray(a, np.float64)
    node_ready = np.concatenate([ready, np.repeat(shift[:, 0], 2)])
    node_ready[m + 1::2] = -np.inf  # an end sentinel: any time before its shift's end
    node_due = np.concatenate([due, np.repeat(shift[:, 1], 2)])
    node_svc = np.concatenate([service, np.zeros(2 * k)])
    cost = clean(cost)
    return FleetData(
        cost=cost, cost_t=np.ascontiguousarray(cost.T), dist=clean(dist),
        demand=np.ascontiguousarray(demand, np.float64),
        priority=np.ascontiguousarray(priority, np.float64),
        loc=loc, v_cap=np.ascontiguousarray(v_cap, np.float64),
        v_maxdist=np.ascontiguousarray(v_maxdist, np.float64),
        v_class=v_class.astype(np.int32).reshape(-1),
        time=np.ascontiguousarray(np.where(np.isfinite(time), time, big), np.float64) if timed else np.zeros((1, 1)),
        ready=node_ready, due=node_due, svc=node_svc, timed=np.array([timed]), v_pace=1.0 / speed,
        dlv=dlv, pck=pck, paired=np.array([bool((dlv >= 0).any() or (pin >= 0).any())]),
        pin=pin, v_load0=np.ascontiguousarray(load0),
        late_w=np.concatenate([np.where(np.isfinite(s_due), late_w, 0.0), np.zeros(2 * k)]),
        soft_due=np.concatenate([np.where(np.isfinite(s_due), s_due, big), np.full(2 * k, big)]), soft=np.array([soft]),
        base_v=base_v, base_i=base_i, chg_w=np.array([float(change_penalty) if changing else 0.0]),
    )


def _pairs(drop_of: np.ndarray | None, demand: np.ndarray, priority: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(dlv, pck): each pick's drop and each drop's pick, -1 elsewhere, checked."""
    dlv = np.full(m, -1, np.int32) if drop_of is None else np.asarray(drop_of, np.int32)
    if dlv.shape != (m,) or dlv.max(initial=-1) >= m:
        raise ValueError(f"drop_of must be ({m},) with places below {m} or -1")
    pck = np.full(m, -1, np.int32)
    picks = np.flatnonzero(dlv >= 0)
    drops = dlv[picks]
    pck[drops] = picks
    if len(np.unique(drops)) != len(drops) or (dlv[drops] >= 0).any() or (drops == picks).any():
        raise ValueError("each drop belongs to one pick and is not itself a pick")
    if not np.allclose(demand[drops], -demand[picks]) or ((priority[picks] > 0) != (priority[drops] > 0)).any():
        raise ValueError("a drop's demand must be its pick's negated, and both planned or neither")
    return dlv, pck


# Routes with room a greedy recreate prices its customers on at most (route_search).
GREEDY_ROUTES = 8


class Scratch(NamedTuple):
    """Working space of the kernels, made once per solve."""

    seen: np.ndarray  # (K,) bool
    ruined: np.ndarray  # (K,) bool
    empties: np.ndarray  # (K,) int32
    perm: np.ndarray  # (K,) int32
    pending: np.ndarray  # (2n,) int32
    keys: np.ndarray  # (2n,) float64
    # The greedy recreate's table: per pending customer and route with room (at most
    # GREEDY_ROUTES), the cheapest insertion's delta and the node it follows.
    g_delta: np.ndarray  # (2n, GREEDY_ROUTES) float64
    g_place: np.ndarray  # (2n, GREEDY_ROUTES) int32
    mark: np.ndarray  # (V,) bool
    w: np.ndarray  # (n + M,) float64 roulette weights
    touched: np.ndarray  # (K,) bool: routes a ruin-and-recreate step has changed
    trail: np.ndarray  # (K,) int32 ... in the order they were first changed
    seq: np.ndarray  # (V,) int32 their nodes before the change, route after route
    seq_at: np.ndarray  # (K + 1,) int32 where each touched route's nodes start in seq
    room: np.ndarray  # (3,) float64: the most room any route has left, per capacity dimension
    least: np.ndarray  # (3,) float64: the least demand of a recreate's customers, per dimension


def new_scratch(data: FleetData) -> Scratch:
    m, k, v = data.cost.shape[0], data.v_cap.shape[0], data.loc.shape[0]
    return Scratch(
        seen=np.zeros(k, np.bool_),
        ruined=np.zeros(k, np.bool_), empties=np.zeros(k, np.int32), perm=np.zeros(k, np.int32),
        pending=np.zeros(2 * m, np.int32), keys=np.zeros(2 * m), g_delta=np.zeros((2 * m, GREEDY_ROUTES)),
        g_place=np.zeros((2 * m, GREEDY_ROUTES), np.int32), mark=np.zeros(v, np.bool_),
        w=np.zeros(2 * m + 16),
        touched=np.zeros(k, np.bool_), trail=np.zeros(k, np.int32), seq=np.zeros(v, np.int32),
        seq_at=np.zeros(k + 1, np.int32), room=np.zeros(3), least=np.zeros(3),
    )


def route_slots(data: FleetData) -> int:
    """Positions a route may take: every customer (a drop is one too) and its two sentinels."""
    return int((data.priority > 0).sum()) + 2


def new_sol(data: FleetData, by_position: bool = False) -> Sol:
    """An empty solution: every route S_r -> E_r, no customer served; ``by_position``: with
    its routes' arrays by position too (the one a ruin-and-recreate chain searches from)."""
    m, k = data.cost.shape[0], data.v_cap.shape[0]
    slots = (k, route_slots(data)) if by_position else (1, 1)
    v = m + 2 * k
    s = Sol(
        succ=np.full(v, -1, np.int32), pred=np.full(v, -1, np.int32), route=np.full(v, -1, np.int32),
        pos=np.zeros(v, np.int32), cl=np.zeros((v, 3)), cd=np.zeros(v), cdr=np.zeros(v),
        cc=np.zeros(v), ccr=np.zeros(v),
        load=np.zeros((k, 3)), rdist=np.zeros(k), rcost=np.zeros(k), rlen=np.zeros(k, np.int32),
        obj=np.zeros(2),
        ts=np.zeros(v if data.timed[0] else 1), tl=np.zeros(v if data.timed[0] else 1),  # untimed: nothing to copy
        cm=np.zeros((v if data.paired[0] else 1, 3)),
        tails=np.zeros(v if data.chg_w[0] > 0 else 1, np.int32),
        at=np.zeros(slots, np.int32), at_loc=np.zeros(slots, np.int32), arc=np.zeros(slots),
    )
    clear(data, s)
    return s


# ------------------------------------------------------------------ kernels


@kernel
def clear(d, s):  # pragma: no cover - compiled
    """Reset to the empty solution (every customer unserved)."""
    m = d.cost.shape[0]
    k = d.v_cap.shape[0]
    s.route[:] = -1
    s.succ[:] = -1
    s.pred[:] = -1
    s.obj[0] = d.priority.sum()
    s.obj[1] = unserved_changes(d, s)
    for r in range(k):
        a = m + 2 * r
        s.succ[a] = a + 1
        s.pred[a + 1] = a
        s.route[a] = r
        s.route[a + 1] = r
        refresh(d, s, r)


@inline
def c(d, a, b):  # pragma: no cover
    """Cost of the arc between nodes a -> b."""
    return d.cost[d.loc[a], d.loc[b]]


@inline
def dd(d, a, b):  # pragma: no cover
    return d.dist[d.loc[a], d.loc[b]]


@inline
def legs_only(d):  # pragma: no cover
    """Is a route's cost the sum of its legs (no soft windows' lateness, no change penalty)?"""
    return not d.soft[0] and d.chg_w[0] <= 0


@inline
def by_position(s):  # pragma: no cover
    """Does solution s keep its routes as arrays by position (Sol.at)?"""
    return s.at.shape[1] > 1


@kernel
def refresh(d, s, r):  # pragma: no cover
    """Recompute route r's prefix sums and totals from its links."""
    x = d.cost.shape[0] + 2 * r
    s.pos[x] = 0
    if by_position(s):
        s.at[r, 0] = x
        s.at_loc[r, 0] = d.loc[x]
    s.cl[x, 0] = d.v_load0[r, 0]
    s.cl[x, 1] = d.v_load0[r, 1]
    s.cl[x, 2] = d.v_load0[r, 2]
    s.cd[x] = 0.0
    s.cdr[x] = 0.0
    s.cc[x] = 0.0
    s.ccr[x] = 0.0
    refresh_from(d, s, r, x)


@kernel
def refresh_from(d, s, r, x):  # pragma: no cover
    """Recompute route r's prefix sums after node x and its totals, where nothing up to
    and including x has changed (an insertion after x, a removal of what followed it).
    The sums after x are the same as :func:`refresh`'s, bit for bit. Times and peaks
    depend on the whole route and are recomputed whole."""
    end = d.cost.shape[0] + 2 * r + 1
    k = s.pos[x]
    positions = by_position(s)
    while x != end:
        y = s.succ[x]
        k += 1
        lx = d.loc[x]
        ly = d.loc[y]
        s.pos[y] = k
        s.route[y] = r
        if positions:
            s.at[r, k] = y
            s.at_loc[r, k] = ly
            s.arc[r, k - 1] = d.cost[lx, ly]
        for q in range(3):
            s.cl[y, q] = s.cl[x, q] + d.demand[ly, q]
        s.cd[y] = s.cd[x] + d.dist[lx, ly]
        s.cdr[y] = s.cdr[x] + d.dist[ly, lx]
        s.cc[y] = s.cc[x] + d.cost[lx, ly]
        s.ccr[y] = s.ccr[x] + d.cost[ly, lx]
        x = y
    for q in range(3):
        s.load[r, q] = s.cl[end, q]
    s.rdist[r] = s.cd[end]
    s.rcost[r] = s.cc[end]
    s.rlen[r] = k - 1
    if d.timed[0]:
        _refresh_times(d, s, r)
    if d.paired[0]:
        _refresh_peaks(d, s, r)
    if d.chg_w[0] > 0:
        s.rcost[r] += route_changes(d, s, r)


@kernel
def route_changes(d, s, r):  # pragma: no cover
    """Change penalty: route r's customers from another vehicle's baseline route, and half
    for each of its own baseline customers outside a longest run it keeps in the
    baseline's order (patience sorting over their baseline ranks: O(len log len))."""
    x = s.succ[d.cost.shape[0] + 2 * r]
    end = d.cost.shape[0] + 2 * r + 1
    moved = 0
    own = 0
    run = 0  # length of the longest increasing run of baseline ranks so far
    while x != end:
        v = d.base_v[d.loc[x]]
        if v >= 0 and v != r:
            moved += 1
        elif v == r:
            own += 1
            rank = d.base_i[d.loc[x]]
            lo = 0
            hi = run
            while lo < hi:  # the first tail >= rank
                mid = (lo + hi) // 2
                if s.tails[mid] < rank:
                    lo = mid + 1
                else:
                    hi = mid
            s.tails[lo] = rank
            if lo == run:
                run += 1
        x = s.succ[x]
    return d.chg_w[0] * (moved + 0.5 * (own - run))


@kernel
def unserved_changes(d, s):  # pragma: no cover
    """Change penalty of the baseline's customers that ``s`` leaves unserved (``Sol.obj[1]``)."""
    total = 0.0
    if d.chg_w[0] > 0:
        for x in range(d.cost.shape[0]):
            if s.route[x] < 0:
                total += dropped_at(d, x)
    return total


@inline
def dropped_at(d, x):  # pragma: no cover
    """Change penalty of place x left unserved: a stop of the baseline's is moved off its
    vehicle (0 for a place not planned, or new)."""
    if d.priority[x] > 0 and d.base_v[x] >= 0:
        return d.chg_w[0]
    return 0.0


@inline
def change_at(d, r, a, x, b):  # pragma: no cover
    """Change penalty of customer x served on route r between adjacent nodes a and b:
    the whole penalty off its baseline vehicle, half where a or b puts it out of its
    baseline order there (the route's exact count is left to its cost)."""
    v = d.base_v[d.loc[x]]
    if v < 0:
        return 0.0
    if v != r:
        return d.chg_w[0]
    rank = d.base_i[d.loc[x]]
    la = d.loc[a]
    lb = d.loc[b]
    if (a < d.cost.shape[0] and d.base_v[la] == r and d.base_i[la] > rank) or (
            b < d.cost.shape[0] and d.base_v[lb] == r and d.base_i[lb] < rank):
        return 0.5 * d.chg_w[0]
    return 0.0


@kernel
def _refresh_peaks(d, s, r):  # pragma: no cover
    """Route r's most on board from each node to its end (backwards)."""
    m = d.cost.shape[0]
    x = m + 2 * r + 1
    for q in range(3):
        s.cm[x, q] = s.cl[x, q]
    while x != m + 2 * r:
        p = s.pred[x]
        for q in range(3):
            s.cm[p, q] = max(s.cl[p, q], s.cm[x, q])
        x = p


@kernel
def _refresh_times(d, s, r):  # pragma: no cover
    """Route r's earliest (forwards) and latest (backwards) service starts."""
    m = d.cost.shape[0]
    x = m + 2 * r
    end = x + 1
    pace = d.v_pace[r]
    s.ts[x] = d.ready[x]
    while x != end:
        y = s.succ[x]
        s.ts[y] = arrive(d, s.ts[x], x, y, pace)
        x = y
    s.tl[end] = d.due[end]
    while x != m + 2 * r:
        p = s.pred[x]
        s.tl[p] = min(d.due[p], s.tl[x] - pace * d.time[d.loc[p], d.loc[x]] - d.svc[p])
        x = p
    if d.soft[0]:
        s.rcost[r] = s.cc[end] + route_lateness(d, s, r)


@inline
def late_cost(d, x, t):  # pragma: no cover
    """Soft windows: what node x costs when its service starts at t."""
    return d.late_w[x] * max(0.0, t - d.soft_due[x])


@kernel
def route_lateness(d, s, r):  # pragma: no cover
    """Soft windows: route r's cost of lateness at its earliest service starts."""
    x = d.cost.shape[0] + 2 * r
    end = x + 1
    late = 0.0
    while x != end:
        late += late_cost(d, x, s.ts[x])
        x = s.succ[x]
    return late


@inline
def arrive(d, t, a, b, pace):  # pragma: no cover
    """When service can start at node b after a's started at t (waiting for b's window),
    driven by a vehicle of that ``pace``."""
    return max(d.ready[b], t + d.svc[a] + pace * d.time[d.loc[a], d.loc[b]])


@kernel
def walk(d, s, t, prev, first, last, rev, pace):  # pragma: no cover
    """Service start at ``last`` when the run first..last of a route (along succ, or pred
    with ``rev``) follows node ``prev`` whose service started at t, driven at ``pace``;
    inf where a node of the run would miss its window."""
    x = first
    while True:
        t = arrive(d, t, prev, x, pace)
        if t > d.due[x] + EPS:
            return np.inf
        if x == last:
            return t
        prev = x
        x = s.pred[x] if rev else s.succ[x]


@inline
def joins(d, s, t, prev, b, pace):  # pragma: no cover
    """After ``prev`` (service started at t; inf: already late), is b and the rest of its
    route on time, driven at ``pace`` (b's route's own, whose latest starts ``tl`` are)? A
    node with nothing due after it has an infinite latest start."""
    return t < np.inf and arrive(d, t, prev, b, pace) <= s.tl[b] + EPS


@kernel
def on_time(d, s, r):  # pragma: no cover
    """Is every node of route r inside its window (true where nothing is timed)?"""
    if not d.timed[0]:
        return True
    m = d.cost.shape[0]
    x = m + 2 * r
    while x != m + 2 * r + 1:
        x = s.succ[x]
        if s.ts[x] > d.due[x] + EPS:
            return False
    return True


@inline
def within_cap(d, r, l0, l1, l2):  # pragma: no cover
    """Does a load of (l0, l1, l2) stay within vehicle r's capacity?"""
    return l0 <= d.v_cap[r, 0] + EPS and l1 <= d.v_cap[r, 1] + EPS and l2 <= d.v_cap[r, 2] + EPS


@kernel
def fits(d, s, r, w0, w1, w2):  # pragma: no cover
    """Would route r's load plus (w0, w1, w2) stay within its vehicle's capacity?"""
    return within_cap(d, r, s.load[r, 0] + w0, s.load[r, 1] + w1, s.load[r, 2] + w2)


@inline
def partner(d, x):  # pragma: no cover
    """The other node of x's transport order (its drop or its pick); -1 for a customer alone."""
    return d.dlv[x] if d.dlv[x] >= 0 else d.pck[x]


@kernel
def dist_ok(d, s, r, extra):  # pragma: no cover
    """Would route r driving ``extra`` more stay within its vehicle's distance limit?"""
    return s.rdist[r] + extra <= d.v_maxdist[r] + EPS


@kernel
def plan_cost(s):  # pragma: no cover
    """The sum of the leg costs (and of the lateness, with soft windows, and the change
    penalty, with a baseline)."""
    return s.rcost.sum() + s.obj[1]


@kernel
def better(a_unserved, a_cost, b_unserved, b_cost):  # pragma: no cover
    """Lexicographic objective: less unserved priority first, then lower cost."""
    if a_unserved < b_unserved - EPS:
        return True
    if a_unserved > b_unserved + EPS:
        return False
    return a_cost < b_cost - EPS


@kernel
def _copy(src, dst):  # pragma: no cover
    """dst := src elementwise (a slice assignment may allocate a temporary)."""
    a = src.reshape(-1)
    b = dst.reshape(-1)
    for i in range(a.shape[0]):
        b[i] = a[i]


@kernel
def copy_sol(src, dst):  # pragma: no cover
    """dst := src; its arrays by position only from a src that has them (into a solution
    that has them from one that has not: :func:`take`)."""
    _copy(src.succ, dst.succ)
    _copy(src.pred, dst.pred)
    _copy(src.route, dst.route)
    _copy(src.pos, dst.pos)
    _copy(src.cl, dst.cl)
    _copy(src.cd, dst.cd)
    _copy(src.cdr, dst.cdr)
    _copy(src.cc, dst.cc)
    _copy(src.ccr, dst.ccr)
    _copy(src.load, dst.load)
    _copy(src.rdist, dst.rdist)
    _copy(src.rcost, dst.rcost)
    _copy(src.rlen, dst.rlen)
    _copy(src.obj, dst.obj)
    _copy(src.ts, dst.ts)
    _copy(src.tl, dst.tl)
    _copy(src.cm, dst.cm)
    if by_position(dst) and src.at.shape == dst.at.shape:
        for r in range(src.rlen.shape[0]):  # the positions in use only
            for i in range(src.rlen[r] + 2):
                dst.at[r, i] = src.at[r, i]
                dst.at_loc[r, i] = src.at_loc[r, i]
                dst.arc[r, i] = src.arc[r, i]


@kernel
def take(d, src, dst):  # pragma: no cover
    """dst := src, and dst's arrays by position from its links where src has none: each
    route refreshed, which writes them beside sums that come out the same, bit for bit."""
    copy_sol(src, dst)
    if by_position(dst) and not by_position(src):
        for r in range(dst.rlen.shape[0]):
            refresh(d, dst, r)


@kernel
def recount(d, s):  # pragma: no cover
    """Recompute the unserved priority and every route's sums from the links alone."""
    m = d.cost.shape[0]
    unserved = 0.0
    for x in range(m):
        if d.priority[x] > 0 and s.route[x] < 0:
            unserved += d.priority[x]
    s.obj[0] = unserved
    s.obj[1] = unserved_changes(d, s)
    for r in range(d.v_cap.shape[0]):
        refresh(d, s, r)


def set_routes(data: FleetData, s: Sol, routes: list[list[int]]) -> None:
    """Load routes (lists of customer places, one per vehicle) into ``s``."""
    m = data.cost.shape[0]
    clear(data, s)
    for r, stops in enumerate(routes):
        prev = m + 2 * r
        for x in stops:
            s.succ[prev], s.pred[x] = x, prev
            s.route[x] = r
            prev = x
        s.succ[prev], s.pred[m + 2 * r + 1] = m + 2 * r + 1, prev
    recount(data, s)


def plan_penalties(data: FleetData, routes: list[list[int]]) -> float:
    """What a plan (routes as for :func:`set_routes`) costs beyond its legs: lateness at
    its earliest service starts (soft windows) and its change penalty; 0 without either."""
    if not (data.soft[0] or data.chg_w[0] > 0):
        return 0.0
    s = new_sol(data)
    set_routes(data, s, routes)
    m = data.cost.shape[0]
    return float(sum(s.rcost[r] - s.cc[m + 2 * r + 1] for r in range(data.v_cap.shape[0])) + s.obj[1])


def get_routes(data: FleetData, s: Sol) -> list[list[int]]:
    """Customer places of each vehicle's route, in visiting order."""
    m = data.cost.shape[0]
    out = []
    for r in range(data.v_cap.shape[0]):
        stops, x = [], int(s.succ[m + 2 * r])
        while x != m + 2 * r + 1:
            stops.append(x)
            x = int(s.succ[x])
        out.append(stops)
    return out
