"""What the two trainers (route models in :mod:`service.model.train`, fleet models in
:mod:`service.model.fleet_train`) share: a run's settings and random streams, the loop
that follows a loss and keeps the best checkpoint by validation, export to the model
store, and the promotion decision its manifest records."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from service.config import get_settings
from service.model import features as feats
from service.model import torchscript
from service.model.network import NahacoNet
from service.store import ModelStore, sha256_of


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


def store_path(cfg: TrainConfig) -> Path:
    return Path(cfg.store) if cfg.store else get_settings().model_store


def loaded_store(store: Path, cfg: TrainConfig) -> ModelStore:
    """The store's models of ``cfg.name``, loaded (the teacher, the default to beat, a version to judge)."""
    models = ModelStore(store, cfg.name)
    models.reload()
    return models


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


def promotion(candidate_gap: float, baseline_version: int | None, baseline_gap: float | None,
              forced: bool = False) -> dict:
    """A new version serves by default only if it validates at least as well as the
    current default on the same held-out set (gaps vs expert, lower is better), or when
    forced; with no default to beat, it does."""
    promoted = forced or baseline_gap is None or candidate_gap <= baseline_gap
    return {"promoted": promoted, "forced": forced, "val_gap_vs_expert": candidate_gap,
            "baseline": {"version": baseline_version, "val_gap_vs_expert": baseline_gap}}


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
