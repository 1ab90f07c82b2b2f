"""AGVs already under way: cargo they carry, stops they have been told to serve next.

``agvs[].on_board`` lists cargo an AGV already carries: in its load from the start, not
visited again, brought to its end. ``agvs[].committed`` lists the cargo it serves next,
in that order: a frozen prefix the plan keeps and only appends to. The search plans the
rest as if the AGV started at its last committed stop with the capacity and the distance
left (see :func:`service.planning.fleet.fleet_data`); the reported route is the whole
one. What cannot be kept (cargo named twice, a prefix over the AGV's capacity or
``max_distance``, or out of its reach) is a 422 naming the field, never a silent change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.domain.errors import InvalidRequest
from service.domain.problem import Problem
from service.domain.schemas import PlanRequest


@dataclass(frozen=True)
class Underway:
    """Per AGV: the places of its on-board cargo and of its committed stops, in order."""

    on_board: list[list[int]]
    committed: list[list[int]]

    @property
    def fixed(self) -> set[int]:
        """Cargo places the search does not plan."""
        return {p for lists in (self.on_board, self.committed) for stops in lists for p in stops}

    def moving(self) -> np.ndarray:
        """AGVs that drive to their end whatever the plan adds (bool per AGV)."""
        return np.array([bool(a or c) for a, c in zip(self.on_board, self.committed)])


def underway(problem: Problem, request: PlanRequest) -> Underway:
    """Each AGV's on-board and committed cargo as places, checked."""
    assert request.agvs is not None
    place = {cg.id: k for k, cg in enumerate(request.cargo, start=1)}
    seen: dict[object, str] = {}
    out: dict[str, list[list[int]]] = {"on_board": [], "committed": []}
    for k, agv in enumerate(request.agvs):
        for what in ("on_board", "committed"):
            places = []
            for i, cid in enumerate(getattr(agv, what)):
                field = f"agvs[{k}].{what}[{i}]"
                if cid not in place:
                    raise InvalidRequest("unknown_cargo", f"{cid!r} is not a cargo of this request", field)
                if cid in seen:
                    raise InvalidRequest("duplicate_cargo", f"cargo {cid!r} is already {seen[cid]}", field)
                seen[cid] = f"in agvs[{k}].{what}"
                places.append(place[cid])
            out[what].append(places)
    u = Underway(out["on_board"], out["committed"])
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
        load = fixed_load(problem, u.on_board[k] + u.committed[k])
        cap = agv.capacity
        for dim, (limit, have) in enumerate(zip((cap.weight, cap.size, cap.items), load)):
            if limit is not None and have > limit + 1e-9:
                name = ("weight", "size", "items")[dim]
                raise InvalidRequest("over_capacity", f"its on-board and committed cargo come to {have:g} of "
                                     f"{name}, over its capacity of {limit:g}", f"agvs[{k}].{what}")
        if not u.committed[k]:
            continue
        seq = [int(problem.agv_start[k]), *u.committed[k], int(problem.agv_end[k])]
        legs = [problem.distance[a, b] for a, b in zip(seq[:-1], seq[1:])]
        if not np.isfinite(legs).all():
            raise InvalidRequest("unreachable", "its committed stops cannot be driven in that order from its "
                                 "position to its end", f"agvs[{k}].committed")
        if agv.max_distance is not None and sum(legs) > agv.max_distance + 1e-9:
            raise InvalidRequest("over_max_distance", f"its committed stops alone take {sum(legs):g}, over its "
                                 f"max_distance of {agv.max_distance:g}", f"agvs[{k}].committed")
