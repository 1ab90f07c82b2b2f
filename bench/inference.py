"""Heuristic inference latency of the shipped model: features + network, per size.

    python -m bench.inference
"""

from __future__ import annotations

import time

import torch

from service.config import get_settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.store import ModelStore


def main() -> None:
    cfg = get_settings()
    store = ModelStore(cfg.model_store)
    store.reload()
    model = store.default()
    if model is None:
        raise SystemExit("no model in the store")
    print(f"model {model.ref.name}/{model.ref.version}, torch threads {torch.get_num_threads()}")
    print("| instance | stops | candidate legs | features (ms) | network (ms) | total heuristic (ms) |")
    print("|---|---|---|---|---|---|")
    cases = [
        ("warehouse 500 cargo", warehouse_request(500, 3, levels=4, aisles=20, slots=40)),
        ("warehouse 200 cargo", warehouse_request(200, 3, levels=4, aisles=16, slots=30)),
        ("TSP500", tsp_request(tsp_coords(500, 3))),
        ("TSP1000", tsp_request(tsp_coords(1000, 3))),
    ]
    for label, body in cases:
        p = build_problem(PlanRequest.model_validate(body))
        k = model.manifest.features.k
        best_f = best_n = best_t = float("inf")
        for _ in range(7):
            t0 = time.perf_counter()
            f = feats.build(p, k)
            t1 = time.perf_counter()
            with torch.inference_mode():
                model.module(torch.from_numpy(f.nodes), torch.from_numpy(f.edge_index),
                             torch.from_numpy(f.edges), torch.from_numpy(f.dynamic))
            t2 = time.perf_counter()
            model.heuristic(p)
            t3 = time.perf_counter()
            best_f, best_n, best_t = min(best_f, t1 - t0), min(best_n, t2 - t1), min(best_t, t3 - t2)
        print(f"| {label} | {p.n} | {f.edge_index.shape[1]} | {1e3 * best_f:.1f} | {1e3 * best_n:.1f} | {1e3 * best_t:.1f} |")


if __name__ == "__main__":
    main()
