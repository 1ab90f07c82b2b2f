"""Pair matrices of the tiny warehouse against paths and sums worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from service.domain.errors import InvalidRequest
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from tests.conftest import tiny_request


@pytest.fixture
def problem():
    return build_problem(PlanRequest.model_validate(tiny_request()))


def test_depot_first_then_cargo(problem):
    """Stop 0 is the depot, then cargo in request order, with Eq. 6 tensors."""
    assert problem.stop_ids == ["depot", "p1", "p2", "p3", "p4"]
    np.testing.assert_allclose(problem.cargo_tensor[0], [0, 0, 0, 0, 0, 1])
    np.testing.assert_allclose(problem.cargo_tensor[2], [2, 1, 0, 0.5, 2, 2])


def test_leg_routes_minimise_length_plus_congestion(problem):
    """a->g: a-f-g (3.5, no congestion) beats a-b-c-g (3 long, 0.55 congestion)."""
    assert problem.distance[0, 2] == pytest.approx(3.5)
    assert problem.congestion[0, 2] == pytest.approx(0.0)
    assert [problem.graph.ids[v] for v in problem.leg_nodes(0, 2)] == ["a", "f", "g"]


def test_hand_computed_legs(problem):
    """Distances, congestion (Eq. 10), handling (1/H, Eq. 7) and cost (Eq. 9) by hand."""
    # depot -> p1: a-b-c, d = 2, con = 0.25 + 0.25, 1/H = (2 + 0.5*0.5 + 0.1*5) / 1.
    assert problem.distance[0, 1] == pytest.approx(2.0)
    assert problem.congestion[0, 1] == pytest.approx(0.5)
    assert problem.handling[0, 1] == pytest.approx(2.75)
    assert problem.cost[0, 1] == pytest.approx(3.25)
    # p1 -> p2 uses the one-way c->g (length 1, con 1*0.5*2/20); back is g-c, length 4.
    assert problem.distance[1, 2] == pytest.approx(1.0)
    assert problem.congestion[1, 2] == pytest.approx(0.05)
    assert problem.handling[1, 2] == pytest.approx((1 + 0.5 * 0.75 + 0.1 * 6) / 1.5)
    assert problem.distance[2, 1] == pytest.approx(4.0)
    assert problem.cost[2, 1] == pytest.approx((4 + 0.5 * 0.75 + 0.1 * 6) / 1.5)
    # depot -> p3 by the lift: free-flow time 6 given, so con = 6*0.5*5/20 + 1*0.5*1/20.
    assert problem.distance[0, 3] == pytest.approx(4.0)
    assert problem.congestion[0, 3] == pytest.approx(0.775)


def test_asymmetric_with_one_way_edge(problem):
    """The one-way c->g edge makes p1->p2 cheaper than p2->p1."""
    assert problem.cost[1, 2] < problem.cost[2, 1]


def test_metric_mode_without_graph():
    """Euclidean and Manhattan distances between coordinates, no congestion, no paths."""
    body = {
        "depot": {"x": 0, "y": 0}, "metric": "manhattan",
        "cargo": [{"id": 1, "x": 3, "y": 4}, {"id": 2, "x": 0, "y": 1, "z": 2}],
    }
    p = build_problem(PlanRequest.model_validate(body))
    assert p.distance[0, 1] == 7 and p.distance[1, 2] == 3 + 3 + 2
    body["metric"] = "euclidean"
    p = build_problem(PlanRequest.model_validate(body))
    assert p.distance[0, 1] == pytest.approx(5.0)
    assert not p.congestion.any() and p.leg_nodes(0, 1) is None


def test_parallel_edges_keep_the_cheapest():
    """Two a-b edges: the leg takes the cheaper one and reports its index."""
    body = tiny_request()
    body["warehouse"]["edges"].append({"source": "b", "target": "a", "length": 0.5})
    p = build_problem(PlanRequest.model_validate(body))
    assert p.distance[0, 1] == pytest.approx(1.5)


def test_zero_length_edges_are_edges():
    """A zero-length, congestion-free edge still connects its nodes."""
    body = {
        "warehouse": {"nodes": [{"id": 0, "x": 0, "y": 0}, {"id": 1, "x": 0, "y": 0}],
                      "edges": [{"source": 0, "target": 1}]},
        "depot": 0, "cargo": [{"id": "x", "node": 1}],
    }
    p = build_problem(PlanRequest.model_validate(body))
    assert p.distance[0, 1] == 0.0


@pytest.mark.parametrize(
    ("mutate", "field", "code"),
    [
        (lambda b: b["warehouse"]["nodes"].append({"id": "a", "x": 9, "y": 9}), "warehouse.nodes[8].id", "duplicate_node"),
        (lambda b: b["warehouse"]["edges"].append({"source": "a", "target": "zz"}), "warehouse.edges[9].target", "unknown_node"),
        (lambda b: b.update(depot="zz"), "depot", "unknown_node"),
        (lambda b: b["cargo"][1].update(node="zz"), "cargo[1].node", "unknown_node"),
        (lambda b: b["cargo"].append({"id": "p1", "node": "b"}), "cargo[4].id", "duplicate_cargo"),
        (lambda b: b["cargo"].append({"id": "depot", "node": "b"}), "cargo[4].id", "duplicate_cargo"),
        (lambda b: b["warehouse"]["nodes"].append({"id": "island", "x": 5, "y": 5}) or b["cargo"].append({"id": "q", "node": "island"}), "cargo[4].node", "unreachable"),
    ],
)
def test_graph_validation(mutate, field, code):
    """Each cross-reference error names its field."""
    body = tiny_request()
    mutate(body)
    with pytest.raises(InvalidRequest) as err:
        build_problem(PlanRequest.model_validate(body))
    assert (err.value.field, err.value.code) == (field, code)


def test_one_way_dead_end_is_unreachable_back():
    """A cargo reached only by a one-way edge cannot return to the depot."""
    body = tiny_request()
    body["warehouse"]["nodes"].append({"id": "sink", "x": 3, "y": 0})
    body["warehouse"]["edges"].append({"source": "c", "target": "sink", "directed": True})
    body["cargo"].append({"id": "q", "node": "sink"})
    with pytest.raises(InvalidRequest, match="cannot return") as err:
        build_problem(PlanRequest.model_validate(body))
    assert err.value.field == "cargo[4].node"
