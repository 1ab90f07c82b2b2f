"""Small requests that mix the contract's features at random: windows, service times,
transport orders, shifts, speeds, capacities, AGVs under way (positions, cargo on board,
committed stops), baselines and change penalties, on the tiny warehouse, on points and on
matrices. Every answer is a plan that recomputes (tests/recompute.py) or a 422 that names
its field; none is a 500.

A generator of this kind, run over 9,000 seeds, found three requests that failed inside
the planner (a committed prefix ending after the shift, ``available_at`` after the
shift's end, an AGV carrying cargo with a ``max_distance`` shorter than its way to its
end) and two figures the recomputation took for wrong (a request without AGVs may leave
cargo out of its windows, and reports no route when it serves nothing)."""

from __future__ import annotations

import random

import pytest

from tests.conftest import tiny_warehouse
from tests.recompute import check_answer

_WH = tiny_warehouse()
_NODES = [n["id"] for n in _WH["nodes"]]
_EDGES = [(e["source"], e["target"]) for e in _WH["edges"]]


def _window(rng: random.Random) -> dict:
    ready = rng.choice([0, 0, 1, 5, 20, 50])
    return {"ready": ready} if rng.random() < 0.3 else {"ready": ready, "due": ready + rng.choice([0, 1, 3, 10, 100])}


def _cargo(rng: random.Random, i: int, where: str) -> dict:
    c: dict = {"id": f"c{i}"}
    if where == "graph":
        c["node"] = rng.choice(_NODES)
    elif where == "points":
        c.update(x=rng.uniform(0, 10), y=rng.uniform(0, 10))
    for key, values, p in (("weight", [0, 1, 5, 30], 0.5), ("size", [0, 0.5, 2], 0.5), ("priority", [0.5, 1, 3], 0.3),
                           ("service_time", [0, 1, 5], 0.2)):
        if rng.random() < p:
            c[key] = rng.choice(values)
    if rng.random() < 0.3:
        c["window"] = _window(rng)
    if where != "matrix" and rng.random() < 0.3:  # a matrix has no rows for drops
        c["deliver_to"] = rng.choice(_NODES) if where == "graph" else {"x": rng.uniform(0, 10), "y": rng.uniform(0, 10)}
        if rng.random() < 0.3:
            c["deliver_window"] = _window(rng)
    return c


def _agv(rng: random.Random, k: int, graph: bool, free: list[str]) -> dict:
    a: dict = {"id": f"a{k}"}
    if graph and rng.random() < 0.3:
        if rng.random() < 0.5:
            a["position"] = rng.choice(_NODES)
        else:
            edge = rng.choice(_EDGES)
            a["position"] = {"edge": list(edge if rng.random() < 0.5 else edge[::-1]),
                             "offset": rng.choice([0, 0.5, 1, 3])}
    elif graph and rng.random() < 0.5:
        a["start"] = rng.choice(_NODES)
    if graph and rng.random() < 0.3:
        a["end"] = rng.choice(_NODES)
    if rng.random() < 0.5:
        a["capacity"] = {dim: rng.choice(values) for dim, values in
                         (("weight", [0, 5, 40]), ("size", [1, 3]), ("items", [0, 1, 2, 5])) if rng.random() < 0.5}
    if rng.random() < 0.2:
        a["max_distance"] = rng.choice([1, 5, 50])
    if rng.random() < 0.3:
        a["shift"] = {"start": rng.choice([0, 5]), **({"end": rng.choice([10, 100])} if rng.random() < 0.7 else {})}
    if rng.random() < 0.2:
        a["speed"] = rng.choice([0.5, 2])
    if rng.random() < 0.2:
        a["available_at"] = rng.choice([0, 3, 50])
    if free and rng.random() < 0.25:
        a["on_board"] = [free.pop()]
    if free and rng.random() < 0.25:
        a["committed"] = [free.pop() for _ in range(min(len(free), rng.randint(1, 2)))]
    return a


def mixed_request(seed: int) -> dict:
    rng = random.Random(seed)
    where = rng.choices(["graph", "points", "matrix"], [0.7, 0.15, 0.15])[0]
    n = rng.randint(1, rng.choice([3, 6, 12]))
    body: dict = {"cargo": [_cargo(rng, i, where) for i in range(n)]}
    if where == "graph":
        body.update(warehouse=tiny_warehouse(), depot=rng.choice(_NODES))
    elif where == "points":
        body.update(depot={"x": 0, "y": 0}, metric=rng.choice(["manhattan", "euclidean"]))
    else:
        size = range(n + 1)
        body["metric"] = "matrix"
        body["matrix"] = {"distance": [[0 if i == j else rng.choice([0, 1, 3, 10]) for j in size] for i in size]}
        if rng.random() < 0.5:
            body["matrix"]["duration"] = [[rng.choice([0, 1, 5]) for _ in size] for _ in size]
    body["solver"] = ({"time_limit_ms": rng.choice([5, 50]), "seed": 1} if rng.random() < 0.2 else
                      {"iterations": rng.choice([1, 3]), "seed": seed, "ants": rng.choice([1, 2, 8]),
                       "local_search": rng.random() < 0.8})
    cost_model = {key: rng.choice(values) for key, values in
                  (("lateness", [0, 0.1, 5]), ("agv_traffic", [0, 1, 3]), ("service_time", [0, 2])) if rng.random() < 0.3}
    if rng.random() < 0.6:
        ids = [c["id"] for c in body["cargo"]]
        free = rng.sample(ids, len(ids))
        body["agvs"] = [_agv(rng, k, where == "graph", free) for k in range(rng.randint(1, 3))]
        if rng.random() < 0.3:
            cost_model["change_penalty"] = rng.choice([0, 1, 10])
            body["baseline"] = {"routes": [{"agv": a["id"], "stops": rng.sample(ids, rng.randint(0, len(ids)))}
                                           for a in body["agvs"]]}
    if cost_model:
        body["cost_model"] = cost_model
    return body


@pytest.mark.parametrize("seed", range(60))
def test_a_mixed_request_is_a_plan_that_recomputes_or_a_422(client, seed):
    body = mixed_request(seed)
    check_answer(body, client.post("/v1/plans", json=body))
