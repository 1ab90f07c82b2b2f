"""Bounded admission: capacity, refusals that predict the wait, Retry-After, draining."""

from __future__ import annotations

import time

import pytest

from service.domain.errors import Overloaded
from service.runtime.admission import Admission


def test_admits_workers_plus_queue_then_refuses():
    gate = Admission(workers=2, max_queue=1)
    now = time.perf_counter()
    tickets = [gate.admit(now, now + 60) for _ in range(2)] + [gate.admit(now, now + 600)]
    with pytest.raises(Overloaded) as err:
        gate.admit(now, now + 6000)
    assert err.value.code == "overloaded" and "places are taken" in err.value.message
    assert isinstance(err.value.retry_after, int) and err.value.retry_after >= 1
    gate.release(tickets[0])
    gate.admit(now, now + 6000)


def test_refuses_a_plan_that_would_wait_past_its_deadline():
    """Two workers busy until their deadlines 2 s out: a plan with 1 s left is refused at
    once, one with 5 s is queued."""
    gate = Admission(workers=2, max_queue=4)
    now = time.perf_counter()
    for _ in range(2):
        gate.start(gate.admit(now, now + 2.0))
    with pytest.raises(Overloaded) as err:
        gate.admit(now, now + 1.0)
    assert "less than 50% of its time limit" in err.value.message and err.value.retry_after == 2
    with pytest.raises(Overloaded):
        gate.admit(now, now + 3.0)  # would start with 1 s of its 3 left
    assert gate.admit(now, now + 5.0).queued and gate.queued == 1


def test_recent_service_times_shorten_the_prediction():
    """Plans that finished quickly before make a busy worker look free soon."""
    gate = Admission(workers=1, max_queue=2)
    for _ in range(3):
        t = gate.admit(time.perf_counter(), time.perf_counter() + 10)
        gate.start(t)
        gate.release(t)
    now = time.perf_counter()
    gate.start(gate.admit(now, now + 10))
    gate.admit(now, now + 1.0)  # typical plan ~0 s: it will start long before 1 s


def test_closed_admits_nothing():
    gate = Admission(workers=1, max_queue=1)
    gate.close()
    with pytest.raises(Overloaded) as err:
        gate.admit(time.perf_counter(), time.perf_counter() + 5)
    assert err.value.code == "shutting_down"
