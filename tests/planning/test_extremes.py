"""Extreme but valid numbers never hold a planning thread (issue 21).

Coordinates from 1e-9 to 1e11, stops a rounding error apart, weights and sizes over
sixteen decades, matrices mixing both: every request is either refused with a 422 that
names its field or answered with finite figures inside its time limit plus a margin.
One such request (three stops 1e-9 apart at x = 2.9e7) once made 2-opt undo and redo a
move for good, its gain passing an absolute tolerance by rounding alone."""

from __future__ import annotations

import math
import time

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from service.config import Settings
from service.domain.errors import InvalidRequest
from service.domain.schemas import PlanRequest
from service.planning.planner import Planner
from service.store import ModelStore

_LIMIT_MS = 100
_MARGIN_S = 1.0  # the kernels' granularity and a busy CI machine; a stall is minutes


@pytest.fixture(scope="module")
def planner(tmp_path_factory) -> Planner:
    s = Settings(model_store=tmp_path_factory.mktemp("store"), warmup=False)
    p = Planner(s, ModelStore(s.model_store, s.model_name, s.model_version))
    for agvs in (None, [{"id": "a"}, {"id": "b"}]):  # compile the kernels outside the clock
        body = {"metric": "euclidean", "depot": {"x": 0, "y": 0}, "solver": {"time_limit_ms": 300, "seed": 1},
                "cargo": [{"id": k, "x": float(k % 7), "y": float(k // 7)} for k in range(30)]}
        p.plan(PlanRequest.model_validate(body if agvs is None else {**body, "agvs": agvs}))
    return p


decade = st.floats(-15, 11).map(lambda e: 10.0**e)


@st.composite
def requests(draw) -> dict:
    n = draw(st.integers(4, 30))
    scale = draw(st.floats(-9, 11).map(lambda e: 10.0**e))
    spread = draw(st.floats(-15, -1).map(lambda e: 10.0**e))  # a cluster's width, relative
    unit = st.floats(-1, 1)
    pts = []
    for _ in range(n):
        if draw(st.booleans()):
            pts.append((draw(unit) * scale, draw(unit) * scale))
        else:  # near-duplicates: a rounding error apart at this scale
            pts.append((scale * (1 + spread * draw(unit)), scale * spread * draw(unit)))
    metric = draw(st.sampled_from(["euclidean", "manhattan", "matrix"]))
    cargo = [{"id": k, "weight": draw(decade), "size": draw(decade)} for k in range(n)]
    body: dict = {"cargo": cargo, "solver": {"time_limit_ms": _LIMIT_MS, "seed": draw(st.integers(0, 99))}}
    if metric == "matrix":
        every = [(0.0, 0.0), *pts]
        body["metric"] = "matrix"
        body["matrix"] = {"distance": [[math.dist(a, b) for b in every] for a in every]}
    else:
        body.update(metric=metric, depot={"x": 0.0, "y": 0.0})
        for c, (x, y) in zip(cargo, pts):
            c.update(x=x, y=y)
    if draw(st.booleans()):
        body["agvs"] = [{"id": f"agv{i}", "capacity": {"weight": 1e12}} for i in range(draw(st.integers(1, 3)))]
    return body


_STALLED_ONCE = {
    "metric": "euclidean", "depot": {"x": 0.0, "y": 0.0}, "solver": {"time_limit_ms": _LIMIT_MS, "seed": 535},
    "cargo": [{"id": k, "x": x, "y": y, "weight": w} for k, (x, y, w) in enumerate([
        (-1247989.19, -1043504.14, 170.2), (28570285.3069767, -1.19e-09, 1.7e-09),
        (28570285.3069767, 1.38e-10, 25367.8), (4649523.97, -9178788.32, 2644.6), (5904034.34, 5259131.68, 6.5e-4),
        (10333505.9, -3815603.15, 30197.1), (28570285.3069767, 1.29e-09, 9.7e-05), (25042653.9, -1999783.2, 0.41)])],
}


@given(body=requests())
@example(body=_STALLED_ONCE)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
def test_extreme_numbers_answer_inside_the_deadline(planner, body):
    request = PlanRequest.model_validate(body)
    started = time.perf_counter()
    try:
        response = planner.plan(request, start=started)
    except InvalidRequest as exc:
        assert exc.body()["error"]["code"] == "out_of_range" and exc.body()["error"]["field"]
        return
    finally:
        elapsed = time.perf_counter() - started
        assert elapsed <= _LIMIT_MS / 1000 + _MARGIN_S, f"{elapsed:.2f} s for a {_LIMIT_MS} ms limit"
    totals = response.totals
    assert all(math.isfinite(v) for v in (totals.cost, totals.distance, totals.congestion))
    served = [str(s) for r in response.routes for s in r.stops] + [str(u.id) for u in response.unassigned]
    assert sorted(served) == sorted(str(c["id"]) for c in body["cargo"])
