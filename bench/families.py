"""Warehouse fleet families for the fleet benchmark, written apart from ``service.instances``.

The service's own generator (used by its tests and training) lays out one kind of
warehouse; tuning the fleet search on it and reporting on it would show only that kind.
These families vary what makes fleet plans hard, each on its own axis:

- aisle density: a pick every few bays (``sparse``) up to picks in most bays with
  several cargo at one bay (``dense``: zero-length legs between them);
- capacity tightness: routes per wave, with weight *and* size binding (slack over the
  wave's totals, per dimension);
- background traffic: hot aisles whose traffic exceeds their capacity, so the cheapest
  leg is often not the shortest;
- lifts: capacity 2 with background traffic, few of them;
- one-way aisles (asymmetric costs); special handling on a share of the cargo;
- fleet size 8, 16 or 30.

Layout: ``levels`` levels of ``aisles`` parallel aisles of ``bays`` bays (aisle a at
x = 2.5 a, bay b at y = b, level l at z = 5 l). Cross aisles join the aisles at both
ends and every ``cross_every`` bays. A dock node in front of level 0 is the depot.
Lifts join the levels at the front cross aisle. Report seeds and tuning seeds are kept
apart (``REPORT_SEEDS``, ``TUNING_SEEDS``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Family:
    cargo: int
    agvs: int
    levels: int = 3
    aisles: int = 16
    bays: int = 30
    cross_every: int = 15
    lifts: int = 3
    lift_capacity: float = 2.0
    one_way: bool = False
    density: str = "uniform"  # "uniform" over all bays, or "dense": clustered, several per bay
    hot_share: float = 0.2  # share of aisles whose traffic exceeds their capacity
    slack: float = 1.1  # fleet capacity over the wave's weight and size, each
    special_share: float = 0.2  # share of cargo with special handling 1.5 or 2


FAMILIES: dict[str, Family] = {
    # 200 picks over 1,920 bays, 8 AGVs: long legs, few routes.
    "sparse-k8": Family(cargo=200, agvs=8, aisles=16, bays=40, cross_every=20, hot_share=0.15),
    # 300 picks on 480 bays, most of them in a few busy aisles, several per bay.
    "dense-k16": Family(cargo=300, agvs=16, aisles=8, bays=20, cross_every=10, density="dense", lifts=2),
    # 400 picks, 30 AGVs: short routes, capacities tight in both dimensions.
    "tight-k30": Family(cargo=400, agvs=30, aisles=14, bays=30, slack=1.05, hot_share=0.25),
    # One-way aisles: asymmetric leg costs.
    "oneway-k16": Family(cargo=300, agvs=16, aisles=16, bays=30, one_way=True),
    # Many hot aisles and two lifts: paths leave the shortest ones.
    "hot-k16": Family(cargo=300, agvs=16, aisles=12, bays=30, lifts=2, hot_share=0.5, special_share=0.4),
}

REPORT_SEEDS = (101, 102, 103, 104, 105)
TUNING_SEEDS = (1, 2, 3)


def family_request(name: str, seed: int, solver: dict | None = None) -> dict:
    """A fleet PlanRequest body of family ``name`` at ``seed``."""
    f = FAMILIES[name]
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    nid = lambda l, a, b: f"L{l}A{a}B{b}"  # noqa: E731
    nodes = [{"id": "dock", "x": 2.5 * (f.aisles - 1) / 2, "y": -3.0, "z": 0.0}]
    nodes += [{"id": nid(l, a, b), "x": 2.5 * a, "y": float(b), "z": 5.0 * l}
              for l in range(f.levels) for a in range(f.aisles) for b in range(f.bays)]
    cross = sorted({0, f.bays - 1, *range(0, f.bays, f.cross_every)})
    edges: list[dict] = []
    for l in range(f.levels):
        hot = set(rng.choice(f.aisles, size=max(1, round(f.hot_share * f.aisles)), replace=False).tolist())
        for a in range(f.aisles):
            cap = float(rng.choice([3.0, 4.0, 6.0]))
            # Hot aisles run over capacity (1.2-2.5x), the others light (0.05-0.4x).
            load = rng.uniform(1.2, 2.5) if a in hot else rng.uniform(0.05, 0.4)
            for b in range(f.bays - 1):
                u, v = nid(l, a, b), nid(l, a, b + 1)
                if f.one_way and a % 2 == 1:
                    u, v = v, u
                edges.append({"source": u, "target": v, "capacity": cap,
                              "traffic": round(float(load * cap * rng.uniform(0.9, 1.1)), 3),
                              "directed": f.one_way})
        for b in cross:
            cap = 12.0 if b == 0 else 8.0
            for a in range(f.aisles - 1):
                edges.append({"source": nid(l, a, b), "target": nid(l, a + 1, b), "capacity": cap,
                              "traffic": round(float(cap * rng.uniform(0.1, 0.6)), 3)})
    for a in np.linspace(0, f.aisles - 1, f.lifts + 2)[1:-1].round().astype(int).tolist():
        for l in range(f.levels - 1):
            edges.append({"source": nid(l, a, 0), "target": nid(l + 1, a, 0), "capacity": f.lift_capacity,
                          "traffic": round(float(rng.uniform(0.5, 1.5)), 3)})
    mid = (f.aisles - 1) // 2
    edges.append({"source": "dock", "target": nid(0, mid, 0), "capacity": 20.0, "traffic": 2.0})

    bays = [(l, a, b) for l in range(f.levels) for a in range(f.aisles) for b in range(1, f.bays)]
    if f.density == "dense":
        # Picks crowd a third of the aisles; a bay may hold several.
        busy = rng.choice(f.levels * f.aisles, size=max(1, f.levels * f.aisles // 3), replace=False)
        pool = [x for x in bays if x[0] * f.aisles + x[1] in set(busy.tolist())]
        spots = [pool[k] for k in rng.integers(len(pool), size=f.cargo)]
    else:
        spots = [bays[k] for k in rng.choice(len(bays), size=f.cargo, replace=False)]
    weight = np.round(rng.lognormal(2.5, 0.7, f.cargo), 2)  # median 12, a long tail of heavy ones
    size = np.round(np.clip(0.04 * weight * rng.uniform(0.5, 1.5, f.cargo) + rng.uniform(0.1, 0.6, f.cargo),
                            0.1, 3.0), 3)
    special = np.where(rng.random(f.cargo) < f.special_share, rng.choice([1.5, 2.0], f.cargo), 1.0)
    cargo = [{"id": f"o{k}", "node": nid(*spot), "weight": float(weight[k]), "size": float(size[k]),
              "special": float(special[k])} for k, spot in enumerate(spots)]
    agvs = [{"id": f"agv-{k}", "capacity": {
        "weight": round(f.slack * max(weight.sum() / f.agvs, weight.max()), 2),
        "size": round(f.slack * max(size.sum() / f.agvs, size.max()), 3)}} for k in range(f.agvs)]
    body = {"warehouse": {"nodes": nodes, "edges": edges}, "depot": "dock", "cargo": cargo, "agvs": agvs}
    if solver:
        body["solver"] = solver
    return body
