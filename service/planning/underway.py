"""AGVs already under way: cargo they carry, stops they have been told to serve next.

``agvs[].on_board`` lists cargo an AGV already carries: in its load from the start, not
visited again, brought to its end; a transport order on board is dropped on its route
(at its ``deliver_to``, inside its ``deliver_window``), and is in its load until then.
A transport order's id among the committed stops is its pick, or its drop where the AGV
already has it: what it still has after them, the search drops. ``agvs[].committed`` lists the cargo it serves next,
in that order: a frozen prefix the plan keeps and only appends to. The search plans the
rest as if the AGV started at its last committed stop with the capacity and the distance
left (see :func:`service.planning.fleet.fleet_data`); the reported route is the whole
one. What cannot be kept (cargo named twice, a prefix over the AGV's capacity or
``max_distance``, or out of its reach; the way to its end of an AGV that must drive there,
beyond its ``max_distance``) is a 422 naming the field, never a silent change.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from service.domain.errors import InvalidRequest
from service.domain.problem import Problem
from service.domain.schemas import EdgePosition, PlanRequest


@dataclass(frozen=True)
class Underway:
    """Per AGV: the places of its on-board cargo and of its committed stops, in order."""

    on_board: list[list[int]]
    committed: list[list[int]]
    carrying: list[list[int]]  # transport orders on board after the committed stops: the search drops them

    @property
    def fixed(self) -> set[int]:
        """Cargo places the search does not plan."""
        return {p for lists in (self.on_board, self.committed) for stops in lists for p in stops}

    def moving(self) -> np.ndarray:
        """AGVs that drive to their end whatever the plan adds (bool per AGV)."""
        return np.array([bool(a or c) for a, c in zip(self.on_board, self.committed)])


def underway(problem: Problem, request: PlanRequest) -> Underway:
    """Each AGV's on-board and committed cargo as places, checked. A transport order's id
    in ``committed`` is its pick, or its drop where the AGV already has it (on board, or
    picked earlier in the list)."""
    assert request.agvs is not None
    place = {cg.id: k for k, cg in enumerate(request.cargo, start=1)}
    seen: dict[object, str] = {}
    out: dict[str, list[list[int]]] = {"on_board": [], "committed": []}
    carrying: list[list[int]] = []
    for k, agv in enumerate(request.agvs):
        aboard: dict[object, int] = {}  # its transport orders picked and not yet dropped, in order
        for what in ("on_board", "committed"):
            places = []
            for i, cid in enumerate(getattr(agv, what)):
                field = f"agvs[{k}].{what}[{i}]"
                if cid not in place:
                    raise InvalidRequest("unknown_cargo", f"{cid!r} is not a cargo of this request", field)
                order = request.cargo[place[cid] - 1].deliver_to is not None
                if what == "committed" and cid in aboard:  # its drop
                    places.append(int(problem.drop_place[aboard.pop(cid)]))
                    continue
                if cid in seen:
                    raise InvalidRequest("duplicate_cargo", f"cargo {cid!r} is already {seen[cid]}", field)
                seen[cid] = f"in agvs[{k}].{what}"
                places.append(place[cid])
                if order:
                    aboard[cid] = place[cid]
            out[what].append(places)
        carrying.append(list(aboard.values()))
    u = Underway(out["on_board"], out["committed"], carrying)
    _check_prefixes(problem, request, u)
    return u


def fixed_load(problem: Problem, places: list[int]) -> np.ndarray:
    """(weight, size, items) of cargo places."""
    t = problem.cargo_tensor
    return np.array([float(t[places, 4].sum()), float(t[places, 3].sum()), float(len(places))])


def prefix_distance(problem: Problem, start: int, committed: list[int]) -> float:
    seq = [start, *committed]
    return float(sum(problem.distance[a, b] for a, b in zip(seq[:-1], seq[1:])))


def _check_prefixes(problem: Problem, request: PlanRequest, u: Underway) -> None:
    assert request.agvs is not None and problem.agv_start is not None and problem.agv_end is not None
    for k, agv in enumerate(request.agvs):
        what = "committed" if u.committed[k] else "on_board"
        # What it has on board after each committed stop (a transport order's drop unloads it).
        load = fixed_load(problem, u.on_board[k])
        peak = load.copy()
        for p in u.committed[k]:
            if problem.is_drop(p):
                load = load - fixed_load(problem, [problem.cargo_at(p)])
            else:
                load = load + fixed_load(problem, [p])
            peak = np.maximum(peak, load)
        cap = agv.capacity
        for dim, (limit, have) in enumerate(zip((cap.weight, cap.size, cap.items), peak)):
            if limit is not None and have > limit + 1e-9:
                name = ("weight", "size", "items")[dim]
                raise InvalidRequest("over_capacity", f"its on-board and committed cargo come to {have:g} of "
                                     f"{name}, over its capacity of {limit:g}", f"agvs[{k}].{what}")
        # Its transport orders still on board after the committed stops are dropped on the way
        # to its end: each drop must be reachable from there and lead on to the end.
        last, end = (u.committed[k][-1] if u.committed[k] else int(problem.agv_start[k])), int(problem.agv_end[k])
        for p in u.carrying[k]:
            q = int(problem.drop_place[p])
            if not (np.isfinite(problem.distance[last, q]) and np.isfinite(problem.distance[q, end])):
                raise InvalidRequest("undeliverable", f"it carries cargo {problem.stop_ids[p]!r} and cannot drive "
                                     "to its deliver_to and on to its end", f"agvs[{k}].{what}")
        if not (u.committed[k] or u.on_board[k] or isinstance(agv.position, EdgePosition)):
            continue  # at rest and empty: it drives only if the plan gives it stops
        if not u.committed[k] and u.carrying[k]:
            continue  # its drops come before its end: the search checks that route (undeliverable)
        # It drives to its end whatever the plan adds: through its committed stops, or with
        # its cargo on board, or off the edge it is on.
        what = "committed" if u.committed[k] else ("on_board" if u.on_board[k] else "position")
        driven = "its committed stops, in that order," if u.committed[k] else "its way"
        seq = [int(problem.agv_start[k]), *u.committed[k], int(problem.agv_end[k])]
        legs = [problem.distance[a, b] for a, b in zip(seq[:-1], seq[1:])]
        if not np.isfinite(legs).all():
            raise InvalidRequest("unreachable", f"it cannot drive {driven} from its position to its end",
                                 f"agvs[{k}].{what}")
        if agv.max_distance is not None and sum(legs) > agv.max_distance + 1e-9:
            raise InvalidRequest("over_max_distance", f"driving {driven} from its position to its end takes "
                                 f"{sum(legs):g}, over its max_distance of {agv.max_distance:g}", f"agvs[{k}].{what}")


# ---------------------------------------------------------------- the baseline plan


def check_baseline(request: PlanRequest) -> None:
    """A baseline names the request's AGVs, each once; its cargo may be gone (dropped)."""
    if request.baseline is None:
        return
    if request.baseline.routes is None:  # the service resolves a plan_id before planning
        raise InvalidRequest("unresolved_baseline", "a baseline by plan_id needs the service's kept plans: "
                             "give its routes", "baseline.plan_id")
    if request.agvs is None:
        raise InvalidRequest("baseline_without_agvs", "a baseline is a fleet plan: name the agvs", "baseline")
    agvs = {a.id for a in request.agvs}
    seen = set()
    for i, route in enumerate(request.baseline.routes):
        if route.agv not in agvs:
            raise InvalidRequest("unknown_agv", f"{route.agv!r} is not an AGV of this request",
                                 f"baseline.routes[{i}].agv")
        if route.agv in seen:
            raise InvalidRequest("duplicate_agv", f"AGV {route.agv!r} has two baseline routes",
                                 f"baseline.routes[{i}].agv")
        seen.add(route.agv)


def warm_start(request: PlanRequest, data, moving: Underway) -> list[list[int]] | None:
    """The baseline as the search's first plan: each AGV's baseline stops that are still
    the search's to plan, in order, as long as its capacity, distance and (for a timed
    plan) the windows and its shift allow (what does not fit is left for the search to
    place); a transport order's id in a baseline route stands for its pick, then its drop.
    None without a baseline."""
    if request.baseline is None:
        return None
    assert request.agvs is not None
    place = {cg.id: k for k, cg in enumerate(request.cargo, start=1)}
    routes = {r.agv: r.stops for r in request.baseline.routes}
    m, used, out = data.cost.shape[0], set(), []
    for k, agv in enumerate(request.agvs):
        start, end = int(data.loc[m + 2 * k]), int(data.loc[m + 2 * k + 1])
        load, dist, last, stops = np.zeros(3), 0.0, start, []
        now, node = data.ready[m + 2 * k], m + 2 * k  # service start at the last node kept
        timed = bool(data.timed[0])
        for cid in routes.get(agv.id, []):
            x = place.get(cid)
            if x is not None and x in used and x in stops and data.dlv[x] >= 0 and int(data.dlv[x]) not in used:
                x = int(data.dlv[x])  # a transport order's second stop: its drop, after its pick
            if x is None or x in used or data.priority[x] <= 0 or data.pck[x] >= 0 and int(data.pck[x]) not in stops:
                continue  # gone, twice, on board, committed, unplannable, or a drop before its pick
            new_load = load + data.demand[x]
            new_dist = dist + data.dist[last, x]
            if (new_load > data.v_cap[k] + 1e-9).any() or new_dist + data.dist[x, end] > data.v_maxdist[k] + 1e-9:
                continue
            if timed:
                pace = data.v_pace[k]
                at = max(data.ready[x], now + data.svc[node] + pace * data.time[last, x])
                if (at > data.due[x] + 1e-9
                        or at + data.svc[x] + pace * data.time[x, end] > data.due[m + 2 * k + 1] + 1e-9):
                    continue
                now, node = at, x
            load, dist, last = new_load, new_dist, x
            stops.append(x)
            used.add(x)
        # A pick whose drop was not kept leaves with it (the search re-checks the route).
        out.append([x for x in stops if data.dlv[x] < 0 or int(data.dlv[x]) in used])
    return out


def keep_agvs(data, plans: list[list[int]], baseline: list[list[int]] | None) -> list[list[int]]:
    """The routes of interchangeable AGVs (one vehicle class, the same load at the start,
    no order on board) each given to the one whose ``baseline`` route (places per
    vehicle) it shares most stops with. The plan's cost is the same; without it a re-plan
    of a fleet of alike AGVs and no change penalty renamed its routes at random (100 of
    100 stops 'moved' for one new order)."""
    if baseline is None:
        return plans
    pinned = set(data.pin[data.pin >= 0].tolist())
    mine, before = [set(p) for p in plans], [set(p) for p in baseline]
    groups: dict = {}
    for r in range(len(plans)):
        if r not in pinned:
            groups.setdefault((int(data.v_class[r]), tuple(data.v_load0[r])), []).append(r)
    out = list(plans)
    for members in groups.values():
        if len(members) < 2:
            continue
        overlap = np.array([[len(mine[i] & before[j]) for j in members] for i in members])
        rows, cols = linear_sum_assignment(overlap, maximize=True)
        for i, j in zip(rows, cols):
            out[members[j]] = plans[members[i]]
    return out


def changes(request: PlanRequest, routes, unassigned=()) -> dict | None:
    """Per cargo stop, the plan against the baseline: kept, moved, reordered, new, dropped
    (of which ``unassigned`` the plan chose to leave: fleet_capacity), and their penalty. A
    transport order counts once, at its pick."""
    if request.baseline is None:
        return None
    before = first_stops(request.baseline.routes)
    after = first_stops(routes)
    counts: dict = dict.fromkeys(("kept", "moved", "reordered", "new", "dropped", "unassigned"), 0)
    counts["dropped"] = len(before.keys() - after.keys())
    counts["unassigned"] = len(before.keys() & {u.id for u in unassigned if u.reason == "fleet_capacity"})
    for cid, (agv, _) in after.items():
        if cid not in before:
            counts["new"] += 1
        elif before[cid][0] != agv:
            counts["moved"] += 1
    for r in routes:
        ranks = [before[cid][1] for cid in dict.fromkeys(r.stops) if before.get(cid, (None,))[0] == r.agv]
        kept = longest_increasing_run(ranks)
        counts["kept"] += kept
        counts["reordered"] += len(ranks) - kept
    counts["penalty"] = request.cost_model.change_penalty * (
        counts["moved"] + counts["unassigned"] + 0.5 * counts["reordered"])
    return counts


def first_stops(routes) -> dict:
    """Each cargo id's (agv, rank on its route), at its first stop (a transport order's pick)."""
    out: dict = {}
    for r in routes:
        for i, cid in enumerate(dict.fromkeys(r.stops)):
            out.setdefault(cid, (r.agv, i))
    return out


def longest_increasing_run(ranks: list[int]) -> int:
    """The length of a longest strictly increasing subsequence (patience sorting)."""
    tails: list[int] = []
    for x in ranks:
        i = bisect.bisect_left(tails, x)
        tails[i:i + 1] = [x]
    return len(tails)
