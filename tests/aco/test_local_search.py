"""Local search: tours stay permutations, costs never rise, asymmetric moves priced exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco.colony import LocalSearch
from service.aco.local_search import _lk, _three_opt_move, lk_scratch, tour_cost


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
@given(n=st.integers(8, 60), seed=st.integers(0, 10_000), asym=st.booleans(),
       accept=st.sampled_from([0.0, 0.3, 2.0]))
def test_kicks_keep_a_permutation_and_never_worsen(n, seed, asym, accept):
    """Iterated local search returns a permutation no worse than its start, also when
    its walk may go on from worse tours."""
    c, ls, tour = _start(n, seed, asym)
    start = ls.descend(tour)
    _assert_valid(tour, ls.kick(tour, 200, 10, seed, accept), c, start)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(8, 60), seed=st.integers(0, 10_000), asym=st.booleans(), swaps=st.integers(1, 6))
def test_descent_near_a_local_optimum(n, seed, asym, swaps):
    """A tour a few changes away from a local optimum, descended from its changes only,
    is a valid tour no worse than it was."""
    c, ls, ref = _start(n, seed, asym)
    ls.descend(ref)
    tour = ref.copy()
    rng = np.random.default_rng(seed)
    for _ in range(swaps):
        i, j = rng.integers(n, size=2)
        tour[i], tour[j] = tour[j], tour[i]
    _assert_valid(tour, ls.descend(tour, near=ref), c, tour_cost(tour, c))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(8, 40), seed=st.integers(0, 10_000), data=st.data())
def test_three_opt_move_is_exact_or_refused(n, seed, data):
    """Break three tour edges, labelled in any order and orientation, and join t2-t3,
    t4-t5, t6-t1: either one tour with exactly those edges changed, or a refusal that
    leaves the tour as it was."""
    c = _matrix(n, seed, False)
    rng = np.random.default_rng(seed)
    t = rng.permutation(n).astype(np.int32)
    pos = np.empty(n, np.int32)
    pos[t] = np.arange(n, dtype=np.int32)
    cuts = data.draw(st.lists(st.integers(0, n - 1), min_size=3, max_size=3, unique=True))
    ends = []
    for p in data.draw(st.permutations(cuts)):
        a, b = int(t[p]), int(t[(p + 1) % n])
        ends += [a, b] if data.draw(st.booleans()) else [b, a]
    t1, t2, t3, t4, t5, t6 = ends
    before = t.copy()
    old = tour_cost(t, c)
    moved = _three_opt_move(t, pos, t1, t2, t3, t4, t5, t6, np.empty(n, np.int32))
    if not moved:
        assert np.array_equal(t, before)
        return
    assert sorted(t.tolist()) == list(range(n))
    assert np.array_equal(pos[t], np.arange(n))
    gain = c[t1, t2] + c[t3, t4] + c[t5, t6] - c[t2, t3] - c[t4, t5] - c[t6, t1]
    assert abs(tour_cost(t, c) - (old - gain)) < 1e-9
    edges = {frozenset((int(t[k]), int(t[(k + 1) % n]))) for k in range(n)}
    assert {frozenset((t2, t3)), frozenset((t4, t5)), frozenset((t6, t1))} <= edges


@settings(max_examples=40, deadline=None)
@given(n=st.integers(5, 60), seed=st.integers(0, 10_000))
def test_lin_kernighan_move_is_exact_or_refused(n, seed):
    """A Lin-Kernighan chain from every stop of a random tour: the tour stays a tour with
    pos its inverse, the delta it reports is the real change, and no move (0) leaves the
    tour as it was; its endpoints are queued for the next descent."""
    c = _matrix(n, seed, False)
    ls = LocalSearch(c, 8)
    t = np.random.default_rng(seed).permutation(n).astype(np.int32)
    pos = np.empty(n, np.int32)
    pos[t] = np.arange(n, dtype=np.int32)
    scratch = lk_scratch(ls.cand.shape[1])
    moves = 0
    for a in range(n):
        queue, inq, state = np.empty(n, np.int32), np.zeros(n, np.bool_), np.zeros(2, np.int64)
        before, old = t.copy(), tour_cost(t, c)
        delta = _lk(a, t, pos, ls.cost, ls.cand, scratch, queue, inq, state, 1e-12 * old)
        assert sorted(t.tolist()) == list(range(n))
        assert np.array_equal(pos[t], np.arange(n))
        if delta == 0.0:
            assert np.array_equal(t, before)
            assert state[1] == 0
        else:
            moves += 1
            assert delta < 0.0
            assert abs(tour_cost(t, c) - (old + delta)) < 1e-9
            assert inq[a] and state[1] >= 4
    assert moves > 0 or n < 20  # a random tour of 20 stops or more has improving chains


def test_asymmetric_local_optimum_beats_random_starts():
    """On a directed matrix, the search ends far below random tours."""
    c = _matrix(80, 3, True)
    ls = LocalSearch(c, 10)
    rng = np.random.default_rng(0)
    tour = rng.permutation(80).astype(np.int32)
    assert ls.asym
    assert ls.descend(tour) < 0.5 * np.mean([tour_cost(rng.permutation(80).astype(np.int32), c) for _ in range(20)])
