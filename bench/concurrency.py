"""Real parallelism: two concurrent 500-cargo plans vs one, through the HTTP service.

    python -m bench.concurrency

Starts the service (uvicorn, 2 planning threads) on a free loopback port, plans one
500-cargo warehouse with a fixed iteration budget (fixed work, no time limit), then
two at once, and prints the wall times and their ratio. The compiled kernels release
the GIL, so on two cores the pair should take little longer than one.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ThreadPoolExecutor

import httpx

from service.instances import warehouse_request
from tests.servers import ServerProcess


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cargo", type=int, default=500)
    ap.add_argument("--iterations", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    server = ServerProcess({"NAHACO_WORKERS": "2"}, ready_within=120)
    try:
        with httpx.Client(base_url=server.base, timeout=600) as c:
            bodies = [warehouse_request(args.cargo, seed, levels=4, aisles=20, slots=40,
                                        solver={"iterations": args.iterations, "seed": 1})
                      for seed in (1, 2)]

            def plan(body: dict) -> float:
                t = time.perf_counter()
                r = c.post("/v1/plans", json=body)
                r.raise_for_status()
                return time.perf_counter() - t

            plan(bodies[0])  # warm caches
            ones, pairs = [], []
            for _ in range(args.repeats):
                ones.append(plan(bodies[0]))
                with ThreadPoolExecutor(2) as pool:
                    t = time.perf_counter()
                    list(pool.map(plan, bodies))
                    pairs.append(time.perf_counter() - t)
    finally:
        server.close()
    one, pair = min(ones), min(pairs)
    print(f"| cargo | iterations | one plan (s) | two concurrent (s) | ratio |\n|---|---|---|---|---|\n"
          f"| {args.cargo} | {args.iterations} | {one:.2f} | {pair:.2f} | {pair / one:.2f} |")
    print(f"(best of {args.repeats}; os.cpu_count() = {os.cpu_count()})")


if __name__ == "__main__":
    main()
