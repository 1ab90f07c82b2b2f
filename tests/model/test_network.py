"""The network scripts and round-trips; features are order-invariant; training learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import warehouse_request
from service.model import features as feats
from service.model import torchscript
from service.model.carl import carl_loss, eq23_loss, sample_tours, tour_costs
from service.model.train import heuristic, to_sample
from tests.factories import tiny_net


@pytest.fixture(scope="module")
def problem():
    body = warehouse_request(30, seed=4, levels=2, aisles=5, slots=10, one_way=True)
    return build_problem(PlanRequest.model_validate(body))


def _inputs(f: feats.Features):
    return (torch.from_numpy(f.nodes), torch.from_numpy(f.edge_index),
            torch.from_numpy(f.edges), torch.from_numpy(f.dynamic))


def test_output_is_one_value_in_0_1_per_candidate_leg(problem):
    f = feats.build(problem, 8)
    assert f.edge_index.shape == (2, problem.n * 8)
    out = tiny_net().eval()(*_inputs(f))
    assert out.shape == (problem.n * 8,)
    assert bool(((out > 0) & (out < 1)).all())


def test_scripts_saves_and_loads(problem, tmp_path):
    """The TorchScript file gives the same output as the eager module."""
    net = tiny_net().eval()
    path = tmp_path / "m.pt"
    torchscript.script(net).save(str(path))
    loaded = torchscript.load(path)
    f = feats.build(problem, 8)
    with torch.inference_mode():
        torch.testing.assert_close(loaded(*_inputs(f)), net(*_inputs(f)))


def test_features_are_invariant_to_cargo_order(problem):
    """Permuting the cargo permutes nodes and legs; per-leg outputs stay the same."""
    body = warehouse_request(30, seed=4, levels=2, aisles=5, slots=10, one_way=True)
    perm = np.random.default_rng(0).permutation(30)
    shuffled = {**body, "cargo": [body["cargo"][i] for i in perm]}
    p2 = build_problem(PlanRequest.model_validate(shuffled))
    net = tiny_net().eval()

    def legs(p):
        f = feats.build(p, 8)
        with torch.inference_mode():
            out = net(*_inputs(f)).numpy()
        ids = p.stop_ids
        return {(ids[i], ids[j]): (v, tuple(f.edges[e]), tuple(f.nodes[i]))
                for e, (i, j, v) in enumerate(zip(*f.edge_index, out))}

    a, b = legs(problem), legs(p2)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key][1] == b[key][1] and a[key][2] == b[key][2]
        assert a[key][0] == pytest.approx(b[key][0], abs=1e-5)


def test_off_candidate_legs_are_near_zero(problem):
    f = feats.build(problem, 8)
    eta = feats.to_matrix(problem.cost, f.edge_index, np.full(f.edge_index.shape[1], 0.5))
    mask = np.zeros_like(eta, dtype=bool)
    mask[f.edge_index[0], f.edge_index[1]] = True
    assert (eta[mask] == 0.5).all() and eta[~mask].max() <= 1.01 * feats.OFF_CANDIDATE


def test_off_candidate_legs_rank_by_the_expert_heuristic():
    """OFF_CANDIDATE x (1 / c) / max finite (1 / c), capped at 1; zero-cost legs top."""
    rng = np.random.default_rng(3)
    cost = np.where(rng.random((40, 40)) < 0.1, 0.0, rng.random((40, 40)) * 7)
    with np.errstate(divide="ignore"):
        h = 1.0 / cost
    want = feats.OFF_CANDIDATE * np.where(np.isfinite(h), np.minimum(h / h[np.isfinite(h)].max(), 1.0), 1.0) + 1e-12
    np.testing.assert_array_equal(feats.off_candidate(cost), want)


def test_sampled_tours_are_permutations_with_finite_log_probs(problem):
    s = to_sample(problem, 8)
    eta = heuristic(tiny_net(), s)
    tours, logp = sample_tours(eta, 6, 1.0, torch.Generator().manual_seed(0))
    assert all(sorted(t.tolist()) == list(range(problem.n)) for t in tours)
    assert bool(torch.isfinite(logp).all()) and bool((tours[:, 0] == 0).all())


def test_a_short_carl_run_lowers_the_sampled_cost(problem):
    """Sixty steps of signed CARL on one instance make its sampled tours cheaper."""
    torch.manual_seed(0)
    net = tiny_net(seed=2)
    s = to_sample(problem, 8)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)

    def mean_cost() -> float:
        with torch.no_grad():
            tours, _ = sample_tours(heuristic(net.eval(), s), 64, 1.0, torch.Generator().manual_seed(5))
            net.train()
            return float(tour_costs(tours, s.cost).mean())

    before = mean_cost()
    for _ in range(60):
        opt.zero_grad()
        tours, logp = sample_tours(heuristic(net, s), 16, 1.0, gen)
        carl_loss(tour_costs(tours, s.cost), logp).backward()
        opt.step()
    assert mean_cost() < 0.95 * before


def test_eq23_gradient_vanishes_on_long_tours():
    """The literal Eq. 23 multiplies by ln(1 + p) of a whole tour, ~0 past a few stops."""
    logp = torch.tensor([-80.0, -90.0, -100.0], requires_grad=True)
    costs = torch.tensor([10.0, 12.0, 14.0])
    eq23_loss(costs, logp).backward()
    assert float(logp.grad.abs().max()) < 1e-30
    logp.grad = None
    carl_loss(costs, logp).backward()
    assert float(logp.grad.abs().max()) > 1e-3


def test_leg_features_are_the_definitions(problem):
    """The compiled pass gives, to the bit, the features as their definitions read."""
    k = 8
    f = feats.build(problem, k)
    src, dst = f.edge_index
    cost, con, dist = problem.cost[src, dst], problem.congestion[src, dst], problem.distance[src, dst]
    scale = cost.mean()
    row_min = cost.reshape(-1, k).min(axis=1).repeat(k)
    share = (con / cost).reshape(-1, k)
    want_edges = np.column_stack([dist / dist.mean(), con / scale, (cost - con) / scale, cost / scale,
                                  row_min / cost]).astype(np.float32)
    want_dynamic = np.column_stack([share.mean(axis=1), share.max(axis=1),
                                    (con / scale).reshape(-1, k).mean(axis=1)]).astype(np.float32)
    assert (cost > 0).all()
    np.testing.assert_allclose(f.edges, want_edges, rtol=1e-6)
    np.testing.assert_allclose(f.dynamic, want_dynamic, rtol=1e-6, atol=1e-7)
