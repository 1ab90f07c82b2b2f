"""Planning threads past their deadline: counted, reported, and never waited on for good.

Every plan on the pool runs under :meth:`Watchdog.watch` with its deadline. The planner
checks its clock between compiled steps and every compiled loop is bounded, so a plan
ends within milliseconds of its deadline; one that is still running ``margin_s`` after it
is *overdue*: a defect, which the watchdog makes visible (a metric, ``/readyz`` 503, a
log line) instead of letting it hold a thread in silence, and which shutdown does not
wait for past its grace period.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

log = logging.getLogger("service.watchdog")


@dataclass(frozen=True)
class Watched:
    thread: str
    plan_id: str | None
    deadline: float  # time.perf_counter() seconds


class Watchdog:
    def __init__(self, margin_s: float):
        self.margin_s = margin_s
        self._lock = threading.Lock()
        self._running: dict[int, Watched] = {}
        self._ids = itertools.count()
        self._reported: set[int] = set()

    @contextmanager
    def watch(self, deadline: float, plan_id: str | None = None) -> Iterator[None]:
        """Run a plan under watch: ``deadline`` in ``time.perf_counter()`` seconds."""
        key = next(self._ids)
        with self._lock:
            self._running[key] = Watched(threading.current_thread().name, plan_id, deadline)
        try:
            yield
        finally:
            with self._lock:
                self._running.pop(key, None)
                self._reported.discard(key)

    def overdue(self, now: float | None = None) -> list[Watched]:
        """Plans still running ``margin_s`` past their deadline (each logged once)."""
        now = time.perf_counter() if now is None else now
        with self._lock:
            late = {k: w for k, w in self._running.items() if now > w.deadline + self.margin_s}
            for k in late.keys() - self._reported:
                w = late[k]
                log.error("planning thread %s has run %.1f s past the deadline of plan %s", w.thread,
                          now - w.deadline, w.plan_id)
            self._reported |= late.keys()
        return list(late.values())

    def running(self) -> int:
        with self._lock:
            return len(self._running)

    def wait_idle(self) -> bool:
        """Wait for the watched plans to end, each no longer than its deadline plus the
        margin; whether they all did."""
        while True:
            with self._lock:
                if not self._running:
                    return True
                last = max(w.deadline for w in self._running.values()) + self.margin_s
            if time.perf_counter() > last:
                return False
            time.sleep(0.05)
