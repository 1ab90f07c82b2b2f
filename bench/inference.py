"""Heuristic inference latency of the shipped model: features, the network through
TorchScript and through the lean runtime, and the heuristic as the planner gets it, on
an idle machine and with another plan's search busy on every other core.

    python -m bench.inference
    python -m bench.inference --library-threads   # BLAS and torch with their own pools (before 2026-12-24)
    NAHACO_MODEL_VERSION=2 python -m bench.inference   # another version
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import numba as nb
import numpy as np
import torch

from service.config import get_settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.model.threads import single_threaded_kernels
from service.store import ModelStore, scripted_forward


def _best_ms(fn, runs: int = 15) -> float:
    best = float("inf")
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


@nb.njit(nogil=True, cache=True)
def _spin(steps: int) -> float:
    s = 0.0
    for t in range(steps):
        s += t * 1e-9
    return s


def _search_stand_in(stop: threading.Event) -> None:
    """Arithmetic without the GIL, a millisecond at a time, until ``stop``: a plan's
    search on another core."""
    while not stop.is_set():
        _spin(1_000_000)


def _busy_ms(fn, runs: int = 40) -> tuple[float, float]:
    """p50 and max of ``fn`` while a busy thread holds each other core."""
    stop = threading.Event()
    _spin(1)  # compiled before the clock
    busy = [threading.Thread(target=_search_stand_in, args=(stop,)) for _ in range((os.cpu_count() or 2) - 1)]
    for t in busy:
        t.start()
    time.sleep(0.05)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    stop.set()
    for t in busy:
        t.join()
    return 1e3 * float(np.median(times)), 1e3 * max(times)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--library-threads", action="store_true",
                    help="leave BLAS and torch their own thread pools instead of the service's one thread")
    args = ap.parse_args(argv)
    cfg = get_settings()
    store = ModelStore(cfg.model_store, cfg.model_name, cfg.model_version)
    store.reload()
    if not args.library_threads:
        single_threaded_kernels()
    model = store.default()
    if model is None:
        raise SystemExit("no model in the store")
    scripted = scripted_forward(model.module)
    print(f"model {model.ref.name}/{model.ref.version} (serving runtime: {model.runtime}), "
          f"torch threads {torch.get_num_threads()}, BLAS {'its own pool' if args.library_threads else '1 thread'}; "
          "best of 15 runs, ms; busy: p50 / max of 40 with every other core busy")
    print("| instance | stops | candidate legs | features | network, TorchScript | network, lean | "
          "heuristic as served | as served, busy |")
    print("|---|---|---|---|---|---|---|---|")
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
        p50, worst = _busy_ms(lambda q=p: model.heuristic(q))
        print(f"| {label} | {p.n} | {f.edge_index.shape[1]} | {_best_ms(lambda q=p: feats.build(q, k)):.2f} "
              f"| {_best_ms(lambda x=inputs: scripted(*x)):.2f} | {lean_ms:.2f} "
              f"| {_best_ms(lambda q=p: model.heuristic(q)):.2f} | {p50:.2f} / {worst:.2f} |")


if __name__ == "__main__":
    main()
