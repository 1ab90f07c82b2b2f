"""The plan's clock (issue 22, first part): with a service time given, every route says
when its AGV arrives at, serves and leaves each stop; every time recomputes from the
request (tests/recompute.py); without one, the answer is as it was."""

from __future__ import annotations

import pytest

from tests.conftest import tiny_request
from tests.recompute import check_plan


def _fleet(body: dict) -> dict:
    body["agvs"] = [{"id": "agv-1", "capacity": {"items": 2}}, {"id": "agv-2", "capacity": {"items": 2}}]
    return body


@pytest.mark.parametrize("fleet", [False, True], ids=["one AGV", "fleet"])
def test_a_graph_plan_with_service_times_has_a_clock(client, fleet):
    body = tiny_request()
    body["cost_model"]["service_time"] = 1.5
    body["cargo"][2]["service_time"] = 4.0
    body["warehouse"]["edges"][0]["free_flow_time"] = 3.0  # time apart from length
    if fleet:
        _fleet(body)
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    plan = r.json()
    check_plan(body, plan)
    for route in plan["routes"]:
        times = [t for v in route["visits"] for t in (v["arrival"], v["departure"])]
        assert times == sorted(times) and route["end_time"] >= times[-1]
    p3 = next(v for route in plan["routes"] for v in route["visits"] if v["cargo"] == "p3")
    assert p3["departure"] - p3["start"] == pytest.approx(4.0)


def test_other_routes_delay_is_expected_apart_from_the_arrival(client):
    """Two AGVs share the aisles: the delay one causes the other is its expected_delay,
    equal to the route's induced congestion at its end, and not in its arrival times."""
    body = _fleet(tiny_request())
    body["cost_model"].update(service_time=1.0, agv_traffic=50.0)
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    for route in plan["routes"]:
        assert route["visits"][-1]["expected_delay"] <= route["induced_congestion"] + 1e-9


@pytest.mark.parametrize("metric", ["euclidean", "matrix"])
def test_plans_without_a_graph_have_a_clock_too(client, metric):
    if metric == "euclidean":
        body = {"depot": {"x": 0, "y": 0}, "cargo": [{"id": k, "x": k, "y": k % 3, "service_time": k}
                                                     for k in range(1, 7)]}
    else:
        d = [[abs(i - j) * 2.0 for j in range(5)] for i in range(5)]
        c = [[0.5 if i != j else 0.0 for j in range(5)] for i in range(5)]
        body = {"metric": "matrix", "matrix": {"distance": d, "congestion": c}, "cargo": [{"id": k} for k in "abcd"],
                "cost_model": {"service_time": 2.0, "speed": 4.0}}
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert plan["totals"]["makespan"] == plan["routes"][0]["end_time"] > 0


def test_without_a_service_time_the_answer_has_no_times(client):
    plan = client.post("/v1/plans", json=tiny_request()).json()
    check_plan(tiny_request(), plan)
    assert "visits" not in plan["routes"][0] and "makespan" not in plan["totals"]


def test_given_travel_times_set_the_clock(client):
    """matrix.duration: the legs take the given times (plus the given congestion), not
    distance / speed; given alone, the plan has a clock."""
    d = [[abs(i - j) * 2.0 for j in range(5)] for i in range(5)]
    t = [[(i + 1) * 10.0 + j if i != j else 0.0 for j in range(5)] for i in range(5)]
    body = {"metric": "matrix", "matrix": {"distance": d, "duration": t}, "cargo": [{"id": k} for k in "abcd"]}
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert plan["totals"]["makespan"] >= 50


def test_a_duration_matrix_of_the_wrong_shape_or_too_large_is_refused(client):
    d = [[0.0, 1.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]]
    body = {"metric": "matrix", "matrix": {"distance": d, "duration": [[0.0, 1.0], [1.0, 0.0]]},
            "cargo": [{"id": "a"}, {"id": "b"}]}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == "matrix.duration[0]"
    body["matrix"]["duration"] = [[0.0, 1e300, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 0.0]]
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and (r.json()["error"]["code"], r.json()["error"]["field"]) == (
        "out_of_range", "matrix.duration[0]")


def test_a_job_keeps_the_request_as_sent_and_its_clock(client):
    """A job stores its request as sent (defaults unset), so a job without a service time
    has no clock and one with it does, as the same plans through POST /v1/plans."""
    import time

    timed = tiny_request()
    timed["cost_model"]["service_time"] = 0.0  # given, even as 0: the plan has a clock
    for body, clock in ((tiny_request(), False), (timed, True)):
        job_id = client.post("/v1/plan-jobs", json=body).json()["id"]
        for _ in range(200):
            job = client.get(f"/v1/plan-jobs/{job_id}").json()
            if job["status"] == "succeeded":
                break
            time.sleep(0.05)
        check_plan(body, job["result"])
        assert ("visits" in job["result"]["routes"][0]) is clock
