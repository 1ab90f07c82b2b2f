"""`python -m tests.stalling_service serve`: the service with a planner that never returns,
the stand-in for a defect that holds a planning thread (tests/runtime/test_watchdog.py)."""

from __future__ import annotations

import threading

from service.__main__ import main
from service.planning.planner import Planner


def _never(self, *args, **kwargs):
    threading.Event().wait()


if __name__ == "__main__":
    Planner.plan = _never
    raise SystemExit(main())
