"""The large-warehouse request of issue 14, through HTTP: time and the server's peak memory.

    python -m bench.large                 # 60 aisles x 200 bays x 4 levels, 2,000 cargo, 3 s
    python -m bench.large --check         # also recompute every figure (tests/recompute.py; minutes)

Starts `python -m service serve` (defaults), posts the request once to warm the process,
then measures: the wall time at the client, the plan's own elapsed_ms, and the server's
peak resident memory (VmHWM) over its whole life, the two requests included.
"""

from __future__ import annotations

import argparse
import json
import time

import httpx

from service.instances import warehouse_request
from tests.servers import ServerProcess


def peak_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.large")
    parser.add_argument("--cargo", type=int, default=2000)
    parser.add_argument("--aisles", type=int, default=60)
    parser.add_argument("--bays", type=int, default=200)
    parser.add_argument("--time-limit-ms", type=int, default=3000)
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    body = warehouse_request(args.cargo, 1, levels=4, aisles=args.aisles, slots=args.bays,
                             solver={"time_limit_ms": args.time_limit_ms, "seed": 1})
    raw = json.dumps(body).encode()
    server = ServerProcess()
    try:
        idle = peak_mb(server.proc.pid)
        walls = []
        for _ in range(2):
            t = time.perf_counter()
            r = httpx.post(f"{server.base}/v1/plans", content=raw, headers={"content-type": "application/json"},
                           timeout=120)
            walls.append(time.perf_counter() - t)
            r.raise_for_status()
        plan = r.json()
        peak = peak_mb(server.proc.pid)
    finally:
        server.close()
    limit = args.time_limit_ms / 1000
    print(f"\n{len(body['warehouse']['nodes'])} nodes, {len(body['warehouse']['edges'])} edges, {args.cargo} cargo, "
          f"time_limit_ms {args.time_limit_ms}, body {len(raw) / 1e6:.1f} MB\n")
    print("| run | wall s | elapsed_ms (server) | stopped by | cost | server peak MB (idle) |")
    print("|---|---|---|---|---|---|")
    for k, wall in enumerate(walls, start=1):
        extra = (f"{plan['solver']['elapsed_ms']:.0f} | {plan['solver']['stopped_by']} | {plan['totals']['cost']:.1f}"
                 if k == len(walls) else "(warming) | | ")
        print(f"| {k} | {wall:.2f} | {extra} | {peak:.0f} ({idle:.0f}) |")
    ok = walls[-1] <= 1.1 * limit and peak <= 800
    if args.check:
        from tests.recompute import check_plan

        t = time.perf_counter()
        check_plan(body, plan)
        print(f"\nevery figure recomputed from the request ({time.perf_counter() - t:.0f} s): valid")
    print(f"\n{'PASS' if ok else 'FAIL'}: within 1.1 x the limit ({1.1 * limit:.2f} s) and 800 MB")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
