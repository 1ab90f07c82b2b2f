"""The cost model against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from service.domain import cost as cm


def test_manhattan_length_is_eq8():
    """Eq. 8 sums |dx| + |dy| + |dz|."""
    assert cm.manhattan_length(np.array([0.0, 1.0, 2.0]), np.array([3.0, -1.0, 2.5])) == pytest.approx(5.5)


def test_edge_congestion_is_eq10():
    """Eq. 10: t * delta * tc / cap, e.g. 4 * 0.5 * 10 / 20 = 1."""
    out = cm.edge_congestion(np.array([4.0, 2.0]), np.array([10.0, 0.0]), np.array([20.0, 5.0]), 0.5)
    np.testing.assert_allclose(out, [1.0, 0.0])


def test_handling_is_reciprocal_of_eq7():
    """1/H for depot->cargo (size 2, weight 10, special 2): (3 + 0.5*1 + 0.1*5) / (1*1.5)."""
    d = np.array([[0.0, 3.0], [3.0, 0.0]])
    h = cm.handling(d, np.array([0.0, 2.0]), np.array([0.0, 10.0]), np.array([1.0, 2.0]), 0.5, 0.1, 1.0)
    assert h[0, 1] == pytest.approx((3 + 0.5 * 1 + 0.1 * 5) / 1.5)
    assert h[0, 1] == h[1, 0]
    # Diagonal: distance 0 but the stop's own attributes still count.
    assert h[1, 1] == pytest.approx((0.5 * 2 + 0.1 * 10) / 2)
    np.testing.assert_allclose(cm.expert_heuristic(h)[0, 1], 1.5 / 4.0)


def test_leg_and_tour_cost_are_eq9():
    """Eq. 9: sum over the closed tour of 1/H + Con."""
    hand = np.array([[0, 1, 2], [1, 0, 3], [2, 3, 0]], float)
    con = np.array([[0, 0.5, 0], [0, 0, 1], [0, 0.25, 0]], float)
    c = cm.leg_cost(hand, con)
    assert cm.tour_cost(np.array([0, 1, 2]), c) == pytest.approx(1.5 + 4 + 2)
    assert cm.tour_cost(np.array([0, 2, 1]), c) == pytest.approx(2 + 3.25 + 1)


def test_tsp_reduction():
    """With alpha = beta = 0, gamma = 1 and special 1, handling is the distance itself."""
    d = np.random.default_rng(0).random((5, 5))
    ones = np.ones(5)
    np.testing.assert_allclose(cm.handling(d, ones, ones, ones, 0.0, 0.0, 1.0), d)
