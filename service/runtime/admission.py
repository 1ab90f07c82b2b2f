"""Bounded admission: at most ``workers + max_queue`` plans in the service at once.

Planning is CPU-bound, so a request beyond that is refused at once (TorchServe's
``job_queue_size``, Triton's ``max_queue_size``) rather than queued behind work it
cannot outlast; so is one whose time limit would run out before a worker is free. The
refusal says when to retry, from when the plans in the service are expected to finish.
"""

from __future__ import annotations

import heapq
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from service.domain.errors import Overloaded


@dataclass
class Ticket:
    """One admitted plan: when it arrived, when its time limit runs out, when it started."""

    arrival: float
    deadline: float
    memory_mb: float = 0.0  # the plan's estimated memory
    queued: bool = False  # admitted behind other plans (no worker was free)
    started: float | None = None
    id: int = field(default=0, compare=False)


class Admission:
    """Thread-safe gate in front of the planning pool.

    A plan that must queue is admitted only if it is expected to start with at least
    ``min_share`` of its time limit left: a plan started with a sliver of its budget
    would be answered late or poorly, and the client is better told at once."""

    def __init__(self, workers: int, max_queue: int, history: int = 32, min_share: float = 0.5,
                 memory_mb: float = float("inf")):
        if workers < 1 or max_queue < 0:
            raise ValueError(f"need workers >= 1 and max_queue >= 0, got {workers}, {max_queue}")
        self.workers = workers
        self.capacity = workers + max_queue
        self._lock = threading.RLock()
        self._tickets: dict[int, Ticket] = {}
        self._next = 0
        self._recent: deque[float] = deque(maxlen=history)  # seconds from start to finish
        self._open = True
        self.min_share = min_share
        self.memory_mb = memory_mb  # estimated memory of all plans in flight together

    @property
    def is_open(self) -> bool:
        return self._open

    @property
    def in_flight(self) -> int:
        return len(self._tickets)

    @property
    def queued(self) -> int:
        return sum(1 for t in list(self._tickets.values()) if t.started is None)

    def check_room(self) -> None:
        """Refuse at once, before a request is even read, when no place is free."""
        with self._lock:
            now = time.perf_counter()
            if not self._open:
                raise Overloaded("shutting_down", "the service is shutting down: no new plans", self._retry_after(now))
            if len(self._tickets) >= self.capacity:
                raise Overloaded(
                    "overloaded", f"all {self.capacity} planning places are taken", self._retry_after(now)
                )

    def admit(self, arrival: float, deadline: float, memory_mb: float = 0.0) -> Ticket:
        """A ticket for a plan arriving at ``arrival`` that must be done by ``deadline``.

        Raises
        ------
        Overloaded
            ``shutting_down`` once :meth:`close` was called; ``overloaded`` when every
            slot and queue place is taken, or when the plans ahead would leave this one
            less than ``min_share`` of its time limit.
        """
        with self._lock:
            queued = self._decide(arrival, deadline)
            held = sum(t.memory_mb for t in self._tickets.values())
            if held + memory_mb > self.memory_mb:
                raise Overloaded(
                    "overloaded", f"the plans in flight hold about {held:.0f} MB; this one needs {memory_mb:.0f} MB "
                    f"more, over the budget of {self.memory_mb:.0f} MB", self._retry_after(time.perf_counter()),
                )
            self._next += 1
            ticket = Ticket(arrival, deadline, memory_mb=memory_mb, queued=queued, id=self._next)
            self._tickets[ticket.id] = ticket
            return ticket

    def precheck(self, arrival: float, deadline: float) -> None:
        """Would :meth:`admit` refuse this plan now? Raises as it would, admits nothing."""
        with self._lock:
            self._decide(arrival, deadline)

    def _decide(self, arrival: float, deadline: float) -> bool:
        """Raise Overloaded, or say whether the plan will have to queue."""
        now = time.perf_counter()
        self.check_room()
        queued = len(self._tickets) >= self.workers  # no worker is free: it waits
        start = self._start_time(now)
        if queued and start > deadline - self.min_share * (deadline - arrival):
            raise Overloaded(
                "overloaded", f"the plans ahead would keep this one waiting {start - now:.2f} s, leaving it "
                f"less than {self.min_share:.0%} of its time limit", self._retry_after(now),
            )
        return queued

    def start(self, ticket: Ticket) -> None:
        with self._lock:
            ticket.started = time.perf_counter()

    def release(self, ticket: Ticket) -> None:
        with self._lock:
            self._tickets.pop(ticket.id, None)
            if ticket.started is not None:
                self._recent.append(time.perf_counter() - ticket.started)

    def close(self) -> None:
        """Admit nothing more (graceful shutdown); plans already in keep going."""
        with self._lock:
            self._open = False

    # ---------------------------------------------------------------- estimates

    def _service_time(self) -> float | None:
        return sum(self._recent) / len(self._recent) if self._recent else None

    def _expected_finish(self, ticket: Ticket, start: float) -> float:
        typical = self._service_time()
        return ticket.deadline if typical is None else min(ticket.deadline, start + typical)

    def _start_time(self, now: float) -> float:
        """When a plan admitted now would get a worker: simulate the FIFO queue, each
        plan ending by its deadline or after the recent typical service time."""
        running = [self._expected_finish(t, t.started) for t in self._tickets.values() if t.started is not None]
        queued = sorted((t for t in self._tickets.values() if t.started is None), key=lambda t: t.id)
        slots = [now] * max(0, self.workers - len(running)) + running
        if not slots:
            return now
        heapq.heapify(slots)
        for t in queued:
            begin = max(now, heapq.heappop(slots))
            heapq.heappush(slots, self._expected_finish(t, begin))
        return max(now, slots[0]) if slots else now

    def _retry_after(self, now: float) -> int:
        """Whole seconds until a place is likely free (at least 1)."""
        if not self._tickets:
            return 1
        finishes = sorted(self._expected_finish(t, t.started if t.started is not None else now)
                          for t in self._tickets.values())
        return max(1, math.ceil(finishes[0] - now))
