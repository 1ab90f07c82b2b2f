"""Time windows: Solomon VRPTW (all 56, 100 customers) against best-known and PyVRP.

    python -m bench.windows --seconds 5                       # all 56
    python -m bench.windows --seconds 5 --names C101 R205     # some

Each instance goes through the service's planner as a matrix-metric request: distances
and travel times the Euclidean distance truncated to one decimal (the best-known
solutions' convention, ``../shared/bench-data/solomon/README.md``), each customer's
window and service time, the instance's vehicles with its capacity and the depot's
window as their shift, a cost model of distance alone, and ``time_limit_ms`` = the
budget (a default request otherwise). Every plan is checked here, apart from the
service: every customer once, capacity, every service start inside its window, every
route back inside the depot's window, at most the instance's vehicles. PyVRP gets the
same budget on the same figures (x 10 as integers). Gap = distance / best-known - 1.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import gaps
from service.domain.schemas import PlanRequest
from service.planning.planner import Planner

ROOT = Path(__file__).resolve().parent.parent
SOLOMON = ROOT.parent / "shared" / "bench-data" / "solomon"
_SCALE = 10  # PyVRP's integers: one decimal


@dataclass(frozen=True)
class Vrptw:
    name: str
    distance: np.ndarray  # (n + 1, n + 1), depot first; travel times equal distances
    demand: np.ndarray  # (n + 1,)
    window: np.ndarray  # (n + 1, 2), the depot's first
    service: np.ndarray  # (n + 1,)
    capacity: float
    vehicles: int
    bks: float


def read_solomon(name: str) -> Vrptw:
    import vrplib

    inst = vrplib.read_instance(str(SOLOMON / f"{name}.txt"), instance_format="solomon")
    sol = vrplib.read_solution(str(SOLOMON / f"{name}.sol"))
    xy = inst["node_coord"].astype(float)
    dist = np.floor(10 * np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))) / 10
    return Vrptw(name, dist, inst["demand"].astype(float), inst["time_window"].astype(float),
                 inst["service_time"].astype(float), float(inst["capacity"]), int(inst["vehicles"]),
                 float(sol["cost"]))


def names() -> list[str]:
    return sorted(p.stem for p in SOLOMON.glob("*.txt"))


def request(inst: Vrptw, seconds: float, seed: int) -> dict:
    d = inst.distance.tolist()
    depot = {"start": float(inst.window[0, 0]), "end": float(inst.window[0, 1])}
    return {
        "metric": "matrix",
        "matrix": {"distance": d, "duration": d},
        "cargo": [{"id": i, "weight": float(inst.demand[i]), "service_time": float(inst.service[i]),
                   "window": {"ready": float(inst.window[i, 0]), "due": float(inst.window[i, 1])}}
                  for i in range(1, len(inst.demand))],
        "agvs": [{"id": k, "capacity": {"weight": inst.capacity}, "shift": depot} for k in range(inst.vehicles)],
        "cost_model": {"alpha": 0.0, "beta": 0.0, "gamma": 1.0, "delta": 0.0},
        "solver": {"time_limit_ms": int(seconds * 1000), "seed": seed},
    }


def check(inst: Vrptw, routes: list[list[int]]) -> float:
    """The plan's distance, after checking it as the instance defines feasibility."""
    seen = sorted(c for r in routes for c in r)
    assert seen == list(range(1, len(inst.demand))), f"{inst.name}: not every customer exactly once"
    assert len([r for r in routes if r]) <= inst.vehicles, f"{inst.name}: too many vehicles"
    total = 0.0
    for r in routes:
        if not r:
            continue
        assert inst.demand[r].sum() <= inst.capacity + 1e-9, f"{inst.name}: over capacity"
        t, prev = inst.window[0, 0], 0
        for c in r:
            t = max(inst.window[c, 0], t + inst.service[prev] + inst.distance[prev, c])
            assert t <= inst.window[c, 1] + 1e-6, f"{inst.name}: customer {c} served late"
            prev = c
        assert t + inst.service[prev] + inst.distance[prev, 0] <= inst.window[0, 1] + 1e-6, f"{inst.name}: back late"
        total += float(inst.distance[[0, *r], [*r, 0]].sum())
    return total


def run_nahaco(inst: Vrptw, seconds: float, seed: int, planner: Planner) -> tuple[float, float, int]:
    t = time.perf_counter()
    resp = planner.plan(PlanRequest.model_validate(request(inst, seconds, seed)))
    elapsed = time.perf_counter() - t
    if resp.unassigned:
        raise RuntimeError(f"{inst.name}: {len(resp.unassigned)} customers unassigned")
    routes = [[int(s) for s in r.stops] for r in resp.routes]
    cost = check(inst, routes)
    assert abs(cost - resp.totals.distance) <= 1e-6 * cost, f"{inst.name}: reported distance differs"
    return cost, elapsed, len(routes)


def run_pyvrp(inst: Vrptw, seconds: float, seed: int) -> tuple[float, float, int]:
    import pyvrp
    from pyvrp.stop import MaxRuntime

    t = time.perf_counter()
    scaled = lambda v: int(round(_SCALE * v))  # noqa: E731
    n = len(inst.demand)
    matrix = np.rint(inst.distance * _SCALE).astype(np.int64)
    early, late = scaled(inst.window[0, 0]), scaled(inst.window[0, 1])
    clients = [pyvrp.Client(location=i, delivery=[int(inst.demand[i])], service_duration=scaled(inst.service[i]),
                            tw_early=scaled(inst.window[i, 0]), tw_late=scaled(inst.window[i, 1]))
               for i in range(1, n)]
    data = pyvrp.ProblemData(
        locations=[pyvrp.Location(0, 0) for _ in range(n)], clients=clients,
        depots=[pyvrp.Depot(location=0, tw_early=early, tw_late=late)],
        vehicle_types=[pyvrp.VehicleType(num_available=inst.vehicles, capacity=[int(inst.capacity)],
                                         tw_early=early, tw_late=late)],
        distance_matrices=[matrix], duration_matrices=[matrix])
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    elapsed = time.perf_counter() - t
    if not res.is_feasible():
        return float("nan"), elapsed, 0
    # Client activities are numbered by client; client k sits at location k + 1.
    routes = [[a.idx + 1 for a in r.schedule() if a.is_client()] for r in res.best.routes()]
    return check(inst, routes), elapsed, len(routes)


def main(argv: list[str] | None = None) -> None:
    gaps.main(argv, __doc__, names, read_solomon, request, lambda args, planner: {
        "nahaco": lambda inst: run_nahaco(inst, args.seconds, args.seed, planner),
        "pyvrp": lambda inst: run_pyvrp(inst, args.seconds, args.seed)},
        "Solomon VRPTW, {n} instances, {seconds:g} s each: distance v"
        "s best-known (routes used / vehicles); every plan checked feasible")


if __name__ == "__main__":
    main()
