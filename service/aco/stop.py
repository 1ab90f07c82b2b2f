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


def count_work(stop: StoppingCriterion, steps: int) -> None:
    """Tell ``stop`` that the search did ``steps`` more units of work (criteria that
    count work, :class:`MaxWork`, hear of it; the others ignore it)."""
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

    def remaining(self) -> float:
        return self.seconds - (time.perf_counter() - self.start)

    def progress(self) -> float:
        return (time.perf_counter() - self.start) / self.seconds if self.seconds > 0 else 1.0

    def __call__(self, best_cost: float) -> bool:
        now = time.perf_counter()
        round_time, self._last = now - self._last, now
        left = self.seconds - (now - self.start)
        return left <= 0 or left < 0.5 * round_time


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


class MaxWork:
    """Stop once the search has done ``steps`` units of work (the fleet colony counts its
    ruin-and-recreate steps), told through :func:`count_work`.

    Its progress is the share done, so an annealing schedule that reads the criteria's
    progress (the largest of them) cools over whichever runs out first, the clock or the
    work: a search whose work horizon is shorter than its time limit finishes a whole
    cooling and stops, converged, and one whose limit is shorter cools over the limit as
    before. Counting work, not time, makes the stop the same on any machine.
    """

    def __init__(self, steps: int):
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.steps = steps
        self.done = 0

    def add_work(self, steps: int) -> None:
        self.done += steps

    @property
    def converged(self) -> bool:
        return self.done >= self.steps

    def __call__(self, best_cost: float) -> bool:
        return self.converged

    def progress(self) -> float:
        return self.done / self.steps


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

    def __call__(self, best_cost: float) -> bool:
        # Ask every criterion, so iteration counters stay in step.
        return any([c(best_cost) for c in self.criteria])

    def progress(self) -> float:
        return max(progress(c) for c in self.criteria)

    def add_work(self, steps: int) -> None:
        for c in self.criteria:
            count_work(c, steps)

    def remaining(self) -> float:
        return min(remaining(c) for c in self.criteria)
