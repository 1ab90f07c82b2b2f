"""Contraction changes nothing a client can see: every figure of a plan is the same on
the contracted graph as on the original one, one-way aisles and parallel edges included."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request, warehouse_request
from service.planning.planner import Planner
from service.planning.report import PlannedRoute, report
from tests.recompute import check_plan


def _with_parallel_edges(body: dict, every: int = 7) -> dict:
    """Copies of some edges beside them, shorter or longer, one-way or not."""
    body = copy.deepcopy(body)
    extra = []
    for k, e in enumerate(body["warehouse"]["edges"]):
        if k % every == 0:
            twin = dict(e, length=(k % 3) + 0.5, traffic=float(k % 5))
            if k % 2:
                twin["directed"] = True
            extra.append(twin)
    body["warehouse"]["edges"] += extra
    return body


CASES = {
    "one-way": warehouse_request(60, 3, levels=3, aisles=8, slots=20, one_way=True),
    "parallel": _with_parallel_edges(warehouse_request(60, 4, levels=2, aisles=8, slots=20)),
    "one-way+parallel": _with_parallel_edges(warehouse_request(50, 5, levels=2, aisles=6, slots=16, one_way=True)),
    "fleet": _with_parallel_edges(fleet_request(50, 4, 6, levels=3, aisles=6, slots=16)),
}


@pytest.mark.parametrize("name", CASES)
def test_every_figure_is_the_same_contracted_or_not(name):
    body = copy.deepcopy(CASES[name])
    body["solver"] = {"iterations": 3, "seed": 1}
    req = PlanRequest.model_validate(body)
    full, small = build_problem(req, contract_graph=False), build_problem(req)
    assert small.contracted.n_nodes < full.contracted.n_nodes / 2  # it did contract
    np.testing.assert_allclose(small.distance + small.congestion, full.distance + full.congestion, rtol=1e-12)
    plan = Planner(Settings(warmup=False)).plan(req).model_dump(by_alias=True)
    check_plan(body, plan)
    index = {c["id"]: k for k, c in enumerate(body["cargo"], start=1)}
    agv_index = {a["id"]: k for k, a in enumerate(body.get("agvs") or [])}

    def ends(agv) -> tuple[int, int]:
        if full.agv_start is None:
            return 0, 0
        return int(full.agv_start[agv_index[agv]]), int(full.agv_end[agv_index[agv]])

    routes = [PlannedRoute(r["agv"], [ends(r["agv"])[0], *(index[s] for s in r["stops"]), ends(r["agv"])[1]])
              for r in plan["routes"]]
    a, ta = report(full, req, routes, [])
    b, tb = report(small, req, routes, [])
    for key in ("distance", "congestion", "induced_congestion", "cost", "max_utilisation"):
        assert getattr(ta, key) == pytest.approx(getattr(tb, key), rel=1e-9)
    for ra, rb in zip(a, b):
        for la, lb in zip(ra.legs, rb.legs):
            for key in ("distance", "congestion", "induced_congestion", "handling", "cost"):
                assert getattr(la, key) == pytest.approx(getattr(lb, key), rel=1e-9, abs=1e-12)
            assert la.path[0] == lb.path[0] and la.path[-1] == lb.path[-1]
