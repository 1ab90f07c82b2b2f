"""Fleet plans: CVRPLIB X against PyVRP, OR-Tools and VROOM; warehouse fleets with congestion.

    python -m bench.fleet cvrp --seconds 5                  # X instances with 100-300 customers
    python -m bench.fleet cvrp --seconds 5 --names X-n101-k25 X-n251-k28
    python -m bench.fleet warehouse --seconds 5 --blind-seconds 30

``cvrp``: each X instance (rounded euclidean distances, as the best-known solutions are
costed) goes through the service's planner as a matrix-metric fleet request with
``time_limit_ms`` = the budget, then PyVRP, OR-Tools (guided local search) and VROOM
(exploration level 5, timeout = the budget) get the same budget, one after the other.
Gap = cost / best-known - 1.

``warehouse``: generated 3-level warehouses with narrow lifts (capacity 2-3), the fleet
starting at the depot. The congestion-blind plan is PyVRP's on the static leg costs
(given ``--blind-seconds``), scored by the service's cost model with the congestion its
routes cause each other; beside it the service with ``agv_traffic`` 0 (equally blind,
scored the same way) and the service as it plans (``agv_traffic`` 1), each given
``--seconds``.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.planner import Planner
from service.planning.report import PlannedRoute, report

ROOT = Path(__file__).resolve().parent.parent
CVRP_X = ROOT.parent / "shared" / "bench-data" / "cvrp-x"

# name -> (cargo, AGVs, one-way aisles)
WAREHOUSE_SETS = {
    "wh200-k8": (200, 8, False),
    "wh300-k16": (300, 16, False),
    "wh400-k30": (400, 30, False),
    "wh300-k16-oneway": (300, 16, True),
}


# ------------------------------------------------------------------ CVRPLIB X


@dataclass(frozen=True)
class Cvrp:
    name: str
    distance: np.ndarray  # (n + 1, n + 1) int64, depot first
    demand: np.ndarray  # (n + 1,) int64, depot 0
    capacity: int
    bks: float

    @property
    def min_routes(self) -> int:
        return int(re.search(r"-k(\d+)", self.name).group(1))

    @property
    def fleet(self) -> int:
        """Vehicles offered: twice the minimum, so the fleet size never binds (CVRPLIB's
        fleet is unlimited)."""
        return 2 * self.min_routes


def read_cvrp(name: str) -> Cvrp:
    import vrplib

    inst = vrplib.read_instance(str(CVRP_X / f"{name}.vrp"))
    sol = vrplib.read_solution(str(CVRP_X / f"{name}.sol"))
    xy = inst["node_coord"].astype(float)
    dist = np.rint(np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))).astype(np.int64)  # TSPLIB nint
    return Cvrp(name, dist, inst["demand"].astype(np.int64), int(inst["capacity"]), float(sol["cost"]))


def cvrp_names(lo: int, hi: int) -> list[str]:
    names = [p.stem for p in CVRP_X.glob("X-n*-k*.vrp")]
    size = lambda s: int(re.search(r"X-n(\d+)", s).group(1)) - 1  # noqa: E731
    return sorted((s for s in names if lo <= size(s) <= hi), key=size)


def cvrp_request(inst: Cvrp, seconds: float, seed: int) -> dict:
    """The instance as the service reads it: the distance matrix, weights, a fleet."""
    return {
        "metric": "matrix",
        "matrix": {"distance": inst.distance.tolist()},
        "cargo": [{"id": i, "weight": int(inst.demand[i])} for i in range(1, len(inst.demand))],
        "agvs": [{"id": k, "capacity": {"weight": inst.capacity}} for k in range(inst.fleet)],
        "cost_model": {"alpha": 0.0, "beta": 0.0, "gamma": 1.0, "delta": 0.0},
        "solver": {"time_limit_ms": int(seconds * 1000), "seed": seed},
    }


def run_nahaco(inst: Cvrp, seconds: float, seed: int, planner: Planner) -> tuple[float, float]:
    req = PlanRequest.model_validate(cvrp_request(inst, seconds, seed))
    t = time.perf_counter()
    resp = planner.plan(req)
    elapsed = time.perf_counter() - t
    if resp.unassigned:
        raise RuntimeError(f"{inst.name}: {len(resp.unassigned)} customers unassigned")
    return resp.totals.cost, elapsed


def run_pyvrp(inst: Cvrp, seconds: float, seed: int) -> tuple[float, float]:
    import pyvrp
    from pyvrp.stop import MaxRuntime

    t = time.perf_counter()
    data = pyvrp.read(str(CVRP_X / f"{inst.name}.vrp"), round_func="round")
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    return float(res.cost()), time.perf_counter() - t


def run_ortools(inst: Cvrp, seconds: float, seed: int) -> tuple[float, float]:
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    t = time.perf_counter()
    n = len(inst.demand)
    manager = pywrapcp.RoutingIndexManager(n, inst.fleet, 0)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(inst.distance.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    demand = routing.RegisterUnaryTransitVector(inst.demand.tolist())
    routing.AddDimensionWithVehicleCapacity(demand, 0, [inst.capacity] * inst.fleet, True, "load")
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(seconds * 1000))
    sol = routing.SolveWithParameters(params)
    return float(sol.ObjectiveValue()), time.perf_counter() - t


def run_vroom(inst: Cvrp, seconds: float, seed: int) -> tuple[float, float]:
    from datetime import timedelta

    import vroom

    t = time.perf_counter()
    problem = vroom.Input()
    problem.set_durations_matrix(profile="car", matrix_input=inst.distance)
    for k in range(inst.fleet):
        problem.add_vehicle(vroom.Vehicle(k + 1, start=0, end=0, capacity=[inst.capacity]))
    for i in range(1, len(inst.demand)):
        problem.add_job(vroom.Job(i, location=i, delivery=[int(inst.demand[i])]))
    sol = problem.solve(exploration_level=5, nb_threads=1, timeout=timedelta(seconds=seconds))
    steps = sol.routes
    cost = 0.0
    for _, route in steps.groupby("vehicle_id"):
        locs = route["location_index"].tolist()
        cost += float(sum(inst.distance[a, b] for a, b in zip(locs[:-1], locs[1:])))
    return cost, time.perf_counter() - t


CVRP_SOLVERS = {"nahaco": None, "pyvrp": run_pyvrp, "ortools-gls": run_ortools, "vroom": run_vroom}


def bench_cvrp(args: argparse.Namespace) -> None:
    names = args.names or cvrp_names(args.min_n, args.max_n)
    planner = Planner(Settings(warmup=False))
    # Warm the kernels before any clock starts (one tiny plan compiles or loads them).
    run_nahaco(read_cvrp(names[0]), 0.2, 0, planner)
    rows = []
    for name in names:
        inst = read_cvrp(name)
        row = {"instance": name, "n": len(inst.demand) - 1, "bks": inst.bks}
        for solver in args.solvers:
            fn = CVRP_SOLVERS[solver]
            cost, elapsed = (run_nahaco(inst, args.seconds, args.seed, planner) if fn is None
                             else fn(inst, args.seconds, args.seed))
            row[solver] = {"cost": cost, "gap": cost / inst.bks - 1, "seconds": elapsed}
        rows.append(row)
        print(json.dumps(row), flush=True)
    _print_cvrp(rows, args.solvers, args.seconds)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                               "seconds": args.seconds, "rows": rows}, indent=1))


def _print_cvrp(rows: list[dict], solvers: list[str], seconds: float) -> None:
    print(f"\nCVRPLIB X, {len(rows)} instances, {seconds:g} s each: gap vs best-known (mean time)\n")
    print("| instance | n | " + " | ".join(solvers) + " |")
    print("|---|---|" + "---|" * len(solvers))
    for r in rows:
        print(f"| {r['instance']} | {r['n']} | " + " | ".join(f"{100 * r[s]['gap']:+.2f}%" for s in solvers) + " |")
    means = {s: np.mean([r[s]["gap"] for r in rows]) for s in solvers}
    times = {s: np.mean([r[s]["seconds"] for r in rows]) for s in solvers}
    print("| **mean** | | " + " | ".join(f"**{100 * means[s]:+.2f}%** ({times[s]:.1f} s)" for s in solvers) + " |")
    if "nahaco" in solvers:
        for s in solvers:
            if s != "nahaco":
                wins = sum(r["nahaco"]["gap"] < r[s]["gap"] - 1e-12 for r in rows)
                ties = sum(abs(r["nahaco"]["gap"] - r[s]["gap"]) <= 1e-12 for r in rows)
                print(f"nahaco vs {s}: better on {wins}, tied on {ties}, worse on {len(rows) - wins - ties}")


# ------------------------------------------------------------------ warehouse fleets


def blind_pyvrp(body: dict, seconds: float, seed: int) -> list[PlannedRoute]:
    """PyVRP on the static leg costs (no congestion between routes), as routes."""
    import pyvrp
    from pyvrp.stop import MaxRuntime

    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    n = problem.n
    scale = 1000.0
    cost = np.rint(problem.cost[:n, :n] * scale).astype(np.int64)
    np.fill_diagonal(cost, 0)
    locations = [pyvrp.Location(0, 0) for _ in range(n)]
    # Integer loads: demands rounded up, capacities down, so PyVRP's plans stay feasible.
    clients = [pyvrp.Client(location=i, delivery=[int(np.ceil(c.weight * 10)), 1])
               for i, c in enumerate(req.cargo, start=1)]
    cap = req.agvs[0].capacity
    vehicle = pyvrp.VehicleType(num_available=len(req.agvs), capacity=[int(cap.weight * 10), int(cap.items)])
    data = pyvrp.ProblemData(locations=locations, clients=clients, depots=[pyvrp.Depot(location=0)],
                             vehicle_types=[vehicle], distance_matrices=[cost],
                             duration_matrices=[np.zeros_like(cost)])
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    # Client activities are numbered by client; client k sits at location and place k + 1.
    routes = [[a.idx + 1 for a in r.schedule() if a.is_client()] for r in res.best.routes()]
    routes += [[] for _ in range(len(req.agvs) - len(routes))]
    return [PlannedRoute(agv=a.id, places=[0, *stops, 0]) for a, stops in zip(req.agvs, routes)]


def bench_warehouse(args: argparse.Namespace) -> None:
    planner = Planner(Settings(warmup=False))
    planner.plan(PlanRequest.model_validate(fleet_request(30, 3, 0, solver={"time_limit_ms": 300})))  # warm
    rows = []
    for name in args.sets:
        n, k, one_way = WAREHOUSE_SETS[name]
        for i in range(args.instances):
            seed = args.seed + i
            body = fleet_request(n, k, seed, one_way=one_way, solver={"time_limit_ms": int(args.seconds * 1000),
                                                                        "seed": args.seed})
            req = PlanRequest.model_validate(body)
            problem = build_problem(req)
            t = time.perf_counter()
            blind = blind_pyvrp(body, args.blind_seconds, args.seed)
            blind_t = time.perf_counter() - t
            _, b = report(problem, req, blind, [])
            plain = dict(body, cost_model={**body.get("cost_model", {}), "agv_traffic": 0.0})
            r0 = planner.plan(PlanRequest.model_validate(plain))
            routes0 = [PlannedRoute(agv=r.agv, places=_places(req, r)) for r in r0.routes]
            _, s0 = report(problem, req, routes0, [])
            r1 = planner.plan(req)
            row = {
                "set": name, "seed": seed, "n": n, "agvs": k,
                "blind": {"cost": b.cost, "induced": b.induced_congestion, "util": b.max_utilisation,
                          "seconds": blind_t},
                "nahaco-kappa0": {"cost": s0.cost, "induced": s0.induced_congestion, "util": s0.max_utilisation,
                                  "seconds": r0.solver.elapsed_ms / 1000},
                "nahaco": {"cost": r1.totals.cost, "induced": r1.totals.induced_congestion,
                           "util": r1.totals.max_utilisation, "seconds": r1.solver.elapsed_ms / 1000,
                           "unassigned": len(r1.unassigned)},
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    _print_warehouse(rows, args)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows}, indent=1))


def _places(req: PlanRequest, route) -> list[int]:
    index = {c.id: k for k, c in enumerate(req.cargo, start=1)}
    return [0, *(index[s] for s in route.stops), 0]


def _print_warehouse(rows: list[dict], args: argparse.Namespace) -> None:
    print(f"\nWarehouse fleets: PyVRP congestion-blind ({args.blind_seconds:g} s) vs the service "
          f"({args.seconds:g} s), all scored with the congestion between routes\n")
    print("| set | seed | PyVRP blind: cost (induced) | service, agv_traffic 0 | service | cost ratio | induced ratio | max util. blind -> service |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        b, z, s = r["blind"], r["nahaco-kappa0"], r["nahaco"]
        print(f"| {r['set']} | {r['seed']} | {b['cost']:.1f} ({b['induced']:.1f}) | {z['cost']:.1f} ({z['induced']:.1f}) "
              f"| {s['cost']:.1f} ({s['induced']:.1f}) | {s['cost'] / b['cost']:.3f} | {s['induced'] / max(b['induced'], 1e-12):.3f} "
              f"| {b['util']:.2f} -> {s['util']:.2f} |")
    cost = np.mean([r["nahaco"]["cost"] / r["blind"]["cost"] for r in rows])
    induced = np.mean([r["nahaco"]["induced"] / max(r["blind"]["induced"], 1e-12) for r in rows])
    print(f"| **mean** | | | | | **{cost:.3f}** | **{induced:.3f}** | |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.fleet")
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("cvrp")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--names", nargs="*")
    p.add_argument("--min-n", type=int, default=100)
    p.add_argument("--max-n", type=int, default=300)
    p.add_argument("--solvers", nargs="*", default=list(CVRP_SOLVERS))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json")
    p.set_defaults(func=bench_cvrp)
    p = sub.add_parser("warehouse")
    p.add_argument("--sets", nargs="*", default=list(WAREHOUSE_SETS))
    p.add_argument("--instances", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--blind-seconds", type=float, default=30.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json")
    p.set_defaults(func=bench_warehouse)
    args = parser.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
