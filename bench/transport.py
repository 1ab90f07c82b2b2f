"""Transport orders on warehouse fleets: the service against PyVRP's congestion-blind PDPTW plan.

    python -m bench.transport                                   # both families, report seeds
    python -m bench.transport --sets pallets-k16 --seeds 1 2 3  # tuning seeds

Each request (``bench.families.transport_request``) moves pallets from racks on three
levels to docks on level 0, each drop due by its truck's departure, through lifts of
capacity 2, with 16 or 30 AGVs carrying two pallets at most. The service plans a
default request with ``time_limit_ms`` = ``--seconds``. PyVRP plans the same orders as
shipments on the service's own static leg costs and travel times (x 1000 as integers),
blind to the congestion routes cause each other, for ``--blind-seconds`` and for
``--seconds``. Every plan is scored by the service's cost model, congestion between
routes included (``service.planning.report``), and its clock checked: no drop late.
Printed per family: total cost over PyVRP-blind's, induced congestion over its, the
largest lift utilisation, wall time.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from bench.families import REPORT_SEEDS, TRANSPORT, transport_request
from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.planning.planner import Planner
from service.planning.report import PlannedRoute, report
from service.planning.timing import travel_times
from service.runtime import warmup

_SCALE = 1000


def blind_pyvrp(req: PlanRequest, problem, seconds: float, seed: int) -> list[PlannedRoute] | None:
    """PyVRP's PDPTW plan on the static leg costs and times, as routes of places (None: it
    found no feasible one in the time)."""
    import pyvrp
    from pyvrp.stop import MaxRuntime

    p = problem.n_places
    cost = np.rint(problem.cost * _SCALE).astype(np.int64)
    duration = np.rint(travel_times(problem, req) * _SCALE).astype(np.int64)
    np.fill_diagonal(cost, 0)
    np.fill_diagonal(duration, 0)
    scaled = lambda v: int(round(_SCALE * v))  # noqa: E731
    orders = list(enumerate(req.cargo, start=1))
    shipments = [pyvrp.Shipment(
        pickup_location=k, delivery_location=int(problem.drop_place[k]),
        amount=[int(np.ceil(c.weight * 10 - 1e-9)), 1],
        pickup_service_duration=scaled(c.service_time or 0.0),
        delivery_service_duration=scaled(c.deliver_service_time or 0.0),
        delivery_tw_late=scaled(c.deliver_window.due) if c.deliver_window and c.deliver_window.due else
        np.iinfo(np.int64).max) for k, c in orders]
    cap = req.agvs[0].capacity
    vehicle = pyvrp.VehicleType(num_available=len(req.agvs),
                                capacity=[int(np.floor(cap.weight * 10 + 1e-9)), int(cap.items)])
    data = pyvrp.ProblemData(locations=[pyvrp.Location(0, 0) for _ in range(p)], clients=[],
                             depots=[pyvrp.Depot(location=0)], vehicle_types=[vehicle],
                             distance_matrices=[cost], duration_matrices=[duration], shipments=shipments)
    res = pyvrp.solve(data, stop=MaxRuntime(seconds), seed=seed, display=False)
    if not res.is_feasible():
        return None
    ends = [(k, int(problem.drop_place[k])) for k, _ in orders]
    routes = [[ends[a.idx][0] if a.is_pickup() else ends[a.idx][1] for a in r.schedule() if a.is_shipment()]
              for r in res.best.routes()]
    routes += [[] for _ in range(len(req.agvs) - len(routes))]
    return [PlannedRoute(agv=a.id, places=[0, *stops, 0]) for a, stops in zip(req.agvs, routes)]


def _score(problem, req: PlanRequest, routes: list[PlannedRoute] | None, seconds: float) -> dict:
    if routes is None:  # no feasible plan
        return {"cost": np.nan, "induced": np.nan, "late": np.nan, "seconds": seconds, "lift_util": np.nan}
    planned, t = report(problem, req, routes, [])
    late = max((v.late for r in planned for v in r.visits), default=0.0)
    return {"cost": t.cost, "induced": t.induced_congestion, "late": late, "seconds": seconds,
            "lift_util": _lift_util(problem, req, planned)}


def _lift_util(problem, req: PlanRequest, planned) -> float:
    g = problem.graph
    flow = np.zeros(len(g.edge_length))
    for r in planned:
        for leg in r.legs:
            for e in leg.edges:
                flow[e.edge] += 1
    ends = np.array([(g.index[e.source], g.index[e.target]) for e in req.warehouse.edges])
    lift = g.xyz[ends[:, 0], 2] != g.xyz[ends[:, 1], 2]
    load = (g.edge_traffic + req.cost_model.agv_traffic * flow) / g.edge_capacity
    return float(load[lift].max())


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sets", nargs="*", default=list(TRANSPORT))
    ap.add_argument("--seeds", nargs="*", type=int, default=list(REPORT_SEEDS))
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--blind-seconds", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    planner = Planner(Settings(warmup=False))
    # Compile and freeze the heap as the service does before it reports ready: a time-limited
    # plan alone compiles only what its search reaches before its deadline (with an empty
    # cache, the first 5 s plan answered after 8.3 s behind a 300 ms warm-up plan), and
    # unfrozen, a full collection over the ~300,000 objects alive after compiling took 200 ms
    # inside whichever plan triggered it (two 5 s plans answered after 5.03 s).
    warmup.prepare(planner)
    rows = []
    for name in args.sets:
        for seed in args.seeds:
            body = transport_request(name, seed, {"time_limit_ms": int(args.seconds * 1000), "seed": args.seed})
            req = PlanRequest.model_validate(body)
            problem = build_problem(req)
            t = time.perf_counter()
            blind = blind_pyvrp(req, problem, args.blind_seconds, args.seed)
            blind_t = time.perf_counter() - t
            t = time.perf_counter()
            equal = blind_pyvrp(req, problem, args.seconds, args.seed)
            equal_t = time.perf_counter() - t
            resp = planner.plan(req)
            if resp.unassigned:
                raise RuntimeError(f"{name}/{seed}: {len(resp.unassigned)} orders unassigned")
            row = {"set": name, "seed": seed, "orders": len(req.cargo), "agvs": len(req.agvs),
                   "pyvrp-blind": _score(problem, req, blind, blind_t),
                   "pyvrp-equal": _score(problem, req, equal, equal_t),
                   "service": {"cost": resp.totals.cost, "induced": resp.totals.induced_congestion,
                               "late": resp.totals.lateness, "seconds": resp.solver.elapsed_ms / 1000,
                               "lift_util": _lift_util(problem, req, resp.routes),
                               "stopped_by": resp.solver.stopped_by}}
            rows.append(row)
            print(json.dumps(row), flush=True)
    _print(rows, args)
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": platform.processor() or platform.machine(),
                                               "args": vars(args), "rows": rows}, indent=1))


def _print(rows: list[dict], args: argparse.Namespace) -> None:
    print(f"\nTransport orders, {len(args.seeds)} seeds per family, service {args.seconds:g} s, PyVRP-blind "
          f"{args.blind_seconds:g} s; costs under the service's model, congestion between routes included\n")
    print("| family | cost / PyVRP-blind | cost / PyVRP at equal time | induced / blind's | lift util "
          "(service / blind) | service s | latest drop late (service / blind) | PyVRP infeasible (equal / blind) |")
    print("|---|---|---|---|---|---|---|---|")
    for name in dict.fromkeys(r["set"] for r in rows):
        sub = [r for r in rows if r["set"] == name]
        ratio = lambda a, b, k="cost": np.nanmean([r[a][k] / max(r[b][k], 1e-12) for r in sub])  # noqa: E731
        print(f"| {name} | {ratio('service', 'pyvrp-blind'):.3f} | {ratio('service', 'pyvrp-equal'):.3f} | "
              f"{ratio('service', 'pyvrp-blind', 'induced'):.3f} | "
              f"{np.mean([r['service'].get('lift_util', np.nan) for r in sub]):.2f} / "
              f"{np.mean([r['pyvrp-blind']['lift_util'] for r in sub]):.2f} | "
              f"{np.mean([r['service']['seconds'] for r in sub]):.1f} | "
              f"{max(r['service']['late'] for r in sub):.3g} / {np.nanmax([r['pyvrp-blind']['late'] for r in sub]):.3g} "
              f"| {sum(np.isnan(r['pyvrp-equal']['cost']) for r in sub)} / {sum(np.isnan(r['pyvrp-blind']['cost']) for r in sub)} |")


if __name__ == "__main__":
    main()
