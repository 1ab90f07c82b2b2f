"""The trainer end to end: a few steps write curves, checkpoints and a loadable model."""

from __future__ import annotations

import json

from service.model.train import TrainConfig, train
from service.store import ModelStore


def test_a_tiny_training_run_exports_a_servable_model(tmp_path):
    """Three steps (with the after-local-search cost mixed in) leave every artefact."""
    cfg = TrainConfig(minutes=5, steps=3, pool=3, batch=2, ants=4, width=8, layers=2, k=8,
                      min_size=15, max_size=25, val_every=2, val_iterations=2, ls_weight=0.5,
                      run_dir=str(tmp_path / "run"), store=str(tmp_path / "store"), version=3)
    metrics = train(cfg)
    run = tmp_path / "run"
    for name in ("curves.png", "train.csv", "val.csv", "best.pt", "ckpt-2.pt", "metrics.json"):
        assert (run / name).is_file(), name
    assert json.loads((run / "metrics.json").read_text())["steps_done"] == 3 == metrics["steps_done"]
    store = ModelStore(tmp_path / "store")
    assert store.reload()["loaded"] == ["nahaco/3"]
    assert store.default().manifest.training["ls_weight"] == 0.5
