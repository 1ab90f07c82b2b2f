"""Fleet models: their features, the plans their training samples and prices, and how
fleet requests plan with them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from service.config import Settings
from service.domain.errors import InvalidRequest
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.model import features as feats
from service.model import fleet_train as ft
from service.model.network import NahacoNet
from service.model.train import TrainConfig, judge, train
from service.planning.fleet import capacities, legs_cost, route_legs
from service.planning.planner import Planner
from service.planning.report import PlannedRoute
from service.store import ModelStore
from tests.conftest import tiny_request
from tests.factories import add_version, tiny_net


def small(instance: int = 0, cargo: int = 30, agvs: int = 3, **solver) -> PlanRequest:
    return PlanRequest.model_validate(fleet_request(cargo, agvs, instance, solver=solver or None))


@pytest.fixture(scope="module")
def sample() -> ft.FleetSample:
    return ft.to_fleet_sample(small(), 8)


def test_fleet_features_are_the_route_features_and_what_a_fleet_plan_needs():
    request = small()
    problem = build_problem(request)
    cap = capacities(request)
    fleet, route = feats.build_fleet(problem, cap, 8), feats.build(problem.stops(), 8)
    assert fleet.nodes.shape == (problem.n, len(feats.FLEET_NODE_FEATURES))
    assert np.array_equal(fleet.nodes[:, :len(feats.NODE_FEATURES)], route.nodes)
    assert np.array_equal(fleet.edge_index, route.edge_index) and np.array_equal(fleet.edges, route.edges)
    extra = dict(zip(feats.FLEET_NODE_FEATURES[len(feats.NODE_FEATURES):], fleet.nodes[:, len(feats.NODE_FEATURES):].T))
    weights = np.array([0.0, *(c.weight for c in request.cargo)])
    assert np.allclose(extra["weight_share"], weights / cap[:, 0].mean(), rtol=1e-6)
    assert np.allclose(extra["size_share"], 0.0)  # these AGVs have no size limit
    assert extra["item_share"][0] == 0.0 and np.allclose(extra["item_share"][1:], 1.0 / cap[:, 2].mean())
    assert np.allclose(extra["fleet_load"], max(weights.sum() / cap[:, 0].sum(), (problem.n - 1) / cap[:, 2].sum()))
    assert (extra["lift_distance"] >= 0).all() and extra["lift_distance"].max() > 0
    assert (extra["local_traffic"] > 0).any() and np.isclose(extra["start_cost"][1:].mean(), 1.0, atol=0.05)


def test_fleet_features_follow_the_stops_not_their_order():
    """Reordering the cargo reorders the rows of every fleet feature, nothing else."""
    body = fleet_request(30, 3, 5)
    order = np.random.default_rng(0).permutation(len(body["cargo"]))
    shuffled = {**body, "cargo": [body["cargo"][i] for i in order]}
    rows = [build_problem(PlanRequest.model_validate(b)) for b in (body, shuffled)]
    cap = capacities(PlanRequest.model_validate(body))
    a, b = (feats.fleet_nodes(p, cap) for p in rows)
    assert np.allclose(b, a[np.r_[0, order + 1]])


def test_sampled_plans_serve_every_stop_once_within_each_agvs_capacity(sample):
    plans, logp = ft.sample_plans(sample.log_expert, sample, 6, 2.0, torch.Generator().manual_seed(0))
    demand = sample.demand.numpy()
    for plan in plans:
        stops = [j for _, route in plan for j in route]
        assert sorted(stops) == list(range(1, sample.problem.n))
        assert len({k for k, _ in plan}) == len(plan)
        for k, route in plan:
            assert (demand[route].sum(axis=0) <= sample.capacity[k] + 1e-6).all()
    assert torch.isfinite(logp).all()


def test_a_plans_log_probability_reaches_the_network(sample):
    torch.manual_seed(0)
    model = NahacoNet(len(feats.FLEET_NODE_FEATURES), len(feats.EDGE_FEATURES), len(feats.DYNAMIC_FEATURES),
                      width=8, layers=2, att=4, hidden=8)
    _, logp = ft.sample_plans(ft.network_rows(model, sample), sample, 4, 1.0, torch.Generator().manual_seed(0))
    logp.sum().backward()
    assert model.node_embed.weight.grad.abs().sum() > 0


def test_a_sampled_plan_costs_what_the_report_computes(sample):
    """Leg costs plus the congestion the routes induce on each other, as the planning
    layer prices a plan with its legs on their shortest paths."""
    plans, _ = ft.sample_plans(sample.log_expert, sample, 3, 2.0, torch.Generator().manual_seed(1))
    request = small()
    for plan in plans:
        routes = [PlannedRoute(agv=k, places=[int(sample.start[k]), *stops, int(sample.end[k])]) for k, stops in plan]
        expected = legs_cost(sample.problem, request, routes, route_legs(sample.problem, routes))
        assert ft.plan_cost(sample, plan) == pytest.approx(expected, rel=1e-9)
    induced = ft.plan_cost(sample, plans[0]) - sum(sample.cost[[int(sample.start[k]), *r], [*r, int(sample.end[k])]].sum()
                                                   for k, r in plans[0])
    assert induced > 0  # narrow lifts: the routes do congest each other


def test_route_weights_widened_for_a_fleet_network_score_as_the_route_model(sample):
    route = tiny_net(3).eval()
    fleet = NahacoNet(len(feats.FLEET_NODE_FEATURES), len(feats.EDGE_FEATURES), len(feats.DYNAMIC_FEATURES),
                      width=8, layers=2, att=4, hidden=8)
    fleet.load_state_dict(ft.widened(route.state_dict(), len(feats.FLEET_NODE_FEATURES)))
    fleet.eval()
    s = sample
    with torch.inference_mode():
        a = fleet(s.nodes, s.edge_index, s.edges, s.dynamic)
        b = route(s.nodes[:, :len(feats.NODE_FEATURES)], s.edge_index, s.edges, s.dynamic)
    assert torch.allclose(a, b, atol=1e-6)


@pytest.fixture
def small_judge(monkeypatch):
    """Promotion on two small held-out fleets, two iterations each."""
    monkeypatch.setattr(ft, "family_pool", lambda seeds: [small(s % 7, cargo=20, agvs=2) for s in seeds[:2]])
    monkeypatch.setattr(ft, "PROMOTION_ITERATIONS", 2)


def test_a_fleet_training_run_exports_a_fleet_model_that_fleet_requests_plan_with(tmp_path, small_judge):
    store = tmp_path / "store"
    add_version(store, 1)  # the route default fleets plan with until a fleet model is promoted
    cfg = TrainConfig(purpose="fleet", minutes=5, steps=2, pool=5, batch=2, ants=4, width=8, layers=2, k=8,
                      val_every=2, start_from=1, promote=True, run_dir=str(tmp_path / "run"), store=str(store),
                      version=2)
    metrics = train(cfg)
    decision = metrics["promotion"]
    assert metrics["steps_done"] == 2 and decision["baseline"]["version"] == 1 and decision["forced"]
    assert "planned through the planner for 2 iterations" in decision["protocol"]
    for gap in (decision["val_gap_vs_expert"], decision["baseline"]["val_gap_vs_expert"]):
        assert -0.5 < gap < 0.5
    assert (tmp_path / "run" / "curves.png").is_file()

    models = ModelStore(store)
    assert models.reload()["loaded"] == ["nahaco/1", "nahaco/2"]
    fleet_model = models.get(None, "fleet")
    assert fleet_model.ref.version == 2 and fleet_model.purpose == "fleet" and fleet_model.runtime == "lean"
    assert fleet_model.manifest.features.kind == "fleet"
    assert models.default().ref.version == 1  # single routes keep the route model

    planner = Planner(Settings(model_store=store, warmup=False), models)
    fleet_plan = planner.plan(small(1, cargo=20, agvs=2, heuristic="neural", iterations=3, seed=1))
    assert fleet_plan.model.version == 2 and fleet_plan.solver.heuristic == "neural"
    route_plan = planner.plan(PlanRequest.model_validate(tiny_request(heuristic="neural")))
    assert route_plan.model.version == 1
    with pytest.raises(InvalidRequest) as err:
        planner.plan(PlanRequest.model_validate(tiny_request(heuristic="neural", model_version=2)))
    assert (err.value.code, err.value.field) == ("model_purpose", "solver.model_version")


def test_judging_a_fleet_model_plans_the_held_out_fleets_and_records_the_decision(tmp_path, small_judge):
    add_version(tmp_path, 1)
    add_version(tmp_path, 2, purpose="fleet", promoted={"promoted": False})
    decision = judge(TrainConfig(judge=2, store=str(tmp_path)))
    assert decision["baseline"]["version"] == 1 and "2 held-out fleet instances" in decision["protocol"]
    assert decision["promoted"] == (decision["val_gap_vs_expert"] <= decision["baseline"]["val_gap_vs_expert"])
    store = ModelStore(tmp_path)
    store.reload()
    assert store.manifest("nahaco", 2).promotion.promoted == decision["promoted"]
    assert store.default(purpose="fleet").ref.version == (2 if decision["promoted"] else 1)
    again = ft.judge_fleet(store, 2)  # an iteration budget: the same plans every time
    assert again["val_gap_vs_expert"] == decision["val_gap_vs_expert"]


def test_fleets_plan_with_the_route_default_until_a_fleet_model_is_promoted(tmp_path):
    add_version(tmp_path, 1)
    add_version(tmp_path, 2, purpose="fleet", promoted={"promoted": False})
    store = ModelStore(tmp_path)
    store.reload()
    assert store.default(purpose="fleet").ref.version == 1
    add_version(tmp_path, 3, purpose="fleet")
    store.reload()
    assert (store.default().ref.version, store.default(purpose="fleet").ref.version) == (1, 3)
    (listing,) = store.listing()
    by_version = {v["version"]: v for v in listing["versions"]}
    assert by_version[1]["default_for"] == ["route"] and by_version[3]["default_for"] == ["fleet"]
    assert by_version[3]["purpose"] == "fleet" and by_version[3]["why"] == "the newest promoted fleet version"
    assert by_version[2]["default_for"] == [] and not by_version[2]["promoted"]
