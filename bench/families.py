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


def nid(level: int, aisle: int, bay: int) -> str:
    return f"L{level}A{aisle}B{bay}"


def layout(f: Family, rng: np.random.Generator) -> tuple[list[dict], list[dict]]:
    """The warehouse of family ``f``: nodes and edges, the depot ``dock`` in front of level 0."""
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
    return nodes, edges


def family_request(name: str, seed: int, solver: dict | None = None) -> dict:
    """A fleet PlanRequest body of family ``name`` at ``seed``."""
    f = FAMILIES[name]
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    nodes, edges = layout(f, rng)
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


# ------------------------------------------------------------------ transport orders


@dataclass(frozen=True)
class Transport:
    """Pallets from racks on every level to docks on level 0, due by their truck's departure."""

    warehouse: Family
    orders: int
    docks: int = 4
    pallets: int = 2  # an AGV carries at most this many at once
    service: float = 10.0  # time to pick or drop a pallet
    waves: int = 2  # departures per dock, spread over the horizon
    horizon: float = 1.3  # x the fleet's time lower bound (each order driven alone, shared by the AGVs)


TRANSPORT: dict[str, Transport] = {
    # 16 AGVs, 120 pallets, four docks, lifts of capacity 2.
    "pallets-k16": Transport(Family(cargo=0, agvs=16, aisles=12, bays=24, cross_every=12, lifts=2), orders=120),
    # 30 AGVs, 200 pallets over 16 aisles, three lifts; trucks leave in three waves.
    "pallets-k30": Transport(Family(cargo=0, agvs=30, aisles=16, bays=24, cross_every=12, lifts=3), orders=200,
                             docks=6, waves=3),
}


def transport_request(name: str, seed: int, solver: dict | None = None) -> dict:
    """A PlanRequest body of transport orders of family ``name`` at ``seed``: every cargo is a
    pallet with ``deliver_to`` a dock, its drop due by its truck's departure."""
    t = TRANSPORT[name]
    f = t.warehouse
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    nodes, edges = layout(f, rng)
    docks = np.linspace(0, f.aisles - 1, t.docks).round().astype(int).tolist()
    for k, a in enumerate(docks):
        nodes.append({"id": f"door{k}", "x": 2.5 * a, "y": -2.0, "z": 0.0})
        edges.append({"source": f"door{k}", "target": nid(0, a, 0), "capacity": 6.0, "traffic": 1.0})
    bays = [(l, a, b) for l in range(f.levels) for a in range(f.aisles) for b in range(1, f.bays)]
    spots = [bays[k] for k in rng.choice(len(bays), size=t.orders, replace=False)]
    door = rng.integers(t.docks, size=t.orders)
    # The time an order takes alone, from the AGVs' base (a lower bound: no lift waits, no traffic).
    base = np.array([2.5 * (f.aisles - 1) / 2, -3.0, 0.0])
    pick = np.array([(2.5 * a, b, 5.0 * l) for l, a, b in spots])
    drop = np.array([(2.5 * docks[d], -2.0, 0.0) for d in door])
    alone = (np.abs(pick - base).sum(1) + np.abs(drop - pick).sum(1) + np.abs(base - drop).sum(1)
             + 2 * t.service)
    horizon = t.horizon * alone.sum() / f.agvs
    departures = np.sort(rng.uniform(0.4, 1.0, (t.docks, t.waves)) * horizon, axis=1)
    due = departures[door, rng.integers(t.waves, size=t.orders)]
    due = np.maximum(due, 2.0 * alone)  # every order can be served alone in time
    weight = np.round(rng.uniform(150, 900, t.orders), 1)
    cargo = [{"id": f"p{k}", "node": nid(*spot), "weight": float(weight[k]), "size": 1.0,
              "special": float(rng.choice([1.0, 1.0, 1.5])), "service_time": t.service,
              "deliver_to": f"door{int(door[k])}", "deliver_service_time": t.service,
              "deliver_window": {"due": round(float(due[k]), 1)}}
             for k, spot in enumerate(spots)]
    agvs = [{"id": f"agv-{k}", "capacity": {"weight": 1000.0 * t.pallets / 2 + 500.0, "items": t.pallets}}
            for k in range(f.agvs)]
    body = {"warehouse": {"nodes": nodes, "edges": edges}, "depot": "dock", "cargo": cargo, "agvs": agvs}
    if solver:
        body["solver"] = solver
    return body
