"""The colony: optimal on tiny instances, reproducible with a seed, honest about time."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from service.aco import ColonyParams, MaxIterations, MaxRuntime, MultipleCriteria, solve, solve_ils
from service.aco.colony import candidate_lists
from service.domain.cost import expert_heuristic


def _brute_force(c: np.ndarray) -> float:
    n = c.shape[0]
    return min(
        sum(c[a, b] for a, b in zip((0, *p), (*p, 0))) for p in itertools.permutations(range(1, n))
    )


def _instance(n: int, seed: int, asym: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    c = np.abs(xy[:, None] - xy[None]).sum(-1)
    if asym:
        c += rng.random((n, n))
    np.fill_diagonal(c, 0)
    return c


@pytest.mark.parametrize("asym", [False, True])
@pytest.mark.parametrize("local_search", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finds_the_brute_force_optimum(seed, local_search, asym):
    """Every strategy reaches the optimum of an 8-stop instance."""
    c = _instance(8, seed, asym)
    r = solve(c, expert_heuristic(c + np.eye(8)), ColonyParams(local_search=local_search, n_ants=20),
              MaxIterations(60), seed=seed)
    assert r.cost == pytest.approx(_brute_force(c))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_tiny_instances(n):
    """Degenerate sizes still return a valid tour from the depot."""
    c = _instance(n, 0, True)
    r = solve(c, expert_heuristic(c + np.eye(n)), ColonyParams(), MaxIterations(5), seed=0)
    assert r.tour[0] == 0 and sorted(r.tour.tolist()) == list(range(n))
    if n >= 2:
        assert r.cost == pytest.approx(_brute_force(c))


def test_tours_are_permutations_from_the_depot():
    c = _instance(120, 5, False)
    r = solve(c, expert_heuristic(c + np.eye(120)), ColonyParams(), MaxIterations(5), seed=1)
    assert r.tour[0] == 0 and sorted(r.tour.tolist()) == list(range(120))
    assert r.cost == pytest.approx(c[r.tour, np.roll(r.tour, -1)].sum())


@pytest.mark.parametrize("lin_kernighan", [False, True])
def test_lin_kernighan_on_or_off(lin_kernighan):
    """The deep moves are a switch of the local search: either way a valid tour whose
    cost is its own."""
    c = _instance(120, 3, False)
    r = solve(c, expert_heuristic(c + np.eye(120)), ColonyParams(lin_kernighan=lin_kernighan),
              MaxIterations(4), seed=0)
    assert r.tour[0] == 0 and sorted(r.tour.tolist()) == list(range(120))
    assert r.cost == pytest.approx(c[r.tour, np.roll(r.tour, -1)].sum())
    ils = solve_ils(c, MaxIterations(2), lin_kernighan=lin_kernighan)
    assert sorted(ils.tour.tolist()) == list(range(120))


def test_seed_reproduces_the_tour():
    """Same seed and iteration budget: the same tour; another seed may differ."""
    c = _instance(150, 2, True)
    eta = expert_heuristic(c + np.eye(150))
    runs = [solve(c, eta, ColonyParams(), MaxIterations(8), seed=s) for s in (4, 4)]
    np.testing.assert_array_equal(runs[0].tour, runs[1].tour)
    assert runs[0].history == runs[1].history


@pytest.mark.parametrize("limit", [0.2, 0.6])
def test_time_limit_is_honoured(limit):
    """Anytime: the best tour comes back within 10% of the limit."""
    c = _instance(400, 3, False)
    eta = expert_heuristic(c + np.eye(400))
    solve(c, eta, ColonyParams(), MaxIterations(1), seed=0)  # compiled already
    t = time.perf_counter()
    solve(c, eta, ColonyParams(), MaxIterations(1), seed=0)
    one_s = time.perf_counter() - t
    t = time.perf_counter()
    r = solve(c, eta, ColonyParams(), MultipleCriteria([MaxRuntime(limit), MaxIterations(10**6)]), seed=0)
    assert time.perf_counter() - t <= 1.1 * limit
    # It goes on while time is left: more than one round wherever one takes well under the
    # limit (on a loaded machine one round of 400 stops can take most of 0.2 s).
    assert r.iterations > 1 or one_s > limit / 2


def test_ils_baseline_returns_a_good_tour():
    c = _instance(100, 1, False)
    r = solve_ils(c, MaxIterations(5), seed=0)
    assert sorted(r.tour.tolist()) == list(range(100))
    assert r.cost <= min(r.history) + 1e-9


def test_candidate_lists_exclude_self_and_sort():
    s = np.array([[0, 3, 1, 2], [3, 0, 5, 4], [1, 5, 0, 6], [2, 4, 6, 0]], float)
    np.testing.assert_array_equal(candidate_lists(s, 2, largest=False), [[2, 3], [0, 3], [0, 1], [0, 1]])


@pytest.mark.parametrize("bad", [{"n_ants": 0}, {"rho": 1.0}, {"candidates": 0}, {"p_best": 0.0}, {"kick_best": -1}, {"accept": -0.1}, {"max_segment": 0}])
def test_params_refuse_bad_values(bad):
    with pytest.raises(ValueError):
        ColonyParams(**bad)


def test_max_runtime_stops_before_a_round_that_would_overrun():
    """A 0.7 s round leaves 0.3 s of 1 s: another such round would overrun, so stop."""
    quick = MaxRuntime(1.0)
    assert not quick(0.0)
    slow = MaxRuntime(1.0)
    time.sleep(0.7)
    assert slow(0.0)
