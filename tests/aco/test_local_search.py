"""Local search: tours stay permutations, costs never rise, asymmetric moves priced exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco.colony import LocalSearch
from service.aco.local_search import tour_cost


def _matrix(n: int, seed: int, asym: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    c = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    if asym:
        c = c + rng.random((n, n)) * 0.3  # one-way detours make i->j differ from j->i
        np.fill_diagonal(c, 0.0)
    return c


def _start(n: int, seed: int, asym: bool) -> tuple[np.ndarray, LocalSearch, np.ndarray]:
    """A cost matrix, its local search and a random tour to start from."""
    c = _matrix(n, seed, asym)
    return c, LocalSearch(c, 8), np.random.default_rng(seed).permutation(n).astype(np.int32)


def _assert_valid(tour: np.ndarray, cost: float, c: np.ndarray, bound: float) -> None:
    """A permutation whose reported cost is its real cost, at most ``bound``."""
    assert sorted(tour.tolist()) == list(range(len(c)))
    assert cost <= bound + 1e-9
    assert abs(cost - tour_cost(tour, c)) < 1e-9


@settings(max_examples=40, deadline=None)
@given(n=st.integers(5, 60), seed=st.integers(0, 10_000), asym=st.booleans())
def test_descend_never_worsens_and_reports_true_cost(n, seed, asym):
    """The reported cost is the tour's real cost and no higher than the start."""
    c, ls, tour = _start(n, seed, asym)
    before = tour_cost(tour, c)
    _assert_valid(tour, ls.descend(tour), c, before)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(8, 60), seed=st.integers(0, 10_000), asym=st.booleans())
def test_kicks_keep_a_permutation_and_never_worsen(n, seed, asym):
    """Iterated local search returns a permutation no worse than its start."""
    c, ls, tour = _start(n, seed, asym)
    start = ls.descend(tour)
    _assert_valid(tour, ls.kick(tour, 200, 10, seed), c, start)


def test_asymmetric_local_optimum_beats_random_starts():
    """On a directed matrix, the search ends far below random tours."""
    c = _matrix(80, 3, True)
    ls = LocalSearch(c, 10)
    rng = np.random.default_rng(0)
    tour = rng.permutation(80).astype(np.int32)
    assert ls.asym
    assert ls.descend(tour) < 0.5 * np.mean([tour_cost(rng.permutation(80).astype(np.int32), c) for _ in range(20)])
