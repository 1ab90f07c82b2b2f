"""Pair-matrix build time at scale: 500 cargo on a 4-level warehouse of 3,200 nodes.

    python -m bench.matrices
"""

from __future__ import annotations

import time

import numpy as np

from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import warehouse_request


def main() -> None:
    rows = []
    for cargo, aisles, slots in ((100, 12, 30), (500, 20, 40), (1000, 30, 50)):
        body = warehouse_request(cargo, 7, levels=4, aisles=aisles, slots=slots, one_way=True)
        build_problem(PlanRequest.model_validate(body))  # compile / warm
        val, build = [], []
        for _ in range(3):
            t = time.perf_counter()
            req = PlanRequest.model_validate(body)
            t1 = time.perf_counter()
            p = build_problem(req)
            t2 = time.perf_counter()
            val.append(t1 - t)
            build.append(t2 - t1)
        n_nodes = len(body["warehouse"]["nodes"])
        rows.append((cargo, n_nodes, len(body["warehouse"]["edges"]), min(val), min(build), p.n))
        assert np.isfinite(p.cost).all()
    print("| cargo | graph nodes | edges | validate request (s) | build matrices (s) |\n|---|---|---|---|---|")
    for cargo, nodes, edges, v, b, _ in rows:
        print(f"| {cargo} | {nodes} | {edges} | {v:.3f} | {b:.3f} |")


if __name__ == "__main__":
    main()
