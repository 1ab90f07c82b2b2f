"""The trainer end to end: a few steps write curves, checkpoints and a loadable model."""

from __future__ import annotations

import json

from service.model.train import TrainConfig, train
from service.store import ModelStore


def test_a_tiny_training_run_exports_a_servable_model(tmp_path):
    """Three steps (with the after-local-search cost mixed in) leave every artefact."""
    cfg = TrainConfig(minutes=5, steps=3, pool=3, batch=2, ants=4, width=8, layers=2, k=8,
                      min_size=15, max_size=25, val_every=2, val_iterations=2, ls_weight=0.5, promotion_instances=2,
                      run_dir=str(tmp_path / "run"), store=str(tmp_path / "store"), version=3)
    metrics = train(cfg)
    run = tmp_path / "run"
    for name in ("curves.png", "train.csv", "val.csv", "best.pt", "ckpt-2.pt", "metrics.json"):
        assert (run / name).is_file(), name
    assert json.loads((run / "metrics.json").read_text())["steps_done"] == 3 == metrics["steps_done"]
    store = ModelStore(tmp_path / "store")
    assert store.reload()["loaded"] == ["nahaco/3"]
    assert store.default().manifest.training["ls_weight"] == 0.5


def test_promotion_needs_a_validation_at_least_as_good_as_the_default():
    from service.model.training import promotion

    assert promotion(-0.02, None, None)["promoted"]  # nothing to beat
    assert promotion(-0.02, 3, -0.01)["promoted"] and promotion(-0.01, 3, -0.01)["promoted"]
    worse = promotion(0.045, 3, -0.01)
    assert not worse["promoted"] and worse["baseline"] == {"version": 3, "val_gap_vs_expert": -0.01}
    assert promotion(0.045, 3, -0.01, forced=True)["promoted"]


def test_a_new_version_is_measured_against_the_default_on_the_same_held_out_set(tmp_path):
    """A second export records the default's gap on its own validation set beside its
    own, and serves by default only if it is no worse (or with --promote)."""
    common = dict(minutes=5, steps=2, pool=3, batch=2, ants=4, width=8, layers=2, k=8, min_size=15, max_size=25,
                  val_every=2, val_iterations=2, promotion_instances=2, store=str(tmp_path / "store"))
    first = train(TrainConfig(**common, run_dir=str(tmp_path / "a"), version=1))
    assert first["promotion"]["promoted"] and first["promotion"]["baseline"]["version"] is None
    second = train(TrainConfig(**common, run_dir=str(tmp_path / "b"), version=2, seed=5))
    p = second["promotion"]
    assert p["baseline"]["version"] == 1 and p["baseline"]["val_gap_vs_expert"] is not None
    assert p["promoted"] == (p["val_gap_vs_expert"] <= p["baseline"]["val_gap_vs_expert"])
    store = ModelStore(tmp_path / "store")
    store.reload()
    assert store.default().ref.version == (2 if p["promoted"] else 1)
    forced = train(TrainConfig(**common, run_dir=str(tmp_path / "c"), version=3, seed=9, promote=True))
    assert forced["promotion"]["promoted"] and forced["promotion"]["forced"]
    store.reload()
    assert store.default().ref.version == 3


def test_distilling_a_version_trains_a_student_that_follows_its_teacher(tmp_path):
    """--teacher: the student's log-heuristic approaches the teacher's; it is exported and
    measured for promotion like any version."""
    import csv

    common = dict(minutes=5, pool=3, batch=2, ants=4, k=8, min_size=15, max_size=25, val_iterations=2,
                  promotion_instances=2, store=str(tmp_path / "store"))
    train(TrainConfig(**common, steps=2, val_every=2, width=8, layers=2, run_dir=str(tmp_path / "t"), version=1))
    metrics = train(TrainConfig(**common, steps=60, val_every=30, width=8, layers=1, lr=3e-3, teacher=1,
                                run_dir=str(tmp_path / "s"), version=2))
    with (tmp_path / "s" / "train.csv").open() as f:
        losses = [float(r["loss"]) for r in csv.DictReader(f)]
    assert sum(losses[-10:]) < 0.5 * sum(losses[:10])
    assert metrics["promotion"]["baseline"]["version"] == 1
    store = ModelStore(tmp_path / "store")
    store.reload()
    assert store.manifest("nahaco", 2).training["teacher"] == 1


def test_judging_a_version_records_its_promotion_against_the_others_default(tmp_path):
    """--judge V: V measured on the promotion set against the default among the other
    versions, the decision written into V's manifest."""
    from service.model.train import judge, promotion_set

    common = dict(minutes=5, steps=2, pool=3, batch=2, ants=4, width=8, layers=2, k=8, min_size=15, max_size=25,
                  val_every=2, val_iterations=2, promotion_instances=2, store=str(tmp_path / "store"))
    train(TrainConfig(**common, run_dir=str(tmp_path / "a"), version=1))
    train(TrainConfig(**common, run_dir=str(tmp_path / "b"), version=2, seed=5, promote=True))
    decision = judge(TrainConfig(**common, judge=2))
    assert decision["baseline"]["version"] == 1 and "2 held-out instances" in decision["protocol"]
    store = ModelStore(tmp_path / "store")
    store.reload()
    assert store.manifest("nahaco", 2).promotion.promoted == decision["promoted"]
    assert store.default().ref.version == (2 if decision["promoted"] else 1)
    val = {p.cost.tobytes() for p in promotion_set(4)}
    from service.model.train import validation_set
    assert not val & {p.cost.tobytes() for p in validation_set(10_000, 24)}, "the promotion set is held out"
