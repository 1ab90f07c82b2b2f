"""CARL training of the NAHACO network on generated instances, and export to the store.

    python -m service train --minutes 20 --version 1          # train and export v1
    python -m service train --loss eq23 --minutes 5 --no-export --run-dir runs/eq23

Each step samples ``ants`` tours per instance from the network's heuristic with the
ACO rule (Eq. 2), costs them with Eq. 9 (congestion included) and follows the chosen
loss (Eq. 23, signed or literal). Every ``val-every`` steps a fixed validation set is
planned by the real colony (local search off) with the network's heuristic and with
the expert one, same seeds and budget; the best checkpoint by that gap is exported.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from service.aco import ColonyParams, MaxIterations, solve
from service.aco.colony import LocalSearch
from service.config import get_settings
from service.domain.cost import expert_heuristic
from service.domain.problem import Problem, build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.model import torchscript
from service.model.carl import LOSSES, sample_tours, tour_costs
from service.model.network import NahacoNet
from service.store import ModelStore, sha256_of

log = logging.getLogger("service.train")

EXPERT_BETA = 2.0  # the colony's exponent for the expert heuristic (ColonyParams default)


@dataclass
class TrainConfig:
    minutes: float = 20.0
    steps: int = 100_000
    loss: str = "carl"
    ants: int = 20
    batch: int = 4
    lr: float = 1e-3
    width: int = 32
    layers: int = 12
    k: int = 16
    beta: float = 1.0  # exponent of the network's heuristic, in training and in the colony
    min_size: int = 50
    max_size: int = 200
    pool: int = 192
    val_every: int = 50
    val_iterations: int = 40
    val_instances: int = 6
    ls_weight: float = 0.0  # share of the cost after local search in each ant's cost
    init: str = ""  # state dict to start from (fine-tuning)
    seed: int = 0
    run_dir: str = "runs/nahaco"
    store: str = ""
    name: str = "nahaco"
    version: int = 1
    export: bool = True
    promote: bool = False  # serve by default even if it validates worse than the default
    teacher: int = 0  # a store version to distil (its log-heuristic per leg) instead of the loss
    promotion_instances: int = 24  # held-out instances the promotion decision is measured on
    judge: int = 0  # train nothing: measure this store version for promotion and record it
    purpose: str = "route"  # route, or fleet (service.model.fleet_train)
    start_from: int = 0  # a store version whose weights to start from (a route model's, for a fleet one)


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


def _store_path(cfg: TrainConfig) -> Path:
    return Path(cfg.store) if cfg.store else get_settings().model_store


def _loaded_store(store: Path, cfg: TrainConfig) -> ModelStore:
    """The store's models of ``cfg.name``, loaded (the teacher, the default to beat, a version to judge)."""
    models = ModelStore(store, cfg.name)
    models.reload()
    return models


def _config_for(cfg: TrainConfig, model) -> TrainConfig:
    """``cfg`` with a stored model's own features (k) and exponent, to validate it with."""
    return TrainConfig(**{**asdict(cfg), "k": model.manifest.features.k, "beta": model.beta})


def _teacher_outputs(cfg: TrainConfig, store: Path, pool: list[Sample]) -> list[torch.Tensor]:
    """The teacher version's heuristic on every training instance."""
    teacher = _loaded_store(store, cfg).get(cfg.teacher)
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


ROUTE_AXES = ("sampled tour cost / greedy", "validation: colony cost vs expert (%)")


def _plot(run: Path, train_rows: list[dict], val_rows: list[dict], axes: tuple[str, str] = ROUTE_AXES) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def smooth(v: list[float], w: int = 50) -> np.ndarray:
        c = np.cumsum(np.insert(np.asarray(v, float), 0, 0.0))
        return np.array([(c[i + 1] - c[max(0, i + 1 - w)]) / min(i + 1, w) for i in range(len(v))])

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    steps = [r["step"] for r in train_rows]
    loss = [r["loss"] for r in train_rows]
    ratio = [r["sample_cost_ratio"] for r in train_rows]
    a.plot(steps, loss, lw=0.3, alpha=0.3, color="tab:blue")
    a.plot(steps, smooth(loss), lw=1.2, color="tab:blue")
    a.set_xlabel("step")
    a.set_ylabel("loss (50-step mean)", color="tab:blue")
    a2 = a.twinx()
    a2.plot(steps, ratio, lw=0.3, alpha=0.3, color="tab:orange")
    a2.plot(steps, smooth(ratio), lw=1.2, color="tab:orange")
    a2.set_ylabel(axes[0], color="tab:orange")
    b.plot([r["step"] for r in val_rows], [100 * r["val_gap_vs_expert"] for r in val_rows], marker="o")
    b.axhline(0, color="grey", lw=0.5)
    b.set_xlabel("step")
    b.set_ylabel(axes[1])
    fig.suptitle(f"NAHACO training ({run.name})", fontsize=10)
    fig.tight_layout()
    fig.savefig(run / "curves.png", dpi=110)
    plt.close(fig)


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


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


def promotion(candidate_gap: float, baseline_version: int | None, baseline_gap: float | None,
              forced: bool = False) -> dict:
    """A new version serves by default only if it validates at least as well as the
    current default on the same held-out set (gaps vs expert, lower is better), or when
    forced; with no default to beat, it does."""
    promoted = forced or baseline_gap is None or candidate_gap <= baseline_gap
    return {"promoted": promoted, "forced": forced, "val_gap_vs_expert": candidate_gap,
            "baseline": {"version": baseline_version, "val_gap_vs_expert": baseline_gap}}


def _baseline(store: Path, cfg: TrainConfig, val: list[Problem], val_expert: list[float],
              exclude: int | None = None) -> tuple[int | None, float | None]:
    """The store's default (among the versions but ``exclude``) and its gap on a held-out
    set, with its own features and exponent."""
    model = _loaded_store(store, cfg).default(exclude)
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
    store = _store_path(cfg)
    models = _loaded_store(store, cfg)
    candidate = models.get(cfg.judge, "fleet")
    if candidate.purpose == "fleet":
        from service.model.fleet_train import judge_fleet

        decision = judge_fleet(models, cfg.judge, cfg.promote)
    else:
        decision = measure_promotion(candidate.module, _config_for(cfg, candidate), store, exclude=cfg.judge)
    record_promotion(store, cfg.name, cfg.judge, decision)
    return decision


def record_promotion(store: Path, name: str, version: int, decision: dict) -> None:
    path = store / name / str(version) / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["promotion"] = decision
    path.write_text(json.dumps(manifest, indent=2) + "\n")


def export(model: NahacoNet, cfg: TrainConfig, metrics: dict, store: Path, promoted: dict | None = None) -> Path:
    """Script the model into ``store/<name>/<version>/`` with its manifest."""
    folder = store / cfg.name / str(cfg.version)
    folder.mkdir(parents=True, exist_ok=True)
    model.eval()
    scripted = torchscript.script(model)
    path = folder / "model.pt"
    scripted.save(str(path))
    manifest = {
        "name": cfg.name,
        "version": cfg.version,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "sha256": sha256_of(path),
        "features": feats.spec(cfg.k, cfg.purpose),
        "network": {"width": cfg.width, "layers": cfg.layers, "parameters": sum(p.numel() for p in model.parameters())},
        "training": {**asdict(cfg), "colony_beta": cfg.beta},
        "metrics": metrics,
    }
    if promoted is not None:
        manifest["promotion"] = promoted
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return folder


def seeded_run(cfg: TrainConfig) -> tuple[np.random.Generator, torch.Generator, Path]:
    """A training run's random streams (numpy's for the data, torch's for sampling; torch's
    global seed for the weights) from ``cfg.seed``, and its folder."""
    torch.manual_seed(cfg.seed)
    run = Path(cfg.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    return np.random.default_rng(cfg.seed), torch.Generator().manual_seed(cfg.seed), run


def fit(model: NahacoNet, cfg: TrainConfig, run: Path, pool_size: int, rng: np.random.Generator,
        step_loss: Callable[[int], tuple[torch.Tensor, float]], validate_now: Callable[[], float], desc: str,
        axes: tuple[str, str] = ROUTE_AXES) -> dict:
    """The loop both trainers run until ``cfg.minutes`` or ``cfg.steps``: each step
    follows the mean of ``step_loss`` (a loss and a sampled cost ratio, NaN for none) over
    ``cfg.batch`` instances of the pool, every ``cfg.val_every`` steps ``validate_now``
    (lower is better) picks the best checkpoint; curves and checkpoints go to ``run``.
    Leaves ``model`` at its best checkpoint and returns where that was."""
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-5)
    train_rows: list[dict] = []
    val_rows: list[dict] = []
    best = {"val_gap_vs_expert": validate_now(), "step": 0}
    val_rows.append({"step": 0, "val_gap_vs_expert": best["val_gap_vs_expert"]})
    torch.save(model.state_dict(), run / "best.pt")
    deadline = time.monotonic() + 60.0 * cfg.minutes
    bar = tqdm(range(1, cfg.steps + 1), desc=desc, unit="step")
    for step in bar:
        if time.monotonic() > deadline:
            break
        opt.zero_grad()
        losses, ratios = [], []
        for idx in rng.choice(pool_size, size=min(cfg.batch, pool_size), replace=False):
            loss, ratio = step_loss(int(idx))
            (loss / cfg.batch).backward()
            losses.append(float(loss.detach()))
            ratios.append(ratio)
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        train_rows.append({"step": step, "loss": float(np.mean(losses)), "sample_cost_ratio": float(np.mean(ratios))})
        bar.set_postfix(loss=f"{train_rows[-1]['loss']:+.4f}", cost=f"{train_rows[-1]['sample_cost_ratio']:.3f}",
                        val=f"{100 * best['val_gap_vs_expert']:+.2f}%")
        if step % cfg.val_every == 0:
            gap = validate_now()
            val_rows.append({"step": step, "val_gap_vs_expert": gap})
            torch.save(model.state_dict(), run / f"ckpt-{step}.pt")
            if gap < best["val_gap_vs_expert"]:
                best = {"val_gap_vs_expert": gap, "step": step}
                torch.save(model.state_dict(), run / "best.pt")
            _write_csv(run / "train.csv", train_rows)
            _write_csv(run / "val.csv", val_rows)
    bar.close()
    _write_csv(run / "train.csv", train_rows)
    _write_csv(run / "val.csv", val_rows)
    _plot(run, train_rows, val_rows, axes)
    model.load_state_dict(torch.load(run / "best.pt"))
    return {"val_gap_vs_expert": best["val_gap_vs_expert"], "best_step": best["step"], "steps_done": len(train_rows)}


def train(cfg: TrainConfig) -> dict:
    """Train; returns the metrics of the best checkpoint (and exports it if asked)."""
    if cfg.purpose == "fleet":
        from service.model import fleet_train

        store = _store_path(cfg)
        start = _loaded_store(store, cfg).get(cfg.start_from).module.state_dict() if cfg.start_from else None
        return fleet_train.train_fleet(cfg, store, start)
    rng, gen, run = seeded_run(cfg)
    loss_fn = LOSSES[cfg.loss]

    log.info("building %d training instances", cfg.pool)
    with_ls = cfg.ls_weight > 0
    pool = [to_sample(random_problem(rng, cfg.min_size, cfg.max_size), cfg.k, with_ls) for _ in range(cfg.pool)]
    greedy = [_greedy_cost(s.problem.cost) for s in pool]
    val = validation_set(10_000 + cfg.seed, cfg.val_instances)
    val_expert = [colony_cost(p, expert_heuristic(p.cost), EXPERT_BETA, cfg.val_iterations, seed=1) for p in val]

    store = _store_path(cfg)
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
