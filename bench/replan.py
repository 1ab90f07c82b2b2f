"""Live re-planning over a simulated shift: from scratch, warm-started, and warm with a change penalty.

    python -m bench.replan                      # 8 hours, 30 AGVs, report seed 101
    python -m bench.replan --hours 1 --seed 1   # a tuning run

A warehouse of ``bench.families`` (3 levels, lifts of capacity 2) and a WMS that
releases orders to the AGVs: ``backlog`` at the shift's start (the night's), then
``rate`` an hour at random, each pickable at once and due ``due_after`` later (soft:
lateness is priced). 30 AGVs pick up to ``items`` orders a tour and bring them to the
dock. Every ``replan_every`` seconds
of simulated time, and at each breakdown, the simulation asks the service for a plan of
the state it is in: each AGV's position (its last stop, left at ``available_at``), the
cargo it has on board, and the stop it is driving to (committed); a broken AGV is out
until repaired, and the stops it had not reached go back to the open orders. The AGVs
then drive their new routes, on the times the plan gives, until the next re-plan.

Runs of the same shift (the same order book, the same breakdowns):

- ``scratch``: every re-plan from nothing;
- ``warm``: the plan in force is the request's baseline (the search's first plan);
- ``stable``: warm, with ``cost_model.change_penalty`` (one run per ``--change-penalty``).

Printed per run: total cost over the shift (the legs driven, at the plan's leg costs,
and the lateness of the picks) and per order picked (the runs pick different numbers
of orders in the shift: the fair comparison), orders picked and the share on time, the share of
published stops (planned, not yet reached, not committed) each re-plan changed (moved
to another AGV, reordered, or dropped), and re-plan latency p50 / p95 (validating the
request and planning, in process). Every ``--compare-every``-th warm re-plan is also
planned from scratch for 5 s: the warm plan's objective over that one's.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.families import Family, layout, nid
from service.config import Settings
from service.domain.schemas import PlanRequest
from service.planning.planner import Planner
from service.planning.underway import longest_increasing_run
from service.runtime import warmup


@dataclass(frozen=True)
class Scenario:
    hours: float = 8.0
    backlog: int = 300  # orders open at the start
    rate: float = 250.0  # orders released an hour after it (the 2,000 over 8 hours)
    agvs: int = 30
    due_after: float = 2700.0  # an order is due this long after its release (s)
    items: int = 4  # orders an AGV carries at once
    service: float = 10.0  # seconds to pick
    replan_every: float = 30.0
    breakdowns: int = 8  # over the shift, fleet-wide
    repair: float = 600.0
    lateness: float = 0.05  # cost per second late
    time_limit_ms: int = 200
    reference_ms: int = 5000  # the from-scratch plan a warm re-plan is compared with
    change_penalty: float = 20.0  # the stable runs': cost per published stop changed (half per reordered)
    warehouse: Family = Family(cargo=0, agvs=30, aisles=14, bays=30, cross_every=15, lifts=2)


@dataclass(frozen=True)
class Order:
    id: str
    node: str
    released: float
    weight: float
    size: float
    special: float


@dataclass
class AgvState:
    id: str
    node: str = "dock"  # its last stop (or the dock)
    free_at: float = 0.0  # when it left (or may leave) node
    on_board: list[str] = field(default_factory=list)
    route: dict | None = None  # the route in force, as the service answered it
    done: int = 0  # its visits served
    broken_until: float = -np.inf


def scenario_requests(sc: Scenario, seed: int) -> tuple[dict, list[Order], list[tuple[float, int]]]:
    """The warehouse, the orders (in release order) and the breakdowns (time, AGV)."""
    rng = np.random.default_rng([seed, 23])
    nodes, edges = layout(sc.warehouse, rng)
    f = sc.warehouse
    bays = [(lv, a, b) for lv in range(f.levels) for a in range(f.aisles) for b in range(1, f.bays)]
    horizon = sc.hours * 3600.0
    arrivals = np.cumsum(rng.exponential(3600.0 / sc.rate, int(2 * sc.rate * sc.hours) + 10))
    released = np.r_[np.zeros(sc.backlog), arrivals[arrivals < horizon]]
    n = len(released)
    weight = np.round(rng.lognormal(2.5, 0.7, n), 2)
    spots = rng.integers(len(bays), size=n)
    orders = [Order(f"o{k}", nid(*bays[spots[k]]), float(released[k]), float(weight[k]),
                    float(np.round(rng.uniform(0.2, 1.0), 2)), float(rng.choice([1.0, 1.0, 1.0, 1.5])))
              for k in range(n)]
    broken = sorted((float(t), int(a)) for t, a in zip(rng.uniform(0.1, 0.9, sc.breakdowns) * horizon,
                                                      rng.integers(sc.agvs, size=sc.breakdowns)))
    return {"nodes": nodes, "edges": edges}, orders, broken


class Shift:
    """One run of the shift under one re-planning mode."""

    def __init__(self, sc: Scenario, warehouse: dict, orders: list[Order], mode: str, planner: Planner,
                 penalty: float = 0.0):
        self.sc, self.warehouse, self.mode, self.planner, self.penalty = sc, warehouse, mode, planner, penalty
        self.orders = {o.id: o for o in orders}
        self.book = orders
        self.agvs = [AgvState(f"agv-{k}") for k in range(sc.agvs)]
        self.picked: dict[str, float] = {}  # order id -> service start
        self.cost = 0.0
        self.latency: list[float] = []
        self.changed: list[np.ndarray] = []  # per re-plan: published stops moved, reordered, dropped, all
        self.plans = 0

    # -------------------------------------------------------------- driving
    def drive(self, t: float) -> None:
        """Every AGV serves what its route reaches by t."""
        for a in self.agvs:
            if a.route is None or a.broken_until > t:
                continue
            visits, legs = a.route["visits"], a.route["legs"]
            while a.done < len(visits) and visits[a.done]["departure"] <= t:
                v = visits[a.done]
                self.cost += legs[a.done]["cost"]
                self.picked[v["cargo"]] = v["start"]
                self.cost += self.sc.lateness * v["late"]
                a.on_board.append(v["cargo"])
                a.node, a.free_at = self.orders[v["cargo"]].node, v["departure"]
                a.done += 1
            if a.done == len(visits) and a.route["end_time"] <= t:
                self.cost += legs[-1]["cost"]
                a.node, a.free_at, a.on_board, a.route = "dock", a.route["end_time"], [], None

    def break_down(self, t: float, k: int) -> None:
        a = self.agvs[k]
        if a.broken_until > t:
            return
        self.drive(t)
        a.route, a.done = None, 0  # what it had not reached goes back to the open orders
        a.broken_until = t + self.sc.repair
        a.free_at = max(a.free_at, a.broken_until)

    # -------------------------------------------------------------- planning
    def request(self, t: float, seed: int) -> tuple[dict, dict[str, list[str]]]:
        """The state at t as a plan request, and each AGV's published stops."""
        agvs, cargo_ids, published = [], [], {}
        for a in self.agvs:
            if a.broken_until > t:
                continue
            rest = [v["cargo"] for v in a.route["visits"][a.done:]] if a.route else []
            committed = rest[:1]  # the stop it is driving to
            published[a.id] = rest[1:]
            agvs.append({"id": a.id, "position": a.node, "end": "dock", "capacity": {"items": self.sc.items},
                         "available_at": round(max(a.free_at, t) if a.route is None else a.free_at, 3),
                         "on_board": list(a.on_board), "committed": committed})
            cargo_ids += a.on_board + committed
        taken = set(cargo_ids) | set(self.picked)
        cargo_ids += [o.id for o in self.book if o.released <= t and o.id not in taken]
        cargo = [{"id": o.id, "node": o.node, "weight": o.weight, "size": o.size, "special": o.special,
                  "window": {"ready": o.released, "due": o.released + self.sc.due_after}}
                 for o in (self.orders[c] for c in dict.fromkeys(cargo_ids))]
        body = {"warehouse": self.warehouse, "depot": "dock", "cargo": cargo, "agvs": agvs,
                "cost_model": {"service_time": self.sc.service, "lateness": self.sc.lateness},
                "solver": {"time_limit_ms": self.sc.time_limit_ms, "seed": seed}}
        if self.mode != "scratch" and any(a.route for a in self.agvs):
            body["baseline"] = {"routes": [{"agv": a.id, "stops": [v["cargo"] for v in a.route["visits"]]}
                                           for a in self.agvs if a.route is not None and a.broken_until <= t]}
            if self.mode == "stable":
                body["cost_model"]["change_penalty"] = self.penalty
        return body, published

    def replan(self, t: float, seed: int) -> tuple[dict, dict | None]:
        """The plan of the state at t, put in force (None: nothing open, nothing to plan)."""
        self.drive(t)
        body, published = self.request(t, seed)
        if not body["cargo"]:  # every AGV empty and nothing open: the routes in force drive on
            return body, None
        start = time.perf_counter()
        plan = self.planner.plan(PlanRequest.model_validate(body)).model_dump(mode="json", by_alias=True)
        self.latency.append(time.perf_counter() - start)
        self.plans += 1
        new = {r["agv"]: r for r in plan["routes"]}
        self.changed.append(changed_stops(published, {k: r["stops"] for k, r in new.items()}))
        for a in self.agvs:
            if a.broken_until <= t:
                a.route, a.done = new.get(a.id), 0  # none: it waits where it is
        return body, plan


def changed_stops(published: dict[str, list[str]], after: dict[str, list[str]]) -> np.ndarray:
    """Of the published stops: (moved to another AGV, reordered, dropped from the plan, all)."""
    where = {c: (k, i) for k, stops in after.items() for i, c in enumerate(stops)}
    out = np.zeros(4)
    for k, stops in published.items():
        mine = [c for c in stops if where.get(c, (None,))[0] == k]
        dropped = sum(1 for c in stops if c not in where)
        ranks = [where[c][1] for c in mine]
        out += (len(stops) - len(mine) - dropped, len(ranks) - longest_increasing_run(ranks), dropped, len(stops))
    return out


def run(sc: Scenario, seed: int, modes: list[str], compare_every: int, planner: Planner,
        penalties: tuple[float, ...] = ()) -> dict:
    """Each mode's shift (``stable`` once per penalty, default the scenario's)."""
    warehouse, orders, broken = scenario_requests(sc, seed)
    horizon = sc.hours * 3600.0
    # Compile the kernels and freeze the heap as the service does before it reports ready:
    # a warm-up on the shift's own first state had compiled for longer than its limit, so
    # its re-routing compiled inside the first re-plan (1.2 s), and without the freeze a
    # full collection (67-69 ms) fell inside a re-plan now and then.
    warmup.prepare(planner)
    out: dict = {}
    runs = [(m, p) for m in modes for p in ((penalties or (sc.change_penalty,)) if m == "stable" else (0.0,))]
    for mode, penalty in runs:
        label = f"stable {penalty:g}" if mode == "stable" else mode
        shift = Shift(sc, warehouse, orders, mode, planner, penalty)
        events = [(float(t), None) for t in np.arange(0.0, horizon, sc.replan_every)] + \
                 [(t, k) for t, k in broken]
        ratios, open_counts = [], []
        for i, (t, k) in enumerate(sorted(events, key=lambda e: (e[0], e[1] is None))):
            if k is not None:
                shift.break_down(t, k)
            body, plan = shift.replan(t, seed=i)
            if plan is None:
                continue
            open_counts.append(len(body["cargo"]))
            loaded = len(body["cargo"]) >= 0.8 * sc.backlog  # the backlog's re-plans
            if mode == "warm" and compare_every and "baseline" in body and (
                    shift.plans % compare_every == 0 or loaded and len(ratios) < 6):
                cold = {**body, "solver": {"time_limit_ms": sc.reference_ms, "seed": i}}
                cold.pop("baseline", None)
                ref = planner.plan(PlanRequest.model_validate(cold))
                # Comparable where both leave as many orders for later (the objective's first key).
                ratios.append(plan["totals"]["cost"] / max(ref.totals.cost, 1e-9)
                              if len(plan["unassigned"]) == len(ref.unassigned) else float("nan"))
        shift.drive(horizon)
        on_time = [start <= shift.orders[o].released + sc.due_after + 1e-6 for o, start in shift.picked.items()]
        lat = np.array(shift.latency) * 1000.0
        busy = lat[np.array(open_counts) >= 0.8 * sc.backlog]
        out[label] = {
            "cost": shift.cost, "cost_per_pick": shift.cost / max(1, len(shift.picked)), "picked": len(shift.picked),
            "on_time": float(np.mean(on_time)) if on_time else 0.0,
            **_changes(np.array(shift.changed)),
            "p50_ms": float(np.percentile(lat, 50)), "p95_ms": float(np.percentile(lat, 95)),
            "replans": shift.plans, "open_mean": float(np.mean(open_counts)), "open_max": int(max(open_counts)),
            "loaded_replans": len(busy), "loaded_p50_ms": float(np.percentile(busy, 50)) if len(busy) else None,
            "loaded_p95_ms": float(np.percentile(busy, 95)) if len(busy) else None,
            "vs_5s": [float(r) for r in ratios],
        }
        print(json.dumps({label: out[label]}), flush=True)
    return out


def _changes(c: np.ndarray) -> dict:
    """Per re-plan with published stops: the share changed (mean, p95), and over the shift
    the shares moved, reordered and dropped."""
    c = c[c[:, 3] > 0]
    share = c[:, :3].sum(1) / c[:, 3]
    total = max(c[:, 3].sum(), 1.0)
    return {"changed_mean": float(share.mean()) if len(c) else 0.0,
            "changed_p95": float(np.percentile(share, 95)) if len(c) else 0.0,
            "moved": float(c[:, 0].sum() / total), "reordered": float(c[:, 1].sum() / total),
            "dropped": float(c[:, 2].sum() / total)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=Scenario.hours)
    ap.add_argument("--backlog", type=int, default=Scenario.backlog, help="orders open at the start")
    ap.add_argument("--rate", type=float, default=Scenario.rate, help="orders released an hour after the start")
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--modes", nargs="+", default=["scratch", "warm", "stable"])
    ap.add_argument("--time-limit-ms", type=int, default=Scenario.time_limit_ms)
    ap.add_argument("--change-penalty", type=float, nargs="+", default=[Scenario.change_penalty],
                    help="one stable run per penalty")
    ap.add_argument("--compare-every", type=int, default=80)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    sc = Scenario(hours=args.hours, backlog=args.backlog, rate=args.rate, time_limit_ms=args.time_limit_ms)
    planner = Planner(Settings())
    out = run(sc, args.seed, args.modes, args.compare_every, planner, tuple(args.change_penalty))
    print(f"\nbench.replan on {platform.processor() or platform.machine()}: {sc.hours:g} h, {sc.backlog} orders "
          f"open at the start and {sc.rate:g} an hour, "
          f"{sc.agvs} AGVs, re-plan every {sc.replan_every:g} s and at {sc.breakdowns} breakdowns, "
          f"{sc.time_limit_ms} ms per re-plan, seed {args.seed}\n")
    base = out.get("scratch") or next(iter(out.values()))
    print("| mode | total cost | vs scratch | per pick | picked | on time | published changed (mean / p95) | "
          "moved / reordered / dropped | latency p50 / p95 | ... with >= 80% of the backlog open | open orders "
          "(mean / max) | warm / 5 s scratch |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for mode, r in out.items():
        same = [x for x in r["vs_5s"] if not np.isnan(x)]
        warm = f"{np.mean(same):.4f} ({len(same)} of {len(r['vs_5s'])})" if r["vs_5s"] else ""
        loaded = (f"{r['loaded_p50_ms']:.0f} / {r['loaded_p95_ms']:.0f} ms ({r['loaded_replans']})"
                  if r["loaded_replans"] else "")
        print(f"| {mode} | {r['cost']:.0f} | {r['cost'] / base['cost']:.4f} | {r['cost_per_pick']:.2f} | "
              f"{r['picked']} | {r['on_time']:.1%} | {r['changed_mean']:.1%} / {r['changed_p95']:.1%} | "
              f"{r['moved']:.1%} / {r['reordered']:.1%} / {r['dropped']:.1%} | "
              f"{r['p50_ms']:.0f} / {r['p95_ms']:.0f} ms | {loaded} | {r['open_mean']:.0f} / {r['open_max']} | {warm} |")
    if args.json:
        args.json.write_text(json.dumps({"scenario": sc.__dict__ | {"warehouse": sc.warehouse.__dict__},
                                         "seed": args.seed, "results": out}, indent=1, default=str))


if __name__ == "__main__":
    main()
