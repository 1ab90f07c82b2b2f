"""Seeded instance generators: 3D warehouses and uniform TSP, as request bodies.

Used by the tests, the benchmarks and training, so all three read the same kind of
warehouse: levels of parallel aisles joined by cross-aisles, lifts between levels,
hot aisles carrying traffic, and optionally one-way aisles (asymmetric costs).
"""

from __future__ import annotations

import numpy as np


def warehouse_request(
    n_cargo: int,
    seed: int,
    levels: int = 4,
    aisles: int = 12,
    slots: int = 30,
    lifts: int = 3,
    one_way: bool = False,
    hot_aisles: int = 3,
    solver: dict | None = None,
    lift_capacity: float | tuple[float, float] = 5.0,
) -> dict:
    """A PlanRequest body for a generated multi-level warehouse.

    Nodes sit on a grid per level: aisle ``a`` at x = 3a, slot ``s`` at y = s, level
    ``l`` at z = 4l. Aisles run along y; cross-aisles at both ends and in the middle
    run along x; ``lifts`` columns join every level. With ``one_way`` the aisles
    alternate direction. ``hot_aisles`` aisles get heavy traffic, the rest light.
    ``lift_capacity`` is each lift's capacity, or a (low, high) range drawn per lift.
    """
    rng = np.random.default_rng(seed)
    if n_cargo > levels * aisles * slots - 1:
        raise ValueError(f"{n_cargo} cargo do not fit {levels * aisles * slots - 1} slots")
    nid = lambda l, a, s: (l * aisles + a) * slots + s  # noqa: E731
    nodes = [
        {"id": nid(l, a, s), "x": 3.0 * a, "y": float(s), "z": 4.0 * l}
        for l in range(levels) for a in range(aisles) for s in range(slots)
    ]
    hot = set(rng.choice(aisles, size=min(hot_aisles, aisles), replace=False).tolist())
    cross = sorted({0, slots // 2, slots - 1})
    edges = []
    for l in range(levels):
        for a in range(aisles):
            traffic = rng.uniform(10, 30) if a in hot else rng.uniform(0, 4)
            for s in range(slots - 1):
                u, v = nid(l, a, s), nid(l, a, s + 1)
                if one_way and a % 2 == 1:
                    u, v = v, u
                edges.append({"source": u, "target": v, "traffic": round(float(traffic), 3),
                              "directed": one_way})
        for s in cross:
            for a in range(aisles - 1):
                edges.append({"source": nid(l, a, s), "target": nid(l, a + 1, s),
                              "traffic": round(float(rng.uniform(0, 6)), 3)})
    lift_at = rng.choice(aisles, size=min(lifts, aisles), replace=False)
    for a in lift_at.tolist():
        if isinstance(lift_capacity, tuple):
            cap = round(float(rng.uniform(*lift_capacity)), 3)
        else:
            cap = float(lift_capacity)
        for l in range(levels - 1):
            edges.append({"source": nid(l, a, 0), "target": nid(l + 1, a, 0), "capacity": cap,
                          "traffic": round(float(rng.uniform(0, 3)), 3)})
    depot = nid(0, 0, 0)
    spots = rng.choice(np.arange(1, len(nodes)), size=n_cargo, replace=False)
    cargo = [
        {
            "id": f"c{k}",
            "node": int(node),
            "size": round(float(rng.uniform(0.2, 2.0)), 3),
            "weight": round(float(rng.uniform(1, 40)), 3),
            "special": round(float(rng.choice([1.0, 1.0, 1.0, 1.5, 2.0])), 3),
        }
        for k, node in enumerate(spots)
    ]
    body = {"warehouse": {"nodes": nodes, "edges": edges}, "depot": depot, "cargo": cargo}
    if solver:
        body["solver"] = solver
    return body


def fleet_request(
    n_cargo: int,
    n_agvs: int,
    seed: int,
    levels: int = 3,
    aisles: int = 16,
    slots: int = 30,
    one_way: bool = False,
    slack: float = 1.15,
    solver: dict | None = None,
) -> dict:
    """A fleet PlanRequest body: a warehouse with narrow lifts (capacity 2-3) and AGVs
    whose weight and item capacities, summed, exceed the wave's by ``slack``.

    Every AGV starts and ends at the depot on level 0, so routes to the upper levels share
    the lifts: the case where routes congest each other.
    """
    body = warehouse_request(
        n_cargo, seed, levels=levels, aisles=aisles, slots=slots, lifts=3, one_way=one_way,
        solver=solver, lift_capacity=(2.0, 3.0),
    )
    weight = sum(c["weight"] for c in body["cargo"])
    body["agvs"] = [
        {"id": f"agv-{k}", "capacity": {"weight": round(slack * weight / n_agvs, 1),
                                        "items": int(np.ceil(slack * n_cargo / n_agvs))}}
        for k in range(n_agvs)
    ]
    return body


def tsp_coords(n: int, seed: int) -> np.ndarray:
    """n uniform points in the unit square (the DeepACO/GFACS distribution)."""
    return np.random.default_rng(seed).random((n, 2))


def tsp_request(coords: np.ndarray, solver: dict | None = None) -> dict:
    """A euclidean PlanRequest that is exactly the TSP on ``coords`` (first = depot).

    alpha = beta = delta = 0, gamma = 1, special 1: leg cost = euclidean distance.
    """
    body = {
        "depot": {"x": float(coords[0, 0]), "y": float(coords[0, 1])},
        "metric": "euclidean",
        "cargo": [{"id": k, "x": float(x), "y": float(y)} for k, (x, y) in enumerate(coords[1:], start=1)],
        "cost_model": {"alpha": 0.0, "beta": 0.0, "gamma": 1.0, "delta": 0.0},
    }
    if solver:
        body["solver"] = solver
    return body
