"""One contract for every job-store backend (issue 21): SQLite here, PostgreSQL on a
throwaway cluster (marked postgres). Transitions fenced by leases, ends with their
event and webhook in one step, leases on pending Idempotency-Keys, the outbox, retention."""

from __future__ import annotations

import time

import pytest

from service.runtime.jobstore import Lease, Notice, SqliteJobStore, StoreLocked, open_store


@pytest.fixture(scope="module")
def cluster():
    from tests.pg import Cluster

    c = Cluster()
    yield c
    c.stop()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = open_store(f"sqlite:///{tmp_path / 'jobs.sqlite3'}")
    else:
        s = open_store(request.getfixturevalue("cluster").fresh_database())
    yield s
    s.close()


def _job(store, job_id="j1") -> str:
    store.create({"id": job_id, "status": "queued", "created": time.time(), "request": {"cargo": []},
                  "callback": {"url": "https://hooks.example.com/h", "secret": None}})
    return job_id


def _notice(job: dict) -> Notice:
    return Notice(job["callback"]["url"], f"plan_job.{job['status']}", f'{{"id": "{job["id"]}"}}')


def _statuses(store, job_id) -> list[str]:
    return [e.data["status"] for e in store.events_after(job_id, 0) if e.kind == "status"]


def test_a_job_runs_through_its_states(store):
    job_id = _job(store)
    lease = store.claim_next("w1", 10)
    assert lease == Lease(job_id, "w1", 1) and store.get(job_id)["status"] == "waiting"
    assert store.claim_next("w2", 10) is None  # nothing else queued
    assert store.advance(lease, "running", 10, started=time.time())
    assert store.heartbeat(lease, 10, progress={"elapsed_ms": 1.0, "iterations": 1, "best_cost": 3.0})
    assert store.end(job_id, "succeeded", {"result": None}, lease=lease, notice=_notice)
    assert store.get(job_id)["status"] == "succeeded" and store.count_active() == 0
    assert _statuses(store, job_id) == ["queued", "waiting", "running", "succeeded"]
    (row,) = store.due_deliveries(10)
    assert (row["msg_id"], row["event_type"]) == (f"msg_{job_id}_plan_job.succeeded", "plan_job.succeeded")


def test_a_worker_that_lost_its_lease_writes_nothing(store):
    """A pauses past its lease; B takes the job; A's heartbeat, progress and end are refused;
    one end, one event, one webhook."""
    job_id = _job(store)
    a = store.take(job_id, "A", 0.2)
    assert store.advance(a, "running", 0.2)
    assert store.take(job_id, "B", 10) is None  # A's lease still runs
    time.sleep(0.3)
    b = store.take(job_id, "B", 10)
    assert b == Lease(job_id, "B", 2)
    assert not store.heartbeat(a, 10, event=("progress", {"attempt": 1}), progress=None)
    assert [e for e in store.events_after(job_id, 0) if e.kind == "progress"] == []  # nor its event
    assert not store.advance(a, "running", 10)
    assert not store.end(job_id, "succeeded", {"result": None}, lease=a, notice=_notice)
    assert store.advance(b, "running", 10)
    assert store.end(job_id, "succeeded", {"result": None}, lease=b, notice=_notice)
    assert not store.end(job_id, "failed", {}, lease=b, notice=_notice)  # ended once
    assert _statuses(store, job_id).count("succeeded") == 1 and len(store.due_deliveries(10)) == 1
    assert store.get(job_id)["worker"] == "B"


def test_cancel_ends_a_queued_job_or_one_whose_worker_is_gone(store):
    queued = _job(store, "q")
    assert store.end(queued, "cancelled", {}, notice=_notice)
    held = _job(store, "h")
    lease = store.take(held, "dead", 0.2)
    assert not store.end(held, "cancelled", {})  # not queued
    assert not store.end(held, "cancelled", {}, expired_only=True)  # its lease still runs
    time.sleep(0.3)
    assert store.end(held, "cancelled", {}, expired_only=True, notice=_notice)
    assert not store.heartbeat(lease, 10)
    assert [store.get(j)["status"] for j in (queued, held)] == ["cancelled", "cancelled"]


def test_transitions_outside_the_machine_are_refused(store):
    job_id = _job(store)
    lease = store.take(job_id, "w", 10)
    assert store.end(job_id, "failed", {}, lease=lease)
    assert not store.advance(lease, "running", 10)  # no way out of an end
    with pytest.raises(ValueError):
        store.update(job_id, status="queued")


def test_a_held_job_goes_back_to_the_queue(store):
    job_id = _job(store)
    lease = store.claim_next("w", 10)
    assert store.held() == [(job_id, "w", 1)]
    assert store.advance(lease, "queued")
    job = store.get(job_id)
    assert (job["status"], job["worker"], job["lease_until"]) == ("queued", None, None)
    assert store.claim_next("w2", 10) == Lease(job_id, "w2", 2)


def test_a_pending_idempotency_key_is_taken_over_once_its_lease_runs_out(store):
    assert store.begin_key("k", "fp", ttl=3600, lease_s=0.2).outcome == "new"
    assert store.begin_key("k", "fp", ttl=3600, lease_s=0.2).outcome == "pending"
    assert store.begin_key("k", "other", ttl=3600, lease_s=0.2).outcome == "mismatch"
    time.sleep(0.3)
    assert store.begin_key("k", "fp", ttl=3600, lease_s=10).outcome == "new"  # its server died
    assert store.begin_key("k", "fp", ttl=3600, lease_s=10).outcome == "pending"
    store.finish_key("k", 200, {"body": "{}", "headers": {}})
    state = store.begin_key("k", "fp", ttl=3600, lease_s=10)
    assert (state.outcome, state.status) == ("replay", 200)


def test_a_delivery_is_leased_to_one_sender_at_a_time(store):
    job_id = _job(store)
    store.end(job_id, "cancelled", {}, notice=_notice)
    (row,) = store.due_deliveries(10)
    assert store.lease_delivery(row["id"], "a", 0.2)
    assert not store.lease_delivery(row["id"], "b", 10) and store.due_deliveries(10) == []
    time.sleep(0.3)  # a died mid-attempt
    assert store.lease_delivery(row["id"], "b", 10)
    assert not store.record_delivery(row["id"], "a", 1, "delivered", time.time())
    assert store.record_delivery(row["id"], "b", 1, "delivered", time.time())
    assert store.due_deliveries(10) == []


def test_retention_deletes_old_finished_jobs_and_keeps_the_rest(store):
    old, recent, running = _job(store, "old"), _job(store, "recent"), _job(store, "running")
    store.end(old, "cancelled", {})
    store.take(running, "w", 10)
    time.sleep(0.05)
    cut = time.time()
    store.end(recent, "cancelled", {})
    assert store.purge(cut) == 1
    assert store.get(old) is None and store.events_after(old, 0) == []
    assert store.get(recent) is not None and store.get(running) is not None


def test_plans_are_kept_and_expire(store):
    store.keep_plan("p1", "east", {"routes": [], "totals": {}})
    store.keep_plan("p1", "west", {"routes": [1], "totals": {}})  # an id is kept once
    assert store.kept_plan("p1") == ("east", {"routes": [], "totals": {}})
    assert store.kept_plan("nope") is None
    assert store.purge_plans(time.time() + 1) == 1 and store.kept_plan("p1") is None


def test_a_sqlite_store_is_held_by_one_process(tmp_path):
    first = SqliteJobStore(tmp_path / "jobs.sqlite3")
    with pytest.raises(StoreLocked, match="another process holds"):
        SqliteJobStore(tmp_path / "jobs.sqlite3")
    first.close()
    SqliteJobStore(tmp_path / "jobs.sqlite3").close()
