"""Latency through HTTP: default requests that converge, and small time limits.

    python -m bench.latency                   # starts `python -m service serve` on a free port
    python -m bench.latency --runs 5

1. Default requests (no solver options) for generated 100- and 200-cargo warehouses:
   wall time per request and the plan's gap vs LKH-3 on the same cost matrix.
2. Small limits: 25 ms for 100 cargo, 150 ms for 500 cargo, 100 ms for TSP1000 (and
   300 ms for TSP2000): wall time against 1.1 x the limit + 20 ms.
3. Default fleet requests (no solver options): 20 cargo on 3 AGVs (target p50 <= 250 ms)
   and 100 cargo on 8 AGVs (p50 <= 1 s), with the plan's cost against the same request
   searched to its 2 s default limit (``stop_when_converged`` false).

Wall time is measured at the client, from sending the request to reading the answer;
LKH-3 (elkai) runs in this process between requests, never during one.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import httpx

from bench.references import lkh3
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request, tsp_coords, tsp_request, warehouse_request
from tests.servers import ServerProcess

DEFAULTS = {  # name -> request body for a seed
    "wh100 default": lambda s: warehouse_request(100, s, levels=4),
    "wh200 default": lambda s: warehouse_request(200, s, levels=4, aisles=16),
}
LIMITS = {  # name -> (body for a seed, time limit ms)
    "wh100 @ 25 ms": (lambda s: warehouse_request(100, s, levels=4), 25),
    "wh500 @ 150 ms": (lambda s: warehouse_request(500, s, levels=4, aisles=20, slots=40), 150),
    "tsp1000 @ 100 ms": (lambda s: tsp_request(tsp_coords(1000, s)), 100),
    # Beyond the targets: 2,000 stops are where huge-page stalls showed (RESULTS).
    "tsp2000 @ 300 ms": (lambda s: tsp_request(tsp_coords(2000, s)), 300),
}


FLEETS = {  # name -> (body for a seed, p50 target ms)
    "fleet 20 cargo / 3 AGVs default": (lambda s: fleet_request(20, 3, s), 250),
    "fleet 100 cargo / 8 AGVs default": (lambda s: fleet_request(100, 8, s), 1000),
}


def _post(http: httpx.Client, base: str, body: dict) -> tuple[float, dict]:
    raw = json.dumps(body).encode()
    t = time.perf_counter()
    r = http.post(f"{base}/v1/plans", content=raw, headers={"content-type": "application/json"})
    wall = time.perf_counter() - t
    r.raise_for_status()
    return wall, r.json()


def run(base: str, runs: int, seed: int) -> bool:
    ok = True
    with httpx.Client(timeout=60) as http:
        print("\nDefault requests (converging), through HTTP\n")
        print("| set | runs | wall p50 ms | wall max ms | stopped by | gap vs LKH-3 mean | max |")
        print("|---|---|---|---|---|---|---|")
        for name, make in DEFAULTS.items():
            walls, gaps, stops = [], [], []
            for k in range(runs):
                body = make(seed + k)
                wall, resp = _post(http, base, body)
                _, lkh_cost, _ = lkh3(build_problem(PlanRequest.model_validate(body)).cost)
                walls.append(1000 * wall)
                gaps.append(100 * (resp["totals"]["cost"] / lkh_cost - 1))
                stops.append(resp["solver"]["stopped_by"])
            p50 = statistics.median(walls)
            ok &= p50 <= 250 and statistics.mean(gaps) <= 0.1
            print(f"| {name} | {runs} | {p50:.0f} | {max(walls):.0f} | {', '.join(sorted(set(stops)))} | "
                  f"{statistics.mean(gaps):+.3f}% | {max(gaps):+.3f}% |")
        print("\nSmall time limits, through HTTP (target: wall <= 1.1 x limit + 20 ms)\n")
        print("| set | runs | target ms | wall p50 ms | wall max ms | server elapsed max ms | warnings |")
        print("|---|---|---|---|---|---|---|")
        for name, (make, limit) in LIMITS.items():
            walls, elapsed, warned = [], [], 0
            for k in range(runs):
                body = make(seed + k)
                body["solver"] = {"time_limit_ms": limit, "seed": 1}
                wall, resp = _post(http, base, body)
                walls.append(1000 * wall)
                elapsed.append(resp["solver"]["elapsed_ms"])
                warned += bool(resp["solver"]["warnings"])
            target = 1.1 * limit + 20
            ok &= max(walls) <= target
            print(f"| {name} | {runs} | {target:.0f} | {statistics.median(walls):.0f} | {max(walls):.0f} | "
                  f"{max(elapsed):.0f} | {warned} of {runs} |")
        print("\nDefault fleet requests (converging), through HTTP; cost against the same request run "
              "to its limit\n")
        print("| set | runs | target p50 ms | wall p50 ms | wall max ms | stopped by | cost vs stop off mean | max |")
        print("|---|---|---|---|---|---|---|---|")
        for name, (make, target) in FLEETS.items():
            walls, ratios, stops = [], [], []
            for k in range(runs):
                body = make(seed + k)
                body["solver"] = {"seed": 1}
                wall, resp = _post(http, base, body)
                body["solver"]["stop_when_converged"] = False
                _, full = _post(http, base, body)
                walls.append(1000 * wall)
                ratios.append(100 * (resp["totals"]["cost"] / full["totals"]["cost"] - 1))
                stops.append(resp["solver"]["stopped_by"])
            p50 = statistics.median(walls)
            ok &= p50 <= target
            print(f"| {name} | {runs} | {target} | {p50:.0f} | {max(walls):.0f} | {', '.join(sorted(set(stops)))} | "
                  f"{statistics.mean(ratios):+.3f}% | {max(ratios):+.3f}% |")
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.latency")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=4000)
    parser.add_argument("--url", help="an already running service (default: start one)")
    args = parser.parse_args(argv)
    server = None if args.url else ServerProcess()
    try:
        ok = run(args.url or server.base, args.runs, args.seed)
    finally:
        if server is not None:
            server.close()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
