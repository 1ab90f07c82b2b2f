"""Stopping criteria (PyVRP style): small callables asked once per iteration."""

from __future__ import annotations

import time
from typing import Protocol


class StoppingCriterion(Protocol):
    def __call__(self, best_cost: float) -> bool:
        """True when the search should stop."""
        ...


def remaining(stop: StoppingCriterion) -> float:
    """Seconds left before ``stop``'s clock runs out (inf where it has none)."""
    left = getattr(stop, "remaining", None)
    return left() if left is not None else float("inf")


def cut_short(stop: StoppingCriterion) -> bool:
    """Whether ``stop``'s last yes came from its time limit alone, with time left: another
    round would have overrun it (:class:`MaxRuntime`). A search whose work can stop at any
    step may spend that rest."""
    said = getattr(stop, "cut_short", None)
    return bool(said()) if said is not None else False


def count_work(stop: StoppingCriterion, steps: int) -> None:
    """Tell ``stop`` that the search did ``steps`` more units of work (criteria that
    count work, :class:`Coolings`, hear of it; the others ignore it)."""
    add = getattr(stop, "add_work", None)
    if add is not None:
        add(steps)


def progress(stop: StoppingCriterion) -> float:
    """How far the search is towards ``stop``, in [0, 1] (0 where it cannot tell).

    Annealing schedules read it, so they cool over whatever budget the caller set."""
    fraction = getattr(stop, "progress", None)
    return min(1.0, max(0.0, fraction())) if fraction is not None else 0.0


class MaxIterations:
    """Stop after exactly ``max_iterations`` colony iterations."""

    def __init__(self, max_iterations: int):
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
        self.max_iterations = max_iterations
        self._done = 0

    def __call__(self, best_cost: float) -> bool:
        self._done += 1
        return self._done >= self.max_iterations

    def progress(self) -> float:
        return self._done / self.max_iterations


class MaxRuntime:
    """Stop once ``seconds`` have passed since ``start`` (default: construction).

    The clock starts when the criterion is made, not on its first call: the colony
    asks only after its first iteration, which must count against the budget too. It
    also stops early when another round as long as the last one (the time since the
    previous call) would overrun the deadline by more than half that round.
    """

    def __init__(self, seconds: float, start: float | None = None):
        if seconds < 0:
            raise ValueError(f"seconds must be >= 0, got {seconds}")
        self.seconds = seconds
        self._last = time.perf_counter()
        self.start = self._last if start is None else start
        self._cut = False

    def remaining(self) -> float:
        return self.seconds - (time.perf_counter() - self.start)

    def progress(self) -> float:
        return (time.perf_counter() - self.start) / self.seconds if self.seconds > 0 else 1.0

    def __call__(self, best_cost: float) -> bool:
        now = time.perf_counter()
        round_time, self._last = now - self._last, now
        left = self.seconds - (now - self.start)
        self._cut = 0 < left < 0.5 * round_time
        return left <= 0 or self._cut

    def cut_short(self) -> bool:
        return self._cut


class NoImprovement:
    """Stop once the best cost has not improved for ``iterations`` iterations *and* for
    ``share`` of the time spent so far (PyVRP's ``NoImprovement``, with a clock).

    The second condition scales the patience with the instance: a search that found its
    last improvement at 40 ms stops at 80 ms (share 0.5), one still improving at 1 s goes
    on. ``min_seconds`` keeps tiny instances from stopping on their first few rounds.
    """

    def __init__(self, iterations: int, share: float, start: float | None = None, min_seconds: float = 0.0):
        if iterations < 1 or not 0.0 <= share:
            raise ValueError(f"need iterations >= 1 and share >= 0, got {iterations}, {share}")
        self.iterations = iterations
        self.share = share
        self.min_seconds = min_seconds
        self.start = time.perf_counter() if start is None else start
        self._best = float("inf")
        self._since = 0
        self._improved_at = self.start
        self.converged = False

    def __call__(self, best_cost: float) -> bool:
        now = time.perf_counter()
        if self._best == float("inf") or best_cost < self._best - 1e-12 * max(1.0, abs(self._best)):
            self._best, self._since, self._improved_at = best_cost, 0, now
            self.converged = False
            return False
        self._since += 1
        spent = now - self.start
        self.converged = (self._since >= self.iterations and now - self._improved_at >= self.share * spent
                          and spent >= self.min_seconds)
        return self.converged


class Coolings:
    """Stop once a cooling of the annealing no longer pays: the fleet colony's convergence.

    The search's work (ruin-and-recreate steps, told through :func:`count_work`) runs in
    coolings: the first of ``first`` steps, each later one ``growth`` times the last.
    Progress is the share of the current cooling done, so an annealing schedule that reads
    the criteria's progress (the largest of them) heats again at each cooling's start and
    is cold at its end, and where the clock's share is the larger the clock paces it: a
    cooling that cannot end before the time limit ends with it. After ``min_coolings``, a
    cooling that took less than ``tolerance`` (relative) off the best cost ends the search.

    One cooling of a fixed length ended 100-cargo fleets 0.3-1% above the same search run
    to its 2 s limit, and CVRPLIB X instances of 100-200 customers at 5-20% of a 5 s limit
    (bench/RESULTS.md): what one cooling reaches says little of what a longer one would,
    and a second cooling that finds nothing better says much more. Counting work, not time,
    makes the stop the same on any machine.
    """

    def __init__(self, first: int, growth: float = 2.0, tolerance: float = 1e-3, min_coolings: int = 2):
        if first < 1 or growth < 1.0 or tolerance < 0 or min_coolings < 1:
            raise ValueError(f"need first >= 1, growth >= 1, tolerance >= 0, min_coolings >= 1, got "
                             f"{first}, {growth}, {tolerance}, {min_coolings}")
        self.growth, self.tolerance, self.min_coolings = growth, tolerance, min_coolings
        self.done = 0
        self.coolings = 0  # finished
        self._from, self._length = 0, float(first)
        self._best_before: float | None = float("inf")
        self.converged = False

    def add_work(self, steps: int) -> None:
        self.done += steps

    def __call__(self, best_cost: float) -> bool:
        if self.converged:
            return True
        if self.done - self._from < self._length:
            if self._best_before is None:  # the first best under new costs: what the cooling improves on
                self._best_before = best_cost
            return False
        self.coolings += 1
        gain = 1.0 if self._best_before in (None, float("inf")) else \
            (self._best_before - best_cost) / max(abs(self._best_before), 1e-12)
        if self.coolings >= self.min_coolings and gain < self.tolerance:
            self.converged = True
            return True
        self._from, self._length = self.done, self._length * self.growth
        self._best_before = best_cost
        return False

    def first_progress(self) -> float:
        """How far the first cooling is (1 once it is done): what a search's phases follow."""
        return 1.0 if self.coolings else self.progress()

    def rebase(self) -> None:
        """The search's costs change (a new phase prices the legs anew): the current
        cooling's gain is measured from the first best under the new costs (and where that
        is its last, it does not end the search)."""
        self._best_before = None

    def progress(self) -> float:
        return min(1.0, (self.done - self._from) / self._length)


class Cancelled:
    """Stop as soon as ``event`` is set (a cancelled job); its progress is then 1, so the
    colonies also stop between the steps of an iteration."""

    def __init__(self, event):
        self.event = event

    def __call__(self, best_cost: float) -> bool:
        return self.event.is_set()

    def progress(self) -> float:
        return 1.0 if self.event.is_set() else 0.0


class MultipleCriteria:
    """Stop when any of the criteria says so."""

    def __init__(self, criteria: list[StoppingCriterion]):
        if not criteria:
            raise ValueError("MultipleCriteria needs at least one criterion")
        self.criteria = criteria
        self._said: list[bool] = []

    def __call__(self, best_cost: float) -> bool:
        # Ask every criterion, so iteration counters stay in step.
        self._said = [c(best_cost) for c in self.criteria]
        return any(self._said)

    def cut_short(self) -> bool:
        return any(cut_short(c) for c in self.criteria) and \
            not any(yes and not cut_short(c) for c, yes in zip(self.criteria, self._said))

    def progress(self) -> float:
        return max(progress(c) for c in self.criteria)

    def add_work(self, steps: int) -> None:
        for c in self.criteria:
            count_work(c, steps)

    def remaining(self) -> float:
        return min(remaining(c) for c in self.criteria)
