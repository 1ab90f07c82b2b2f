"""The plan's clock: when each AGV arrives at, serves and leaves each of its stops.

Pure arithmetic over a reported route, so every time recomputes from the response and
the request (tests/recompute.py does, independently). A leg takes its travel time: the
free-flow times of its edges plus the congestion delay of the request's own traffic
(Eq. 10 is a delay in time units), or, without a graph, the given duration (default
distance / speed) plus the given congestion. The delay the other planned routes add (the leg's induced congestion) is
priced in the cost but is an expectation, not a schedule: it is reported per visit as
``expected_delay``, not added to the arrival. An AGV with a ``speed`` factor takes each
leg's time / speed. A route leaves at its AGV's shift start or
when it is available, the later (default 0); service starts on arrival, or at the cargo's window's ``ready`` when the AGV
is early (it waits). Windows are hard (the search never plans a late start) unless
``cost_model.lateness`` makes them soft: a late start costs lateness x priority. A transport
order's id comes twice in a route's stops: its pick (loaded), then its drop (unloaded,
with its deliver_window and deliver_service_time).
"""

from __future__ import annotations

from service.domain.schemas import Cargo, Leg, Load, NodeId, PlanRequest, Route, Visit
from service.planning.timing import route_start


def travel_time(leg: Leg, request: PlanRequest, index: dict[NodeId, int]) -> float:
    """The leg's travel time, without the delay the other routes add: ``index`` gives the
    matrix row of a cargo id (the depot is row 0)."""
    own = leg.congestion - leg.induced_congestion
    if leg.edges is not None:
        return sum(e.free_flow_time for e in leg.edges) + own
    given = request.matrix.duration if request.matrix is not None else None
    if given is not None:
        i, j = index.get(leg.from_, 0), index.get(leg.to, 0)
        return (given[i][j] if i != j else 0.0) + own
    return leg.distance / request.cost_model.speed + own


def service_time(cargo: Cargo, request: PlanRequest, drop: bool = False) -> float:
    """How long serving the cargo takes (``drop``: its transport order's drop)."""
    own = cargo.deliver_service_time if drop else cargo.service_time
    return own if own is not None else request.cost_model.service_time


def timeline(route: Route, request: PlanRequest, cargo_of: dict[NodeId, Cargo]) -> Route:
    """The route with its visits, start_time and end_time."""
    index = {c.id: k for k, c in enumerate(request.cargo, start=1)}
    agv = next((a for a in request.agvs or [] if a.id == route.agv), None)
    now = route_start(agv)
    pace = 1.0 / agv.speed if agv is not None else 1.0
    leaves, delay = now, 0.0
    carried = [cargo_of[c] for c in route.on_board or []]  # in the load from the start
    weight, size, items = sum(c.weight for c in carried), sum(c.size for c in carried), len(carried)
    visits, picked = [], set(route.on_board or [])  # an order on board: its stop is its drop
    for leg, stop in zip(route.legs, route.stops):
        now += pace * travel_time(leg, request, index)
        delay += leg.induced_congestion
        cargo = cargo_of[stop]
        drop = stop in picked  # a transport order's second visit
        picked.add(stop)
        sign = -1 if drop else 1
        weight, size, items = weight + sign * cargo.weight, size + sign * cargo.size, items + sign
        arrival, window = now, cargo.deliver_window if drop else cargo.window
        start = max(arrival, window.ready) if window is not None else arrival
        late = max(0.0, start - window.due) if window is not None and window.due is not None else 0.0
        now = start + service_time(cargo, request, drop)
        visits.append(Visit(cargo=stop, kind="drop" if drop else "pick", arrival=arrival, wait=start - arrival,
                            start=start, departure=now, expected_delay=delay, late=late,
                            load=Load(weight=weight, size=size, items=items)))
    end = now + pace * travel_time(route.legs[-1], request, index)
    return route.model_copy(update={"visits": visits, "start_time": leaves, "end_time": end})
