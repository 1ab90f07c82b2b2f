"""Small models exported into temporary stores, for the store, API and model tests."""

from __future__ import annotations

from pathlib import Path

import torch

from service.model import features as feats
from service.model.network import NahacoNet
from service.model.training import TrainConfig, export


def tiny_net(seed: int = 0, purpose: str = "route") -> NahacoNet:
    torch.manual_seed(seed)
    nodes = feats.FLEET_NODE_FEATURES if purpose == "fleet" else feats.NODE_FEATURES
    return NahacoNet(len(nodes), len(feats.EDGE_FEATURES), len(feats.DYNAMIC_FEATURES),
                     width=8, layers=2, att=4, hidden=8)


def add_version(store: Path, version: int, name: str = "nahaco", seed: int = 0, purpose: str = "route",
                promoted: dict | None = None) -> Path:
    """Export a tiny model (of ``purpose`` route or fleet) as ``store/name/version``."""
    cfg = TrainConfig(width=8, layers=2, k=8, version=version, name=name, purpose=purpose)
    return export(tiny_net(seed, purpose), cfg, {"val_gap_vs_expert": -0.01 * version}, store, promoted)


