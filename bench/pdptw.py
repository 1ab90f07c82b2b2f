"""Transport orders: Li & Lim PDPTW (100 customers) against PyVRP's best-known and PyVRP.

    python -m bench.pdptw --seconds 5                       # all in bench/data/li100
    python -m bench.pdptw --seconds 5 --names lc101 lr201   # some

Each instance goes through the service's planner as a request of transport orders on
coordinates: one cargo per pickup, picked at its node and delivered to its delivery's
(``deliver_to``), with both windows and service times, the instance's vehicles with its
capacity and the depot's window as their shift, a cost model of distance alone, and
``time_limit_ms`` = the budget (a default request otherwise). Distances and travel times
are the exact Euclidean distances. Every plan is checked here, apart from the service:
every order once, its pickup before its delivery on one route, the load on board within
capacity after every stop, every service start inside its window, every route back
inside the depot's window, at most the instance's vehicles.

Best-known: the ``.sol`` files of PyVRP/Instances ``PDPTW/Li100`` (PyVRP's own best
distance-only solutions, distances x 1000 rounded; ``bench/data/li100/README.md``).
PyVRP gets the same budget on the same figures x 1000 as integers; its plan is checked
and costed on the exact distances here, with a tolerance of 0.01 time units for its
rounding. Gap = distance / best-known - 1.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import gaps
from service.domain.schemas import PlanRequest
from service.planning.planner import Planner

DATA = Path(__file__).resolve().parent / "data" / "li100"
_SCALE = 1000  # the best-known solutions' integers


@dataclass(frozen=True)
class Pdptw:
    name: str
    xy: np.ndarray  # (n + 1, 2), depot first
    distance: np.ndarray  # (n + 1, n + 1) exact Euclidean; travel times equal distances
    demand: np.ndarray  # (n + 1,) > 0 at pickups, < 0 at deliveries
    window: np.ndarray  # (n + 1, 2), the depot's first
    service: np.ndarray  # (n + 1,)
    delivery: np.ndarray  # (n + 1,) each pickup's delivery node, -1 elsewhere
    capacity: float
    vehicles: int
    bks: float

    @property
    def pickups(self) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.delivery >= 0)]


def read_li_lim(name: str) -> Pdptw:
    import vrplib

    inst = vrplib.read_instance(str(DATA / f"{name}.vrp"))
    xy = inst["node_coord"].astype(float)
    pd = inst["pickup_and_delivery"]  # demand, ready, due, service, pickup id, delivery id (1-based)
    delivery = np.where(pd[:, 5] > 0, pd[:, 5] - 1, -1).astype(np.int64)
    dist = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    return Pdptw(name, xy, dist, pd[:, 0].astype(float), pd[:, 1:3].astype(float), pd[:, 3].astype(float), delivery,
                 float(inst["capacity"]), int(inst["vehicles"]), best_known()[name])


def best_known() -> dict[str, float]:
    rows = (line.split(",") for line in (DATA / "bks.csv").read_text().split())
    return {name: float(cost) / _SCALE for name, cost in rows}


def names() -> list[str]:
    return sorted(p.stem for p in DATA.glob("*.vrp"))


def request(inst: Pdptw, seconds: float, seed: int) -> dict:
    depot = {"start": float(inst.window[0, 0]), "end": float(inst.window[0, 1])}

    def point(i: int) -> dict:
        return {"x": float(inst.xy[i, 0]), "y": float(inst.xy[i, 1])}

    def window(i: int) -> dict:
        return {"ready": float(inst.window[i, 0]), "due": float(inst.window[i, 1])}

    return {
        "depot": point(0),
        "cargo": [{"id": i, **point(i), "weight": float(inst.demand[i]), "service_time": float(inst.service[i]),
                   "window": window(i), "deliver_to": point(int(q)), "deliver_window": window(int(q)),
                   "deliver_service_time": float(inst.service[q])}
                  for i in inst.pickups for q in [inst.delivery[i]]],
        "agvs": [{"id": k, "capacity": {"weight": inst.capacity}, "shift": depot} for k in range(inst.vehicles)],
        "cost_model": {"alpha": 0.0, "beta": 0.0, "gamma": 1.0, "delta": 0.0},
        "solver": {"time_limit_ms": int(seconds * 1000), "seed": seed},
    }


def check(inst: Pdptw, routes: list[list[int]], tol: float = 1e-6) -> float:
    """The plan's distance (routes as node sequences), after checking it as the instance
    defines feasibility."""
    seen = sorted(c for r in routes for c in r)
    assert seen == list(range(1, len(inst.demand))), f"{inst.name}: not every node exactly once"
    assert len([r for r in routes if r]) <= inst.vehicles, f"{inst.name}: too many vehicles"
    total = 0.0
    for r in routes:
        if not r:
            continue
        where = {c: k for k, c in enumerate(r)}
        load, t, prev = 0.0, inst.window[0, 0], 0
        for c in r:
            if inst.delivery[c] >= 0:
                assert where.get(int(inst.delivery[c]), -1) > where[c], f"{inst.name}: {c} delivered before picked"
            load += inst.demand[c]
            assert load <= inst.capacity + 1e-9, f"{inst.name}: over capacity after {c}"
            t = max(inst.window[c, 0], t + inst.service[prev] + inst.distance[prev, c])
            assert t <= inst.window[c, 1] + tol, f"{inst.name}: node {c} served late"
            prev = c
        assert t + inst.service[prev] + inst.distance[prev, 0] <= inst.window[0, 1] + tol, f"{inst.name}: back late"
        total += float(inst.distance[[0, *r], [*r, 0]].sum())
    return total


def run_nahaco(inst: Pdptw, seconds: float, seed: int, planner: Planner) -> tuple[float, float, int]:
    t = time.perf_counter()
    resp = planner.plan(PlanRequest.model_validate(request(inst, seconds, seed)))
    elapsed = time.perf_counter() - t
    if resp.unassigned:
        raise RuntimeError(f"{inst.name}: {len(resp.unassigned)} orders unassigned")
    routes = []
    for r in resp.routes:
        picked: set[int] = set()
        nodes = []
        for s in r.stops:  # an order's id twice: its pickup, then its delivery
            i = int(s)
            nodes.append(int(inst.delivery[i]) if i in picked else i)
            picked.add(i)
        routes.append(nodes)
    cost = check(inst, routes)
    assert abs(cost - resp.totals.distance) <= 1e-6 * cost, f"{inst.name}: reported distance differs"
    return cost, elapsed, len(routes)


def run_pyvrp(inst: Pdptw, seconds: float, seed: int) -> tuple[float, float, int]:
    import pyvrp
    from pyvrp.stop import MaxRuntime

    t = time.perf_counter()
    scaled = lambda v: int(round(_SCALE * v))  # noqa: E731
    n = len(inst.demand)
    matrix = np.rint(inst.distance * _SCALE).astype(np.int64)
    early, late = scaled(inst.window[0, 0]), scaled(inst.window[0, 1])
    shipments = [pyvrp.Shipment(
        pickup_location=i, delivery_location=int(q), amount=[int(inst.demand[i])],
        pickup_tw_early=scaled(inst.window[i, 0]), pickup_tw_late=scaled(inst.window[i, 1]),
        pickup_service_duration=scaled(inst.service[i]), delivery_tw_early=scaled(inst.window[q, 0]),
        delivery_tw_late=scaled(inst.window[q, 1]), delivery_service_duration=scaled(inst.service[q]))
        for i in inst.pickups for q in [inst.delivery[i]]]
    data = pyvrp.ProblemData(
        locations=[pyvrp.Location(0, 0) for _ in range(n)], clients=[],
        depots=[pyvrp.Depot(location=0, tw_early=early, tw_late=late)],
        vehicle_types=[pyvrp.VehicleType(num_available=inst.vehicles, capacity=[int(inst.capacity)],
                                         tw_early=early, tw_late=late)],
        distance_matrices=[matrix], duration_matrices=[matrix], shipments=shipments)
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    elapsed = time.perf_counter() - t
    if not res.is_feasible():
        return float("nan"), elapsed, 0
    ship = [(i, int(inst.delivery[i])) for i in inst.pickups]  # the shipments' order
    routes = [[ship[a.idx][0] if a.is_pickup() else ship[a.idx][1] for a in r.schedule() if a.is_shipment()]
              for r in res.best.routes()]
    return check(inst, routes, tol=0.01), elapsed, len(routes)


def main(argv: list[str] | None = None) -> None:
    gaps.main(argv, __doc__, names, read_li_lim, request, lambda args, planner: {
        "nahaco": lambda inst: run_nahaco(inst, args.seconds, args.seed, planner),
        "pyvrp": lambda inst: run_pyvrp(inst, args.seconds, args.seed)},
        "Li & Lim PDPTW, {n} instances, {seconds:g} s each: distance "
        "vs PyVRP's best-known (routes used / vehicles); every plan checked feasible")


if __name__ == "__main__":
    main()
