"""CARL training of the NAHACO network on generated instances, and export to the store.

    python -m service train --minutes 20 --version 1          # train and export v1
    python -m service train --loss eq23 --minutes 5 --no-export --run-dir runs/eq23

Each step samples ``ants`` tours per instance from the network's heuristic with the
ACO rule (Eq. 2), costs them with Eq. 9 (congestion included) and follows the chosen
loss (Eq. 23, signed or literal). Every ``val-every`` steps a fixed validation set is
planned by the real colony (local search off) with the network's heuristic and with
the expert one, same seeds and budget; the best checkpoint by that gap is exported.

This module trains route models and is the command's front door: ``--purpose fleet``
trains with :mod:`service.model.fleet_train`. The loop, the export and the promotion
record that both use are :mod:`service.model.training`'s.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from service.aco import ColonyParams, MaxIterations, solve
from service.aco.colony import LocalSearch
from service.domain.cost import expert_heuristic
from service.domain.problem import Problem, build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.model import fleet_train
from service.model.carl import LOSSES, sample_tours, tour_costs
from service.model.network import NahacoNet
from service.model.training import (
    TrainConfig,
    export,
    fit,
    loaded_store,
    promotion,
    record_promotion,
    seeded_run,
    store_path,
)

log = logging.getLogger("service.train")

EXPERT_BETA = 2.0  # the colony's exponent for the expert heuristic (ColonyParams default)


@dataclass
class Sample:
    """One training instance, precomputed as tensors."""

    problem: Problem
    nodes: torch.Tensor
    edge_index: torch.Tensor
    edges: torch.Tensor
    dynamic: torch.Tensor
    cost: torch.Tensor
    base: torch.Tensor  # off-candidate heuristic (n, n)
    ls: LocalSearch | None = None


def random_problem(rng: np.random.Generator, min_size: int, max_size: int) -> Problem:
    """A warehouse (several levels, lifts, hot aisles, sometimes one-way) or a uniform TSP."""
    n = int(rng.integers(min_size, max_size + 1))
    seed = int(rng.integers(2**31))
    if rng.random() < 0.4:
        body = tsp_request(tsp_coords(n + 1, seed))
    else:
        levels = int(rng.integers(2, 5))
        aisles = int(rng.integers(6, 13))
        slots = max(12, math.ceil(1.5 * n / (levels * aisles)))
        body = warehouse_request(n, seed, levels=levels, aisles=aisles, slots=slots,
                                 one_way=bool(rng.random() < 0.3), hot_aisles=int(rng.integers(1, 4)))
    return build_problem(PlanRequest.model_validate(body))


def to_sample(problem: Problem, k: int, with_ls: bool = False) -> Sample:
    f = feats.build(problem, k)
    return Sample(
        ls=LocalSearch(problem.cost, 12) if with_ls else None,
        problem=problem,
        nodes=torch.from_numpy(f.nodes),
        edge_index=torch.from_numpy(f.edge_index),
        edges=torch.from_numpy(f.edges),
        dynamic=torch.from_numpy(f.dynamic),
        cost=torch.from_numpy(problem.cost).float(),
        base=torch.from_numpy(feats.off_candidate(problem.cost)).float(),
    )


def distil_loss(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """Mean squared difference of log-heuristics per candidate leg: the colony reads eta
    through its powers (Eq. 2), so the ratios between legs are what a student must keep."""
    floor = feats.OFF_CANDIDATE
    return ((student.clamp_min(floor).log() - teacher.clamp_min(floor).log()) ** 2).mean()


def _config_for(cfg: TrainConfig, model) -> TrainConfig:
    """``cfg`` with a stored model's own features (k) and exponent, to validate it with."""
    return TrainConfig(**{**asdict(cfg), "k": model.manifest.features.k, "beta": model.beta})


def _teacher_outputs(cfg: TrainConfig, store: Path, pool: list[Sample]) -> list[torch.Tensor]:
    """The teacher version's heuristic on every training instance."""
    teacher = loaded_store(store, cfg).get(cfg.teacher)
    if teacher.manifest.features.k != cfg.k:
        raise SystemExit(f"--k {cfg.k} differs from the teacher's {teacher.manifest.features.k}")
    with torch.inference_mode():
        return [teacher.module(s.nodes, s.edge_index, s.edges, s.dynamic).clone() for s in pool]


def heuristic(model: torch.nn.Module, s: Sample) -> torch.Tensor:
    """Dense (n, n) heuristic: the network's values on candidate legs (differentiable)."""
    out = model(s.nodes, s.edge_index, s.edges, s.dynamic).clamp_min(feats.OFF_CANDIDATE)
    eta = s.base.clone()
    eta[s.edge_index[0], s.edge_index[1]] = out
    return eta


def validation_set(seed: int, count: int = 6) -> list[Problem]:
    """Fixed held-out instances the best checkpoint is chosen on: half warehouses of 100
    cargo (every third one-way), half TSP100."""
    out = []
    for k in range(count // 2):
        body = warehouse_request(100, seed + k, levels=4, aisles=10, slots=20, one_way=(k % 3 == 2))
        out.append(build_problem(PlanRequest.model_validate(body)))
    for k in range(count - count // 2):
        out.append(build_problem(PlanRequest.model_validate(tsp_request(tsp_coords(101, seed + 10 + k)))))
    return out


def promotion_set(count: int, seed: int = 20_000) -> list[Problem]:
    """Held-out instances the promotion decision alone is measured on, half warehouses of
    100-200 cargo (every third one-way), half uniform TSP of 100-200 stops. No checkpoint
    is chosen on them: the validation set picks the checkpoint, and the best of a run's
    checkpoints on its 6 instances looks better than it is (a distilled student validated
    -6.66% against its teacher's -5.95% there, and was 1.5 gap points worse on 60 held-out
    instances: bench/RESULTS.md)."""
    out = []
    for k in range(count):
        size = (100, 150, 200)[(k // 2) % 3]
        if k % 2 == 0:
            body = warehouse_request(size, seed + k, levels=3, aisles=10, slots=max(12, size // 12),
                                     one_way=(k // 2) % 3 == 2)
        else:
            body = tsp_request(tsp_coords(size + 1, seed + k))
        out.append(build_problem(PlanRequest.model_validate(body)))
    return out


def colony_cost(problem: Problem, eta: np.ndarray, beta: float, iterations: int, seed: int) -> float:
    """The service's colony without local search, fixed iteration budget."""
    params = ColonyParams(local_search=False, n_ants=32, beta=beta)
    return solve(problem.cost, eta, params, MaxIterations(iterations), seed=seed).cost


def validate(model: NahacoNet, problems: list[Problem], expert: list[float], cfg: TrainConfig) -> float:
    """Mean relative cost of the network's heuristic vs the expert's: < 0 is better."""
    model.eval()
    ratios = []
    with torch.inference_mode():
        for p, ref in zip(problems, expert):
            s = to_sample(p, cfg.k)
            eta = heuristic(model, s).numpy().astype(np.float64)
            ratios.append(colony_cost(p, eta, cfg.beta, cfg.val_iterations, seed=1) / ref - 1.0)
    model.train()
    return float(np.mean(ratios))


def _greedy_cost(cost: np.ndarray) -> float:
    n = cost.shape[0]
    seen = np.zeros(n, bool)
    seen[0] = True
    cur, total = 0, 0.0
    for _ in range(n - 1):
        row = np.where(seen, np.inf, cost[cur])
        nxt = int(np.argmin(row))
        total += cost[cur, nxt]
        seen[nxt] = True
        cur = nxt
    return total + cost[cur, 0]


def _baseline(store: Path, cfg: TrainConfig, val: list[Problem], val_expert: list[float],
              exclude: int | None = None) -> tuple[int | None, float | None]:
    """The store's default (among the versions but ``exclude``) and its gap on a held-out
    set, with its own features and exponent."""
    model = loaded_store(store, cfg).default(exclude)
    if model is None:
        return None, None
    return model.ref.version, validate(model.module, val, val_expert, _config_for(cfg, model))


def measure_promotion(model: torch.nn.Module, cfg: TrainConfig, store: Path, exclude: int | None = None) -> dict:
    """Whether a network may serve by default: its gap against the expert and the current
    default's, both on :func:`promotion_set` (with ``cfg.k`` and ``cfg.beta`` for it)."""
    promo = promotion_set(cfg.promotion_instances)
    expert = [colony_cost(p, expert_heuristic(p.cost), EXPERT_BETA, cfg.val_iterations, seed=1) for p in promo]
    gap = validate(model, promo, expert, cfg)
    base_version, base_gap = _baseline(store, cfg, promo, expert, exclude)
    decision = promotion(gap, base_version, base_gap, cfg.promote)
    decision["protocol"] = (f"{len(promo)} held-out instances no checkpoint was chosen on (seeds 20000+); "
                            f"colony without local search, 32 ants, {cfg.val_iterations} iterations, seed 1")
    return decision


def judge(cfg: TrainConfig) -> dict:
    """Measure store version ``cfg.judge`` for promotion against the default of its purpose
    among the other versions, and record the decision in its manifest (``--promote``
    forces it)."""
    store = store_path(cfg)
    models = loaded_store(store, cfg)
    candidate = models.get(cfg.judge, "fleet")
    if candidate.purpose == "fleet":
        decision = fleet_train.judge_fleet(models, cfg.judge, cfg.promote)
    else:
        decision = measure_promotion(candidate.module, _config_for(cfg, candidate), store, exclude=cfg.judge)
    record_promotion(store, cfg.name, cfg.judge, decision)
    return decision


def train(cfg: TrainConfig) -> dict:
    """Train; returns the metrics of the best checkpoint (and exports it if asked)."""
    if cfg.purpose == "fleet":
        store = store_path(cfg)
        start = loaded_store(store, cfg).get(cfg.start_from).module.state_dict() if cfg.start_from else None
        return fleet_train.train_fleet(cfg, store, start)
    rng, gen, run = seeded_run(cfg)
    loss_fn = LOSSES[cfg.loss]

    log.info("building %d training instances", cfg.pool)
    with_ls = cfg.ls_weight > 0
    pool = [to_sample(random_problem(rng, cfg.min_size, cfg.max_size), cfg.k, with_ls) for _ in range(cfg.pool)]
    greedy = [_greedy_cost(s.problem.cost) for s in pool]
    val = validation_set(10_000 + cfg.seed, cfg.val_instances)
    val_expert = [colony_cost(p, expert_heuristic(p.cost), EXPERT_BETA, cfg.val_iterations, seed=1) for p in val]

    store = store_path(cfg)
    targets = _teacher_outputs(cfg, store, pool) if cfg.teacher else None

    f = feats.build(pool[0].problem, cfg.k)
    model = NahacoNet(f.nodes.shape[1], f.edges.shape[1], f.dynamic.shape[1], cfg.width, cfg.layers)
    if cfg.init:
        model.load_state_dict(torch.load(cfg.init))

    def step_loss(idx: int) -> tuple[torch.Tensor, float]:
        s = pool[idx]
        if targets is not None:
            return distil_loss(model(s.nodes, s.edge_index, s.edges, s.dynamic), targets[idx]), float("nan")
        tours, logp = sample_tours(heuristic(model, s), cfg.ants, cfg.beta, gen)
        costs = tour_costs(tours, s.cost)
        if s.ls is not None:  # what each start becomes after the colony's local search
            after = [s.ls.descend(t) for t in tours.numpy().astype(np.int32)]
            costs = (1 - cfg.ls_weight) * costs + cfg.ls_weight * torch.tensor(after, dtype=costs.dtype)
        return loss_fn(costs, logp), float(costs.mean()) / greedy[idx]

    metrics = fit(model, cfg, run, len(pool), rng, step_loss, lambda: validate(model, val, val_expert, cfg),
                  f"train[{'distil' if cfg.teacher else cfg.loss}]")
    metrics |= {
        "val_instances": len(val),
        "val_protocol": f"colony without local search, 32 ants, {cfg.val_iterations} iterations, seed 1",
    }
    (run / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if cfg.export:
        decision = measure_promotion(model, cfg, store)
        folder = export(model, cfg, metrics, store, decision)
        metrics["promotion"] = decision
        base = decision["baseline"]
        log.info("exported %s (%s)", folder, "promoted" if decision["promoted"] else
                 f"not promoted: {decision['val_gap_vs_expert']:+.2%} vs expert against version {base['version']}'s "
                 f"{base['val_gap_vs_expert']:+.2%}; --promote serves it anyway")
    return metrics


def main(argv: list[str] | None = None) -> int:
    defaults = TrainConfig()
    ap = argparse.ArgumentParser(prog="python -m service train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    for name, value in asdict(defaults).items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool) and not value:
            ap.add_argument(flag, dest=name, action="store_true")
        elif isinstance(value, bool):
            ap.add_argument("--no-" + name.replace("_", "-"), dest=name, action="store_false")
        else:
            ap.add_argument(flag, type=type(value), default=value)
    if argv and argv[0] == "--":
        argv = argv[1:]
    args = ap.parse_args(argv)
    if args.loss not in LOSSES:
        ap.error(f"--loss must be one of {sorted(LOSSES)}")
    if args.purpose not in feats.KINDS:
        ap.error(f"--purpose must be one of {sorted(feats.KINDS)}")
    if args.purpose == "fleet" and args.teacher:
        ap.error("--teacher distils route models")
    cfg = TrainConfig(**vars(args))
    print(json.dumps(judge(cfg) if cfg.judge else train(cfg), indent=2))
    return 0
