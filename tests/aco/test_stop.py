"""Stopping criteria: the iteration cap is exact, convergence needs patience in both senses."""

from __future__ import annotations

import time

import pytest

from service.aco import MaxIterations, MultipleCriteria, NoImprovement
from service.aco.stop import MaxRuntime, cut_short, progress


def test_max_iterations_stops_after_exactly_that_many():
    stop = MaxIterations(3)
    assert [stop(1.0) for _ in range(3)] == [False, False, True]
    assert progress(stop) == 1.0


def test_no_improvement_needs_both_iterations_and_a_share_of_the_time():
    """Five rounds without a better cost are not enough while the last improvement is
    recent relative to the time spent; once it is old enough, it stops."""
    stop = NoImprovement(5, 0.5, start=time.perf_counter() - 10.0)  # 10 s spent already
    assert not stop(10.0)  # improves (the first cost) now
    assert not any(stop(10.0) for _ in range(5))  # 5 stale rounds, but improved just now
    stop._improved_at -= 6.0  # as if the last improvement were 6 s ago: over half the time spent
    assert stop(10.0) and stop.converged
    assert not stop(9.0) and not stop.converged  # a better cost resets it


def test_multiple_criteria_report_the_largest_progress():
    stop = MultipleCriteria([MaxIterations(4), MaxRuntime(1000.0), NoImprovement(2, 0.1)])
    stop(1.0)
    assert 0.25 <= progress(stop) < 0.26


def test_coolings_count_what_they_are_told_and_stop_when_one_gains_too_little():
    """Coolings hear of work through MultipleCriteria; progress is the share of the current
    cooling (it starts again at 0 when the next, twice as long, begins), and a cooling that
    took less than the tolerance off the best cost ends the search."""
    from service.aco import Coolings
    from service.aco.stop import count_work

    work = Coolings(100, growth=2.0, tolerance=0.01)
    stop = MultipleCriteria([MaxRuntime(1000.0), work])
    count_work(stop, 40)
    assert not stop(10.0) and 0.4 <= progress(stop) < 0.41
    count_work(MaxRuntime(1.0), 10)  # criteria that count no work ignore it
    count_work(stop, 60)
    assert not stop(10.0) and work.coolings == 1 and work.progress() == 0.0  # the first always goes on
    count_work(stop, 200)
    assert not stop(9.0) and work.coolings == 2  # 10% better: a third, of 400 steps
    count_work(stop, 399)
    assert not stop(9.0) and 0.99 < progress(stop) < 1.0
    count_work(stop, 1)
    assert stop(8.95) and work.converged and work.coolings == 3  # 0.6% better: converged
    assert stop(1.0)  # and stays so


def test_a_cooling_over_new_costs_is_measured_from_its_first_best():
    """After rebase (a phase prices the legs anew) the cooling's gain counts from the first
    best it hears under the new costs, not from the old costs' best."""
    from service.aco import Coolings
    from service.aco.stop import count_work

    work = Coolings(10, growth=1.0, tolerance=0.01)
    count_work(work, 10)
    assert not work(100.0)  # the first cooling always goes on
    work.rebase()
    count_work(work, 5)
    assert not work(150.0)  # dearer costs: this is the reference now
    count_work(work, 5)
    assert not work(140.0)  # 6.7% better than 150: goes on
    count_work(work, 10)
    assert work(139.9) and work.coolings == 3


def test_coolings_refuse_bad_settings():
    from service.aco import Coolings

    for bad in ({"first": 0}, {"first": 10, "growth": 0.5}, {"first": 10, "tolerance": -1.0}):
        with pytest.raises(ValueError):
            Coolings(**bad)


def test_a_time_limit_says_when_it_cut_the_search_a_round_short():
    """cut_short: the time limit stopped the search with time left (another round as long
    as the last would overrun it), and no other criterion said stop."""
    limit = MaxRuntime(0.2)
    time.sleep(0.15)  # a round of 150 ms, 50 ms left
    assert limit(1.0) and cut_short(limit)
    assert not MaxRuntime(10.0)(1.0) and not cut_short(MaxRuntime(10.0))
    spent = MaxRuntime(0.0)
    assert spent(1.0) and not cut_short(spent)  # no time left to give
    both = MultipleCriteria([MaxRuntime(0.2), MaxIterations(1)])
    time.sleep(0.15)
    assert both(1.0) and not cut_short(both)  # the iterations ended it as well
    alone = MultipleCriteria([MaxRuntime(0.2), MaxIterations(5)])
    time.sleep(0.15)
    assert alone(1.0) and cut_short(alone)
