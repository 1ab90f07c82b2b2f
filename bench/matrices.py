"""Stop-to-stop matrices at scale: time and peak memory, contracted and not.

    python -m bench.matrices                       # 5k / 20k / 50k nodes x 200 / 1,000 / 2,000 cargo
    python -m bench.matrices --nodes 5000 --cargo 200 1000

Each case runs in a process of its own (so its peak is its own): it parses the request,
then builds the problem (graph, contraction, a search from every place) with and without
contraction, and reports the build time and the peak resident memory the build added
over the parsed request. The warehouses are `service.instances.warehouse_request` with 4
levels and 60 aisles; the bays per aisle set the node count.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

AISLES, LEVELS = 60, 4


def _one(nodes: int, cargo: int, contracted: bool) -> dict:
    from service.domain.problem import build_problem
    from service.domain.schemas import PlanRequest
    from service.instances import warehouse_request

    slots = max(10, nodes // (AISLES * LEVELS))
    build_problem(PlanRequest.model_validate(warehouse_request(20, 1, levels=2, aisles=4, slots=10)))  # compiled
    req = PlanRequest.model_validate(warehouse_request(cargo, 7, levels=LEVELS, aisles=AISLES, slots=slots))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    p = build_problem(req, contract_graph=contracted)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"nodes": len(req.warehouse.nodes), "cargo": cargo, "contracted": contracted,
            "kept": p.contracted.n_nodes, "seconds": seconds, "peak_mb": (peak - before) / 1024}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.matrices")
    parser.add_argument("--nodes", type=int, nargs="*", default=[5_000, 20_000, 50_000])
    parser.add_argument("--cargo", type=int, nargs="*", default=[200, 1_000, 2_000])
    parser.add_argument("--one", nargs=3, help=argparse.SUPPRESS)  # a case, in a child process
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(_one(int(args.one[0]), int(args.one[1]), args.one[2] == "1")))
        return
    rows = []
    for nodes in args.nodes:
        for cargo in args.cargo:
            for contracted in (False, True):
                out = subprocess.run([sys.executable, "-m", "bench.matrices", "--one", str(nodes), str(cargo),
                                      "1" if contracted else "0"], capture_output=True, text=True, check=True)
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
                print(rows[-1], file=sys.stderr, flush=True)
    print("| graph nodes | cargo | kept nodes | uncontracted: s | peak MB | contracted: s | peak MB |")
    print("|---|---|---|---|---|---|---|")
    for k in range(0, len(rows), 2):
        full, small = rows[k], rows[k + 1]
        print(f"| {full['nodes']} | {full['cargo']} | {small['kept']} | {full['seconds']:.2f} | "
              f"{full['peak_mb']:.0f} | {small['seconds']:.2f} | {small['peak_mb']:.0f} |")


if __name__ == "__main__":
    main()
