"""Heuristic inference latency of the shipped model: features, the network through
TorchScript and through the lean runtime, and the heuristic as the planner gets it.

    python -m bench.inference
    NAHACO_MODEL_VERSION=2 python -m bench.inference   # another version
"""

from __future__ import annotations

import time

import torch

from service.config import get_settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.store import ModelStore, scripted_forward


def _best_ms(fn, runs: int = 15) -> float:
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def main() -> None:
    cfg = get_settings()
    store = ModelStore(cfg.model_store, cfg.model_name, cfg.model_version)
    store.reload()
    model = store.default()
    if model is None:
        raise SystemExit("no model in the store")
    scripted = scripted_forward(model.module)
    print(f"model {model.ref.name}/{model.ref.version} (serving runtime: {model.runtime}), "
          f"torch threads {torch.get_num_threads()}; best of 15 runs, ms")
    print("| instance | stops | candidate legs | features | network, TorchScript | network, lean | "
          "heuristic as served |")
    print("|---|---|---|---|---|---|---|")
    cases = [
        ("warehouse 100 cargo", warehouse_request(100, 3, levels=4, aisles=16, slots=30)),
        ("warehouse 200 cargo", warehouse_request(200, 3, levels=4, aisles=16, slots=30)),
        ("warehouse 500 cargo", warehouse_request(500, 3, levels=4, aisles=20, slots=40)),
        ("TSP100", tsp_request(tsp_coords(100, 3))),
        ("TSP500", tsp_request(tsp_coords(500, 3))),
        ("TSP1000", tsp_request(tsp_coords(1000, 3))),
    ]
    k = model.manifest.features.k
    for label, body in cases:
        p = build_problem(PlanRequest.model_validate(body))
        f = feats.build(p, k)
        inputs = (f.nodes, f.edge_index, f.edges, f.dynamic)
        lean_ms = _best_ms(lambda x=inputs: model.forward(*x)) if model.runtime == "lean" else float("nan")
        print(f"| {label} | {p.n} | {f.edge_index.shape[1]} | {_best_ms(lambda q=p: feats.build(q, k)):.2f} "
              f"| {_best_ms(lambda x=inputs: scripted(*x)):.2f} | {lean_ms:.2f} "
              f"| {_best_ms(lambda q=p: model.heuristic(q)):.2f} |")


if __name__ == "__main__":
    main()
