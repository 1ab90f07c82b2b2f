"""CARL over fleet plans: the NAHACO network trained for the fleet colony's construction.

    python -m service train --purpose fleet --start-from 3 --minutes 25 --version 4

A fleet model reads the route features and, per stop, the fleet's (features.fleet_nodes:
demand over the AGVs' capacities, distance to a lift, background traffic, cost from the
AGVs' starts). Each step samples ``ants`` fleet plans per instance the way the fleet
colony's ants build them (:func:`service.aco.route_search.construct`: vehicle by vehicle,
each route taking the next stop with p ∝ eta^beta among those that fit what is left of its
capacity, closing when none does), prices every plan with the request's whole cost model
(each leg's Eq. 9 cost plus the congestion the routes induce on each other,
sum_e w_e (F_e^2 - sum_r f_re^2), legs on their shortest paths) and follows the signed
CARL loss (:func:`service.model.carl.carl_loss`).

Checkpoints are chosen by what the network is trained for: the cheapest of ``VAL_ANTS``
sampled plans per instance, against the same with Eq. 7 (beta 2). A version is promoted by
what fleets are served (:func:`judge_fleet`): held-out instances planned through the
planner for a fixed number of iterations, against Eq. 7 and against the model fleets plan
with by default before it (the route default, or an older fleet model). Training
instances are the fleet benchmark's warehouse families (:mod:`bench.families`) at seeds
neither tuned nor reported on, so this runs from the repository root.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numba as nb
import numpy as np
import torch

from service.aco.fleet import FleetParams
from service.aco.matrix import normalised_power
from service.domain.problem import Problem, build_problem
from service.domain.schemas import PlanRequest
from service.model import features as feats
from service.model.carl import carl_loss
from service.model.network import NahacoNet
from service.model.training import (
    TrainConfig,
    export,
    fit,
    loaded_store,
    promotion,
    record_promotion,
    seeded_run,
)
from service.planning.fleet import capacities, leg_paths

log = logging.getLogger("service.train")

TRAIN_SEEDS = range(1000, 2000)  # of the families: tuning uses 1-3, the benches report 101-106
VALIDATION_SEEDS = (2001, 2002, 2003)
PROMOTION_SEEDS = (3001, 3002, 3003, 3004, 3005)
# Promotion plans every held-out instance through the planner for this many iterations: a
# cheaper start for the colony's ants is not a cheaper plan (v4's sampled plans were 17%
# below Eq. 7's and its 1 s plans 0.3% above, bench/RESULTS.md), so a fleet model is
# promoted on what fleets are served, not on what it was trained for. An iteration budget,
# not a time limit: the same plans on any machine and in any run (25 fleets at 1 s spread
# by half a point between two runs), about 1.5 s of a 300-cargo fleet's search here.
PROMOTION_ITERATIONS = 20
VAL_ANTS = 16
CANDIDATES = FleetParams.candidates
EXPERT_BETA = 2.0
_EPS = 1e-9
FLEET_AXES = ("sampled plan cost / Eq. 7's best of 4", f"validation: best of {VAL_ANTS} sampled plans vs Eq. 7 (%)")


@dataclass
class FleetSample:
    """One fleet instance, precomputed for sampling and pricing plans."""

    problem: Problem
    capacity: np.ndarray  # (K, 3)
    nodes: torch.Tensor
    edge_index: torch.Tensor
    edges: torch.Tensor
    dynamic: torch.Tensor
    base: torch.Tensor  # (n, n) off-candidate heuristic of the stops
    log_expert: torch.Tensor  # (P, n) log Eq. 7 from every place to the stops, normalised
    demand: torch.Tensor  # (n, 3) weight, size, item per stop (the depot 0)
    start: np.ndarray  # (K,) places
    end: np.ndarray  # (K,)
    cost: np.ndarray  # (P, P) Eq. 9 leg costs
    paths: tuple | None  # (pred, tail, chain, nodes, w) of the induced congestion; None: none


def family_pool(seeds: list[int]) -> list[PlanRequest]:
    """Requests of every fleet family at each of ``seeds``."""
    try:
        from bench.families import FAMILIES, family_request
    except ImportError as exc:  # pragma: no cover - an installed package without the repository
        raise SystemExit("fleet training reads the fleet benchmark's families: run it from the repository root") \
            from exc
    return [PlanRequest.model_validate(family_request(name, seed)) for seed in seeds for name in FAMILIES]


def to_fleet_sample(request: PlanRequest, k: int) -> FleetSample:
    problem = build_problem(request)
    cap = capacities(request)
    f = feats.build_fleet(problem, cap, k)
    n = problem.n
    demand = feats.stop_demand(problem)
    expert = normalised_power(np.ascontiguousarray(problem.cost, dtype=np.float64), 1.0, True)[:, :n]
    lp = leg_paths(problem, request)
    return FleetSample(
        problem=problem, capacity=cap,
        nodes=torch.from_numpy(f.nodes), edge_index=torch.from_numpy(f.edge_index),
        edges=torch.from_numpy(f.edges), dynamic=torch.from_numpy(f.dynamic),
        base=torch.from_numpy(feats.off_candidate(problem.cost[:n, :n])).float(),
        log_expert=torch.from_numpy(np.log(expert)).float(), demand=torch.from_numpy(demand).float(),
        start=problem.agv_start.astype(np.int64), end=problem.agv_end.astype(np.int64),
        cost=np.ascontiguousarray(problem.cost, dtype=np.float64),
        paths=None if lp is None else (lp.pred, lp.tail, lp.chain, lp.nodes, lp.w),
    )


def network_rows(model: torch.nn.Module, s: FleetSample) -> torch.Tensor:
    """(P, n) log heuristic of each place's legs to the stops: the network's from the stops
    (differentiable), Eq. 7 from the AGVs' terminals, as the planner combines them."""
    out = model(s.nodes, s.edge_index, s.edges, s.dynamic).clamp_min(feats.OFF_CANDIDATE)
    eta = s.base.clone()
    eta[s.edge_index[0], s.edge_index[1]] = out
    n = eta.shape[0]
    return torch.cat([torch.log(eta), s.log_expert[n:]], dim=0)


Plan = list[tuple[int, list[int]]]  # (vehicle, its stops in order) per route that drives


def sample_plans(rows: torch.Tensor, s: FleetSample, n_ants: int, beta: float,
                 gen: torch.Generator) -> tuple[list[Plan], torch.Tensor]:
    """``n_ants`` fleet plans drawn as the fleet colony's ants draw them (tau = 1): vehicles
    in a random order, each route taking the next stop with p ∝ exp(beta * rows[place])
    among the unvisited stops of the place's candidate list that fit what is left of its
    capacity (all that fit where none of those does), closing when none does. Returns the
    plans and each one's log-probability (differentiable in ``rows``)."""
    n, k = s.demand.shape[0], len(s.start)
    cap = torch.from_numpy(s.capacity).float()
    order = torch.stack([torch.randperm(k, generator=gen) for _ in range(n_ants)])  # (A, K)
    visited = torch.zeros(n_ants, n, dtype=torch.bool)
    visited[:, 0] = True  # the depot is no customer
    slot = torch.zeros(n_ants, dtype=torch.long)  # each ant's position in its vehicle order
    veh = order[:, 0].clone()
    cur = torch.from_numpy(s.start)[veh]
    load = torch.zeros(n_ants, 3)
    done = torch.zeros(n_ants, dtype=torch.bool)
    logp = torch.zeros(n_ants)
    plans: list[Plan] = [[] for _ in range(n_ants)]
    open_route: list[list[int]] = [[] for _ in range(n_ants)]
    ants = torch.arange(n_ants)
    start = torch.from_numpy(s.start)
    # The colony's candidate lists: each place's CANDIDATES stops of highest heuristic (itself
    # and the depot excluded); a route draws among them first, over every stop that fits only
    # where none of them does.
    ranked = rows.detach().clone()
    ranked[:, 0] = float("-inf")
    ranked[torch.arange(n), torch.arange(n)] = float("-inf")
    cand = torch.zeros_like(ranked, dtype=torch.bool)
    cand.scatter_(1, ranked.topk(min(CANDIDATES, n - 1), dim=1).indices, True)
    while not bool(done.all()):
        fits = ((load[:, None, :] + s.demand[None]) <= cap[veh][:, None, :] + _EPS).all(-1) & ~visited
        can = fits.any(1) & ~done
        if bool(can.any()):
            a = ants[can]
            near = fits[a] & cand[cur[a]]
            allowed = torch.where(near.any(1, keepdim=True), near, fits[a])
            logits = (beta * rows[cur[a]]).masked_fill(~allowed, float("-inf"))
            log_probs = torch.log_softmax(logits, dim=1)
            nxt = torch.multinomial(log_probs.detach().exp(), 1, generator=gen).squeeze(1)
            logp = logp.index_add(0, a, log_probs[torch.arange(len(a)), nxt])
            visited[a, nxt] = True
            load[a] += s.demand[nxt]
            cur[a] = nxt
            for i, j in zip(a.tolist(), nxt.tolist()):
                open_route[i].append(j)
        close = ~can & ~done
        for i in ants[close].tolist():  # nothing fits: the route ends, the next vehicle starts
            if open_route[i]:
                plans[i].append((int(veh[i]), open_route[i]))
            open_route[i] = []
            slot[i] += 1
            if slot[i] >= k or bool(visited[i].all()):
                done[i] = True
                continue
            veh[i] = order[i, slot[i]]
            cur[i] = start[veh[i]]
            load[i] = 0.0
    return plans, logp


@nb.njit(cache=True, nogil=True)
def _induced(legs_from, legs_to, route_of, n_routes, pred, tail, chain, nodes, w):  # pragma: no cover
    """sum_c w_c (F_c^2 - sum_r f_rc^2) of legs on their shortest paths (place i's tree):
    planning.fleet.legs_cost's induced congestion, compiled for the training's every plan
    (0.23 against 2.55 ms a 400-cargo plan; a test holds the two to the same figure)."""
    flow = np.zeros((n_routes, w.shape[0]))
    for q in range(legs_from.shape[0]):
        i, v = legs_from[q], nodes[legs_to[q]]
        target = nodes[i]
        while v != target:
            a = pred[i, v]
            if a < 0:
                break
            flow[route_of[q], chain[a]] += 1.0
            v = tail[a]
    total = 0.0
    for c in range(w.shape[0]):
        f, own = 0.0, 0.0
        for r in range(n_routes):
            f += flow[r, c]
            own += flow[r, c] * flow[r, c]
        total += w[c] * (f * f - own)
    return total


def plan_cost(s: FleetSample, plan: Plan) -> float:
    """A plan's cost under the request's cost model (DESIGN.md), legs on their shortest
    paths: leg costs plus the congestion its routes induce on each other. A stop left
    unserved (the fleet ran out of vehicles) costs an out-and-back trip from the first
    AGV's start to it."""
    legs_from, legs_to, route_of = [], [], []
    for r, (k, stops) in enumerate(plan):
        places = [int(s.start[k]), *stops, int(s.end[k])]
        legs_from += places[:-1]
        legs_to += places[1:]
        route_of += [r] * (len(places) - 1)
    a, b = np.asarray(legs_from, np.int64), np.asarray(legs_to, np.int64)
    total = float(s.cost[a, b].sum())
    if s.paths is not None and plan:
        total += _induced(a, b, np.asarray(route_of, np.int64), len(plan), *s.paths)
    served = np.zeros(s.problem.n, bool)
    served[[j for _, stops in plan for j in stops]] = True
    missing = np.flatnonzero(~served[1:]) + 1
    return total + float((s.cost[s.start[0], missing] + s.cost[missing, s.end[0]]).sum())


def best_of(rows: torch.Tensor, s: FleetSample, beta: float, seed: int, ants: int = VAL_ANTS) -> float:
    """The cheapest of ``ants`` plans sampled on ``rows`` (seeded): what a heuristic gives
    the fleet colony's construction."""
    with torch.inference_mode():
        plans, _ = sample_plans(rows, s, ants, beta, torch.Generator().manual_seed(seed))
    return min(plan_cost(s, p) for p in plans)


def construction_gap(model: torch.nn.Module, samples: list[FleetSample], expert: list[float], beta: float) -> float:
    """Mean cheapest sampled plan with the network over the same with Eq. 7, minus one."""
    model.eval()
    with torch.inference_mode():
        gaps = [best_of(network_rows(model, s), s, beta, seed=1) / e - 1.0 for s, e in zip(samples, expert)]
    model.train()
    return float(np.mean(gaps))


def expert_costs(samples: list[FleetSample]) -> list[float]:
    return [best_of(s.log_expert, s, EXPERT_BETA, seed=1) for s in samples]


def widened(state: dict[str, torch.Tensor], node_in: int) -> dict[str, torch.Tensor]:
    """A route model's weights for a fleet network: the node embedding takes the fleet's
    extra node features with zero weights, so the fleet model starts out as the route
    model and training moves it from there."""
    out = dict(state)
    w = state["node_embed.weight"]
    out["node_embed.weight"] = torch.cat([w, torch.zeros(w.shape[0], node_in - w.shape[1])], dim=1)
    return out


def architecture(state: dict[str, torch.Tensor]) -> dict[str, int]:
    """NahacoNet's constructor arguments (but its inputs) of a state dict."""
    def count(prefix: str, leaf: str) -> int:
        return sum(1 for key in state if key.startswith(prefix) and key.endswith(leaf))

    return {"width": state["node_embed.weight"].shape[0], "layers": count("layers.", ".e.weight"),
            "att": state["fusion.ws.weight"].shape[0], "hidden": state["hidden.0.weight"].shape[0],
            "mlp_layers": count("hidden.", ".weight") + 1}


def judge_fleet(models, version: int, forced: bool = False) -> dict:
    """Whether fleet model ``version`` of the loaded store ``models`` may plan fleets by
    default: the held-out fleet instances (the families at PROMOTION_SEEDS) planned through
    the planner for PROMOTION_ITERATIONS iterations with Eq. 7, with it, and with the model
    fleets plan with by default among the other versions; each gap is the mean of cost /
    Eq. 7's - 1 (total cost)."""
    from service.config import Settings
    from service.model.threads import single_threaded_kernels
    from service.planning.planner import Planner

    candidate = models.get(version, "fleet")
    base = models.default(exclude=version, purpose="fleet")
    single_threaded_kernels()  # as the service plans
    planner = Planner(Settings(model_store=models.root, model_name=models.name, warmup=False), models)
    versions = {"candidate": candidate.ref.version} | ({"baseline": base.ref.version} if base is not None else {})

    def plan(request: PlanRequest, model_version: int | None) -> float:
        solver = {"iterations": PROMOTION_ITERATIONS, "stop_when_converged": False, "seed": 1,
                  "heuristic": "expert" if model_version is None else "neural", "model_version": model_version}
        return planner.plan(request.model_copy(update={"solver": request.solver.model_copy(update=solver)})
                            ).totals.cost

    requests = family_pool(list(PROMOTION_SEEDS))
    plan(requests[0], None)  # compile before any clock starts
    gaps: dict[str, list[float]] = {key: [] for key in versions}
    for request in requests:
        expert = plan(request, None)
        for key, v in versions.items():
            gaps[key].append(plan(request, v) / expert - 1.0)
    decision = promotion(float(np.mean(gaps["candidate"])), base.ref.version if base is not None else None,
                         float(np.mean(gaps["baseline"])) if base is not None else None, forced)
    decision["protocol"] = (f"{len(requests)} held-out fleet instances (the families at seeds "
                            f"{list(PROMOTION_SEEDS)}) planned through the planner for {PROMOTION_ITERATIONS} "
                            "iterations, solver seed 1, with Eq. 7, this version and the fleets' default among the "
                            "others: mean total cost over Eq. 7's - 1")
    return decision


def train_fleet(cfg: TrainConfig, store: Path, start: dict | None = None) -> dict:
    """Train a fleet model with ``cfg``, from the route weights ``start`` if given; returns
    the best checkpoint's metrics, the model in ``run_dir/best.pt``, exported and judged
    (:func:`judge_fleet`) if asked."""
    rng, gen, run = seeded_run(cfg)
    n_seeds = max(1, cfg.pool // 5)
    seeds = [int(x) for x in rng.choice(np.asarray(TRAIN_SEEDS), size=n_seeds, replace=False)]
    log.info("building %d fleet training instances", 5 * n_seeds)
    pool = [to_fleet_sample(r, cfg.k) for r in family_pool(seeds)]
    val = [to_fleet_sample(r, cfg.k) for r in family_pool(list(VALIDATION_SEEDS))]
    val_expert = expert_costs(val)
    pool_expert = [best_of(s.log_expert, s, EXPERT_BETA, seed=1, ants=4) for s in pool]

    f = pool[0]
    shape = {"width": cfg.width, "layers": cfg.layers}
    if start is not None:  # the starting model's architecture, whatever cfg says
        shape = architecture(start)
        cfg = replace(cfg, width=shape["width"], layers=shape["layers"])
    model = NahacoNet(f.nodes.shape[1], f.edges.shape[1], f.dynamic.shape[1], **shape)
    if start is not None:
        model.load_state_dict(widened(start, f.nodes.shape[1]))
    if cfg.init:
        model.load_state_dict(torch.load(cfg.init))

    def step_loss(idx: int) -> tuple[torch.Tensor, float]:
        s = pool[idx]
        plans, logp = sample_plans(network_rows(model, s), s, cfg.ants, cfg.beta, gen)
        costs = torch.tensor([plan_cost(s, p) for p in plans])
        return carl_loss(costs, logp), float(costs.mean()) / pool_expert[idx]

    metrics = fit(model, cfg, run, len(pool), rng, step_loss,
                  lambda: construction_gap(model, val, val_expert, cfg.beta), "train[fleet carl]", FLEET_AXES)
    metrics |= {
        "val_instances": len(val),
        "val_protocol": f"the cheapest of {VAL_ANTS} fleet plans sampled as the fleet colony's ants build them "
                        f"(seed 1), full cost model with legs on their shortest paths, vs the same with Eq. 7 "
                        f"(beta {EXPERT_BETA:g}); fleet families at seeds {list(VALIDATION_SEEDS)}",
    }
    if cfg.export:
        # Not promoted until judged: a run cut short between the two leaves it unserved.
        folder = export(model, cfg, metrics, store, {"promoted": False})
        decision = judge_fleet(loaded_store(store, cfg), cfg.version, cfg.promote)  # with the version just exported
        record_promotion(store, cfg.name, cfg.version, decision)
        metrics["promotion"] = decision
        log.info("exported %s (%s)", folder, "promoted" if decision["promoted"] else "not promoted")
    (run / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
