"""Requests planned once at start-up: between them they compile every kernel, so no
user request pays for the JIT (numba caches the machine code on disk after the first)."""

from __future__ import annotations

import gc

from service.domain.schemas import PlanRequest
from service.planning.planner import Planner

REQUESTS = [
    # A tiny one-way-aisle warehouse (asymmetric costs) and a metric instance: between
    # them they compile every kernel, so no user request pays for the JIT.
    {
        "warehouse": {
            "nodes": [{"id": i, "x": i % 4, "y": i // 4, "z": 0} for i in range(12)],
            "edges": [{"source": i, "target": i + 1, "directed": i % 2 == 0, "traffic": 3}
                      for i in range(11)]
            + [{"source": i, "target": i + 4} for i in range(8)],
        },
        "depot": 0,
        "cargo": [{"id": f"c{i}", "node": i, "size": 1, "weight": 2} for i in range(1, 12)],
        "solver": {"iterations": 3, "seed": 1},
    },
    {
        "depot": {"x": 0, "y": 0},
        "metric": "euclidean",
        "cargo": [{"id": i, "x": (i * 37) % 11, "y": (i * 53) % 13} for i in range(1, 20)],
        "solver": {"iterations": 3, "seed": 1},
    },
    # A fleet on two levels (flows between routes) compiles the fleet kernels.
    {
        "warehouse": {
            "nodes": [{"id": i, "x": i % 6, "y": 0, "z": 4 * (i // 6)} for i in range(12)],
            "edges": [{"source": i, "target": i + 1, "traffic": 1} for i in range(11) if i != 5]
            + [{"source": 0, "target": 6, "capacity": 2}, {"source": 5, "target": 11, "directed": True}],
        },
        "depot": 0,
        "cargo": [{"id": f"c{i}", "node": i, "weight": 1 + i % 3} for i in range(1, 12)],
        "agvs": [{"id": k, "capacity": {"weight": 9, "items": 5}} for k in range(3)],
        "solver": {"iterations": 2, "seed": 1},
    },
    # The same fleet with a clock (windows, a transport order, edges with their own times):
    # its prices and travel times are summed along the problem's trees, and its legs
    # re-route inside their windows (before this entry, compiled in the first such plan).
    {
        "warehouse": {
            "nodes": [{"id": i, "x": i % 6, "y": 0, "z": 4 * (i // 6)} for i in range(12)],
            "edges": [{"source": i, "target": i + 1, "traffic": 1, "free_flow_time": 1.5} for i in range(11) if i != 5]
            + [{"source": 0, "target": 6, "capacity": 2}, {"source": 5, "target": 11, "directed": True}],
        },
        "depot": 0,
        "cargo": [{"id": f"c{i}", "node": i, "weight": 1 + i % 3, "window": {"ready": 0, "due": 400}}
                  for i in range(1, 11)] + [{"id": "c11", "node": 11, "deliver_to": 3}],
        "agvs": [{"id": k, "capacity": {"weight": 9, "items": 5}, "shift": {"start": 0, "end": 500}}
                 for k in range(3)],
        "cost_model": {"service_time": 2},
        "solver": {"iterations": 2, "seed": 1},
    },
]


def compile_kernels(planner: Planner, neural: bool = False) -> None:
    """Plan every request of :data:`REQUESTS` twice (and once more with the network, where
    one is loaded). The first pass compiles for longer than a plan may take, so what a
    fleet search does after its deadline (re-routing its legs) compiled inside the first
    user's congested fleet plan: 1.2-1.4 s, where no model was loaded to plan again."""
    for body in REQUESTS:
        for _ in range(2):
            planner.plan(PlanRequest.model_validate(body))
        if neural:
            planner.plan(PlanRequest.model_validate({**body, "solver": {**body["solver"], "heuristic": "neural"}}))


def freeze_heap() -> None:
    """Compiling the kernels left some 50,000 objects of numba's alive for good; one full
    collection over them and the start-up heap took 110 ms, inside whichever plan
    triggered it (a TSP1000 plan at 100 ms answered in 280). Collect once, then freeze
    what is left out of later collections."""
    gc.collect()
    gc.freeze()


def prepare(planner: Planner, neural: bool = False) -> None:
    """What the service does before it reports ready, for a process that times plans (the
    benchmarks): every kernel compiled, then the heap frozen. A short timed plan is no
    substitute: on an empty cache it compiles only what its search reaches before its
    deadline, and the rest compiles inside the first plans that are timed. On an empty
    cache, behind a 300 ms fleet plan, a 5 s plan of bench.fleet's one-way family answered
    after 89 s at 1.33x the cost of later ones, the next after 16 s; behind
    :func:`compile_kernels`, the first answered after 4.85 s at the cost of the rest."""
    compile_kernels(planner, neural)
    freeze_heap()
