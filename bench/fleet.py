"""Fleet plans: CVRPLIB X against PyVRP, OR-Tools and VROOM; warehouse fleets with congestion.

    python -m bench.fleet cvrp --seconds 5                  # X instances with 100-300 customers
    python -m bench.fleet cvrp --seconds 5 --names X-n101-k25 X-n251-k28
    python -m bench.fleet warehouse --seconds 5 --blind-seconds 30       # report seeds
    python -m bench.fleet warehouse --seeds 1 2 3 --sets hot-k16          # tuning seeds
    python -m bench.fleet warehouse --runs 2     # every solver twice per instance (seeds 1, 2)

``cvrp``: each X instance (rounded euclidean distances, as the best-known solutions are
costed) goes through the service's planner as a matrix-metric fleet request with
``time_limit_ms`` = the budget, then PyVRP, OR-Tools (guided local search) and VROOM
(exploration level 5, timeout = the budget) get the same budget, one after the other;
``nahaco-nostop`` is the service's request with ``stop_when_converged`` false. Gap =
cost / best-known - 1.

``warehouse``: the fleet families of :mod:`bench.families` (sparse to dense aisles,
weight and size both binding, hot aisles over capacity, lifts of capacity 2, one-way
aisles, 8-30 AGVs), each at its report seeds. Per instance:

- PyVRP's congestion-blind plan on the static leg costs (``--blind-seconds``), scored by
  the service's cost model with the congestion its routes cause each other;
- the same plan with every leg re-routed by best response to the other routes' flows
  (``service.planning.fleet.rerouted``, up to ``--reroute-rounds`` sweeps, PyVRP's
  sequences kept): the peer that congestion-aware planning must beat, or it is only
  path choice;
- static costs at equal time: PyVRP and the service with ``agv_traffic`` 0, both given
  ``--seconds``, compared on the leg costs alone;
- the service as it plans (a default request with ``time_limit_ms`` = ``--seconds``), and
  the same request with ``stop_when_converged`` false;
- a floor on the induced congestion no feasible plan goes below (:mod:`bench.induced_floor`:
  the depot's edge, the lifts and rings around the depot, each crossed by at least as many
  routes as the cargo beyond it needs).

With ``--runs N`` every instance is planned N times by every solver (run k seeds them with
``--seed`` + k), and each family's figure is the mean of its runs' ratios.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.families import FAMILIES, REPORT_SEEDS, TUNING_SEEDS, family_request
from bench.induced_floor import induced_floor
from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.planning.fleet import REROUTE_ROUNDS, rerouted
from service.planning.planner import Planner
from service.planning.report import PlannedRoute, leg_arcs, report
from service.runtime import warmup

ROOT = Path(__file__).resolve().parent.parent
CVRP_X = ROOT.parent / "shared" / "bench-data" / "cvrp-x"
_SCALE = 1000.0  # leg costs and loads as PyVRP's integers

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


def cvrp_request(inst: Cvrp, seconds: float, seed: int, stop: bool = True) -> dict:
    """The instance as the service reads it: the distance matrix, weights, a fleet; a
    default request but for its time limit and seed (``stop`` False: searched to the limit)."""
    return {
        "metric": "matrix",
        "matrix": {"distance": inst.distance.tolist()},
        "cargo": [{"id": i, "weight": int(inst.demand[i])} for i in range(1, len(inst.demand))],
        "agvs": [{"id": k, "capacity": {"weight": inst.capacity}} for k in range(inst.fleet)],
        "cost_model": {"alpha": 0.0, "beta": 0.0, "gamma": 1.0, "delta": 0.0},
        "solver": {"time_limit_ms": int(seconds * 1000), "seed": seed,
                   **({} if stop else {"stop_when_converged": False})},
    }


def run_nahaco(inst: Cvrp, seconds: float, seed: int, planner: Planner, stop: bool = True) -> tuple[float, float]:
    req = PlanRequest.model_validate(cvrp_request(inst, seconds, seed, stop))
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


CVRP_SOLVERS = {"nahaco": None, "nahaco-nostop": None, "pyvrp": run_pyvrp, "ortools-gls": run_ortools,
                "vroom": run_vroom}


def bench_cvrp(args: argparse.Namespace) -> None:
    names = args.names or cvrp_names(args.min_n, args.max_n)
    planner = Planner(Settings(warmup=False))
    warmup.prepare(planner)  # before any clock starts, as the service does before it reports ready
    rows = []
    for name in names:
        inst = read_cvrp(name)
        row = {"instance": name, "n": len(inst.demand) - 1, "bks": inst.bks}
        for solver in args.solvers:
            fn = CVRP_SOLVERS[solver]
            cost, elapsed = (run_nahaco(inst, args.seconds, args.seed, planner, solver == "nahaco") if fn is None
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
    cost = np.rint(problem.cost[:n, :n] * _SCALE).astype(np.int64)
    np.fill_diagonal(cost, 0)
    # Integer loads per capacity dimension the fleet limits: demands rounded up, capacities
    # down (x 1000), so PyVRP's plans stay feasible for the service's own checks.
    dims = [d for d in ("weight", "size", "items") if getattr(req.agvs[0].capacity, d) is not None]
    scale = {"weight": _SCALE, "size": _SCALE, "items": 1}
    amount = lambda c, d: 1.0 if d == "items" else getattr(c, d)  # noqa: E731
    clients = [pyvrp.Client(location=i, delivery=[int(np.ceil(amount(c, d) * scale[d] - 1e-9)) for d in dims])
               for i, c in enumerate(req.cargo, start=1)]
    cap = req.agvs[0].capacity
    vehicle = pyvrp.VehicleType(num_available=len(req.agvs),
                                capacity=[int(np.floor(getattr(cap, d) * scale[d] + 1e-9)) for d in dims])
    data = pyvrp.ProblemData(locations=[pyvrp.Location(0, 0) for _ in range(n)], clients=clients,
                             depots=[pyvrp.Depot(location=0)], vehicle_types=[vehicle],
                             distance_matrices=[cost], duration_matrices=[np.zeros_like(cost)])
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    # Client activities are numbered by client; client k sits at location and place k + 1.
    routes = [[a.idx + 1 for a in r.schedule() if a.is_client()] for r in res.best.routes()]
    routes += [[] for _ in range(len(req.agvs) - len(routes))]
    return [PlannedRoute(agv=a.id, places=[0, *stops, 0]) for a, stops in zip(req.agvs, routes)]


def static_cost(problem, routes: list[PlannedRoute]) -> float:
    """The plan's leg costs alone (Eq. 9 on each leg's default path, no flows)."""
    return float(sum(problem.cost[i, j] for r in routes for i, j in zip(r.places[:-1], r.places[1:])))


def lift_utilisation(problem, request: PlanRequest, routes: list[PlannedRoute]) -> float:
    """Highest (traffic + kappa * traversals) / capacity over the lifts (edges between levels)."""
    g = problem.graph
    used = [g.arc_edge[np.concatenate(legs)] for r in routes if r.stops and (legs := leg_arcs(problem, r))]
    flow = np.bincount(np.concatenate(used), minlength=len(g.edge_length)) if used else np.zeros(len(g.edge_length))
    ends = np.array([(g.index[e.source], g.index[e.target]) for e in request.warehouse.edges])
    lift = g.xyz[ends[:, 0], 2] != g.xyz[ends[:, 1], 2]
    load = (g.edge_traffic + request.cost_model.agv_traffic * flow) / g.edge_capacity
    return float(load[lift].max()) if lift.any() else 0.0


def _score(problem, req: PlanRequest, routes: list[PlannedRoute], seconds: float) -> dict:
    _, t = report(problem, req, routes, [])
    return {"cost": t.cost, "static": static_cost(problem, routes), "induced": t.induced_congestion,
            "lift_util": lift_utilisation(problem, req, routes), "seconds": seconds}


def _service(planner: Planner, body: dict, problem, **cost_model) -> tuple[list[PlannedRoute], float, dict]:
    body = dict(body, cost_model={**body.get("cost_model", {}), **cost_model})
    req = PlanRequest.model_validate(body)
    t = time.perf_counter()
    resp = planner.plan(req)
    elapsed = time.perf_counter() - t
    if resp.unassigned:
        raise RuntimeError(f"{len(resp.unassigned)} cargo unassigned")
    index = {c.id: k for k, c in enumerate(req.cargo, start=1)}
    routes = [PlannedRoute(agv=r.agv, places=[0, *(index[x] for x in r.stops), 0]) for r in resp.routes]
    return routes, elapsed, {"stopped_by": resp.solver.stopped_by, "iterations": resp.solver.iterations,
                             "cost": resp.totals.cost, "induced": resp.totals.induced_congestion}


def bench_warehouse(args: argparse.Namespace) -> None:
    planner = Planner(Settings(warmup=False))
    warmup.prepare(planner)  # before any clock starts, as the service does before it reports ready
    rows = []
    for name, seed, run in itertools.product(args.sets, args.seeds, range(args.runs)):
        # Each run seeds both solvers anew (solver seed args.seed + run): one run of either
        # spreads by about 0.3% on these families, so a family's ratio over five seeds
        # reads to about 0.2% from one run each (bench/RESULTS.md, sparse-k8's basins).
        solver_seed = args.seed + run
        solver = {"time_limit_ms": int(args.seconds * 1000), "seed": solver_seed}
        if args.no_stop:
            solver["stop_when_converged"] = False
        body = family_request(name, seed, solver=solver)
        req = PlanRequest.model_validate(body)
        problem = build_problem(req)
        limits = [np.inf if a.max_distance is None else a.max_distance for a in req.agvs]
        t = time.perf_counter()
        blind = blind_pyvrp(body, args.blind_seconds, solver_seed)
        blind_t = time.perf_counter() - t
        t = time.perf_counter()
        _, best_response, _ = rerouted(problem, req, blind, limits, rounds=args.reroute_rounds)
        reroute_t = time.perf_counter() - t
        t = time.perf_counter()
        equal = blind_pyvrp(body, args.seconds, solver_seed)
        equal_t = time.perf_counter() - t
        static, static_t, static_info = _service(planner, body, problem, agv_traffic=0.0)
        # The service's routes as it reports them: legs re-routed around the others' flow.
        resp = planner.plan(req)
        if resp.unassigned:
            raise RuntimeError(f"{name}/{seed}: {len(resp.unassigned)} cargo unassigned")
        nostop = planner.plan(PlanRequest.model_validate(
            dict(body, solver={**body["solver"], "stop_when_converged": False})))
        row = {
            "set": name, "seed": seed, "run": run, "solver_seed": solver_seed, "n": len(req.cargo),
            "agvs": len(req.agvs),
            "pyvrp-blind": _score(problem, req, blind, blind_t),
            "pyvrp-reroute": _score(problem, req, best_response, blind_t + reroute_t),
            "pyvrp-equal": _score(problem, req, equal, equal_t),
            "service-static": {**_score(problem, req, static, static_t), **static_info},
            "service": {"cost": resp.totals.cost, "induced": resp.totals.induced_congestion,
                        "lift_util": _reported_lift_util(problem, req, resp),
                        "seconds": resp.solver.elapsed_ms / 1000, "stopped_by": resp.solver.stopped_by},
            "service-nostop": {"cost": nostop.totals.cost, "seconds": nostop.solver.elapsed_ms / 1000},
            "induced-floor": induced_floor(problem, req),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    _print_warehouse(rows, args)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                               "args": vars(args) | {"func": None}, "rows": rows}, indent=1))


def _reported_lift_util(problem, req: PlanRequest, resp) -> float:
    """Lift utilisation of a response, from the paths it reports (re-routed legs included)."""
    g = problem.graph
    routes = [PlannedRoute(agv=r.agv, places=[0, *([0] * len(r.stops)), 0],
                           arcs=[np.array([g.arc(g.index[a], g.index[b]) for a, b in zip(leg.path[:-1], leg.path[1:])],
                                          dtype=np.int64) for leg in r.legs])
              for r in resp.routes]
    return lift_utilisation(problem, req, routes)


def _print_warehouse(rows: list[dict], args: argparse.Namespace) -> None:
    print(f"\nWarehouse fleet families, {len(args.seeds)} seeds x {args.runs} run(s) each (the mean of the "
          f"runs' ratios), service {args.seconds:g} s"
          f"{' (stop off)' if args.no_stop else ''}; PyVRP congestion-blind {args.blind_seconds:g} s, "
          f"re-routed by best response; all scored with the congestion between routes\n")
    print("| family | static: service / PyVRP, both %g s | total: service / PyVRP-blind %g s | "
          "service / PyVRP + re-routing | induced: service / blind | no plan below (floor / blind) "
          "| max lift util. blind -> re-routed -> service | service s (stopped by) | stop on / off |"
          % (args.seconds, args.blind_seconds))
    print("|---|---|---|---|---|---|---|---|---|")
    ratio = lambda rs, a, b, k="cost": np.mean([r[a][k] / max(r[b][k], 1e-12) for r in rs])  # noqa: E731
    floor = lambda rs: np.mean([sum(r["induced-floor"].values()) / max(r["pyvrp-blind"]["induced"], 1e-12)  # noqa: E731
                                for r in rs])
    for name in dict.fromkeys(r["set"] for r in rows):
        rs = [r for r in rows if r["set"] == name]
        stops = ", ".join(f"{k} {v}" for k, v in _count(r["service"]["stopped_by"] for r in rs).items())
        print(f"| {name} | {ratio(rs, 'service-static', 'pyvrp-equal', 'static'):.4f} "
              f"| {ratio(rs, 'service', 'pyvrp-blind'):.4f} | {ratio(rs, 'service', 'pyvrp-reroute'):.4f} "
              f"| {ratio(rs, 'service', 'pyvrp-blind', 'induced'):.3f} | {floor(rs):.3f} "
              f"| {np.mean([r['pyvrp-blind']['lift_util'] for r in rs]):.2f} -> "
              f"{np.mean([r['pyvrp-reroute']['lift_util'] for r in rs]):.2f} -> "
              f"{np.mean([r['service']['lift_util'] for r in rs]):.2f} "
              f"| {np.mean([r['service']['seconds'] for r in rs]):.2f} ({stops}) "
              f"| {ratio(rs, 'service', 'service-nostop'):.4f} |")
    print(f"| **all** | **{ratio(rows, 'service-static', 'pyvrp-equal', 'static'):.4f}** "
          f"| **{ratio(rows, 'service', 'pyvrp-blind'):.4f}** | **{ratio(rows, 'service', 'pyvrp-reroute'):.4f}** "
          f"| **{ratio(rows, 'service', 'pyvrp-blind', 'induced'):.3f}** | **{floor(rows):.3f}** | | "
          f"| **{ratio(rows, 'service', 'service-nostop'):.4f}** |")


def _count(items) -> dict:
    out: dict = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out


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
    p.add_argument("--sets", nargs="*", default=list(FAMILIES), choices=list(FAMILIES))
    p.add_argument("--seeds", nargs="*", type=int, default=list(REPORT_SEEDS),
                   help=f"instance seeds (report: {REPORT_SEEDS}; tune on {TUNING_SEEDS})")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--blind-seconds", type=float, default=30.0)
    p.add_argument("--reroute-rounds", type=int, default=REROUTE_ROUNDS,
                   help="best-response sweeps over PyVRP's legs (default: as many as the service's)")
    p.add_argument("--no-stop", action="store_true", help="the service with stop_when_converged false")
    p.add_argument("--seed", type=int, default=1, help="solver seed (of the first run)")
    p.add_argument("--runs", type=int, default=1,
                   help="runs of every solver per instance, run k seeding them with --seed + k")
    p.add_argument("--json")
    p.set_defaults(func=bench_warehouse)
    args = parser.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
