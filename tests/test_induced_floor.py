"""The bench's floor on the congestion between routes: the minimum it takes, and plans above it."""

from __future__ import annotations

import numpy as np
import pytest

from bench.families import family_request
from bench.induced_floor import cut_floor, induced_floor, routes_needed
from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.planner import Planner


def test_cut_floor_spreads_the_crossings():
    # One edge, three routes crossing twice each: F = 6, 36 - 3 x 4 = 24 pairs' worth.
    assert cut_floor(np.array([0.5]), 3) == pytest.approx(0.5 * 24)
    # Two alike edges: 3 + 3 traversals, each max(9 - 6, 0).
    assert cut_floor(np.array([1.0, 1.0]), 3) == pytest.approx(6.0)
    # A dearer edge takes fewer: 2 on the edge of weight 10, the other 4 on the cheap one.
    assert cut_floor(np.array([10.0, 1.0]), 3) == pytest.approx(8.0)
    # One route alone congests nobody.
    assert cut_floor(np.array([2.0, 3.0]), 1) == 0.0
    assert cut_floor(np.array([]), 4) == 0.0


def test_routes_needed_counts_every_dimension():
    body = fleet_request(12, 4, seed=1, levels=2, aisles=4, slots=8)
    req = PlanRequest.model_validate(body)
    items = req.agvs[0].capacity.items
    assert routes_needed(req, list(range(12))) >= int(np.ceil(12 / items))
    assert routes_needed(req, []) == 0


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_plans_pay_at_least_the_floor(seed):
    """Plans of small fleets whose routes share lifts and the depot's edge never go below it."""
    body = fleet_request(40, 5, seed=seed, levels=3, aisles=6, slots=10, solver={"iterations": 3, "seed": 1})
    req = PlanRequest.model_validate(body)
    floor = induced_floor(build_problem(req), req)
    assert {"depot", "levels above z=4"} <= set(floor)  # levels 4 apart; level 0's cut shares the depot's lift
    resp = Planner(Settings(warmup=False)).plan(req)
    assert sum(floor.values()) > 0
    assert resp.totals.induced_congestion >= sum(floor.values()) - 1e-9


def test_floor_refuses_agvs_away_from_the_depot():
    body = fleet_request(10, 2, seed=2, levels=2, aisles=4, slots=8)
    body["agvs"][0]["start"] = body["cargo"][0]["node"]
    req = PlanRequest.model_validate(body)
    with pytest.raises(ValueError, match="depot"):
        induced_floor(build_problem(req), req)


def test_cuts_that_share_an_edge_count_once():
    """An edge from level 0 straight to level 2 lies in both level cuts: the second is left
    out. (The service's own generator puts a lift at the depot: there the depot's cut goes
    first and level 0's is left out.)"""
    body = family_request("sparse-k8", 1)
    req = PlanRequest.model_validate(body)
    assert list(induced_floor(build_problem(req), req))[:3] == ["depot", "levels above z=0", "levels above z=5"]
    body["warehouse"]["edges"].append({"source": "L0A3B5", "target": "L2A3B5"})
    req = PlanRequest.model_validate(body)
    assert list(induced_floor(build_problem(req), req))[:3] == ["depot", "levels above z=0", "ring 1"]
