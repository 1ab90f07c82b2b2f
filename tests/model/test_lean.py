"""The lean runtime computes what the TorchScript module computes, and the store serves
TorchScript where it would not."""

from __future__ import annotations

import logging

import numba as nb
import numpy as np
import pytest
import torch

from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.model import features as feats
from service.model import lean, torchscript
from service.model.network import NahacoNet
from service.store import ModelStore, serving_forward
from tests.factories import add_version


def _scripted_out(module, f: feats.Features) -> np.ndarray:
    with torch.inference_mode():
        return module(torch.from_numpy(f.nodes), torch.from_numpy(f.edge_index), torch.from_numpy(f.edges),
                      torch.from_numpy(f.dynamic)).numpy()


def _state(module) -> dict[str, np.ndarray]:
    return {key: t.numpy() for key, t in module.state_dict().items()}


@pytest.mark.parametrize("width,layers,hidden,mlp_layers", [(8, 2, 8, 3), (16, 3, 24, 2), (12, 1, 8, 4)])
def test_equals_the_module_for_any_shape(width, layers, hidden, mlp_layers):
    """Random weights with trained-looking batch norm statistics, several shapes."""
    torch.manual_seed(width + layers)
    net = NahacoNet(len(feats.NODE_FEATURES), len(feats.EDGE_FEATURES), len(feats.DYNAMIC_FEATURES),
                    width=width, layers=layers, att=4, hidden=hidden, mlp_layers=mlp_layers)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.2, 3)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.5, 0.5)
    net.eval()
    body = warehouse_request(60, seed=3, levels=2, aisles=6, slots=10, one_way=True)
    f = feats.build(build_problem(PlanRequest.model_validate(body)), 8)
    np.testing.assert_allclose(lean.LeanNet(_state(net))(f.nodes, f.edge_index, f.edges, f.dynamic),
                               _scripted_out(torchscript.script(net), f), atol=2e-6, rtol=0)


@pytest.fixture(scope="module")
def shipped():
    from service.config import get_settings

    store = ModelStore(get_settings().model_store)
    store.reload()
    return store.default()


def test_the_shipped_model_is_served_lean_and_unchanged(shipped):
    assert shipped.runtime == "lean"
    k = shipped.manifest.features.k
    for body in (warehouse_request(150, seed=11, levels=3, aisles=10, slots=20), tsp_request(tsp_coords(120, 5))):
        f = feats.build(build_problem(PlanRequest.model_validate(body)), k)
        got = shipped.forward(f.nodes, f.edge_index, f.edges, f.dynamic)
        assert got.dtype == np.float32 and got.shape == (f.edge_index.shape[1],)
        np.testing.assert_allclose(got, _scripted_out(shipped.module, f), atol=1e-5, rtol=0)


def test_the_rational_tanh_is_within_a_float_of_tanh():
    x = np.linspace(-40, 40, 400_001).astype(np.float32)
    approx = nb.njit(lambda a: np.array([lean._tanh(v) for v in a]))(x)
    assert np.abs(approx - np.tanh(x.astype(np.float64))).max() < 1e-6


class _Other(torch.nn.Module):
    """A heuristic network of another architecture, same inputs."""

    def __init__(self):
        super().__init__()
        self.score = torch.nn.Linear(len(feats.EDGE_FEATURES), 1)

    def forward(self, nodes: torch.Tensor, edge_index: torch.Tensor, edges: torch.Tensor,
                dynamic: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.score(edges)).squeeze(-1)


def _other_eps() -> NahacoNet:
    """NahacoNet's weights with batch norms of another eps: the lean runtime reads the
    weights fine and would compute something else."""
    net = NahacoNet(len(feats.NODE_FEATURES), len(feats.EDGE_FEATURES), len(feats.DYNAMIC_FEATURES), width=8,
                    layers=2, att=4, hidden=8)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.eps = 0.5
    return net


@pytest.mark.parametrize("module", [_Other(), _other_eps()])
def test_a_network_it_does_not_compute_is_served_as_torchscript(module, caplog):
    scripted = torchscript.script(module.eval())
    with caplog.at_level(logging.WARNING, logger="service.store"):
        forward, runtime = serving_forward(scripted, 8, "test/1")
    assert runtime == "torchscript"
    assert "serving TorchScript" in caplog.text
    inputs = lean.probe(8)
    with torch.inference_mode():
        want = scripted(*(torch.from_numpy(a) for a in inputs)).numpy()
    np.testing.assert_array_equal(forward(*inputs), want)


def test_the_listing_names_each_versions_runtime(tmp_path):
    add_version(tmp_path, 1)
    store = ModelStore(tmp_path)
    store.reload()
    assert store.listing()[0]["versions"][0]["runtime"] == "lean"
