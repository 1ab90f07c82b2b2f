"""Plan jobs on a real PostgreSQL shared by two service processes."""

from __future__ import annotations

import signal
import time

import httpx
import pytest

from tests.conftest import tiny_request
from tests.pg import Cluster
from tests.servers import ServerProcess

pytestmark = pytest.mark.postgres

SECRETS_KEY = "kq0F3oK0lKbR7r3Xo2x5mN6b8cD9eF1gH2iJ3kL4mN0="  # a Fernet key the replicas share


@pytest.fixture(scope="module")
def cluster():
    c = Cluster()
    yield c
    c.stop()


class Replica(ServerProcess):
    """A service process on the shared database, with quick heartbeats."""

    def __init__(self, url: str, tmp, name: str):
        super().__init__({"NAHACO_JOB_STORE": url, "NAHACO_WARMUP": "false",
                          "NAHACO_MODEL_STORE": str(tmp / "no-models"), "NAHACO_JOB_HEARTBEAT_S": "0.5",
                          "NAHACO_JOB_STALLED_S": "3", "NAHACO_JOB_PROGRESS_S": "0.2",
                          "NAHACO_WEBHOOK_ALLOW": "127.0.0.1/32", "NAHACO_SECRETS_KEY": SECRETS_KEY},
                         log=tmp / f"{name}.log", ready_within=90)

    def get(self, job_id: str) -> dict:
        return httpx.get(f"{self.base}/v1/plan-jobs/{job_id}", timeout=10).json()

    def wait(self, job_id: str, until, seconds: float = 60) -> dict:
        deadline = time.time() + seconds
        while True:
            job = self.get(job_id)
            if until(job) or time.time() > deadline:
                return job
            time.sleep(0.1)



@pytest.fixture
def database(cluster):
    return cluster.fresh_database()


@pytest.fixture
def replicas(database, tmp_path):
    made = [Replica(database, tmp_path, "a"), Replica(database, tmp_path, "b")]
    yield made
    for r in made:
        r.close()


def _slow(ms: int) -> dict:
    body = tiny_request()
    body["solver"] = {"time_limit_ms": ms, "seed": 1, "stop_when_converged": False}
    return body


def _runs(database: str, job_id: str) -> tuple[str, int]:
    """(worker, attempts) of a job, read from the database itself."""
    import psycopg

    with psycopg.connect(database) as conn:
        return conn.execute("SELECT worker, attempts FROM nahaco_jobs WHERE id = %s", (job_id,)).fetchone()


def test_any_replica_answers_for_any_job(replicas):
    """A job submitted to one replica is read from the other, both ways; an
    Idempotency-Key used on one replica replays on the other."""
    a, b = replicas
    ids = [httpx.post(f"{r.base}/v1/plan-jobs", json=tiny_request(), timeout=10).json()["id"] for r in (a, b)]
    for job_id, other in zip(ids, (b, a)):
        job = other.wait(job_id, lambda j: j["status"] == "succeeded")
        assert job["status"] == "succeeded" and job["result"]["plan_id"] == job_id
    key = {"Idempotency-Key": "shared-key"}
    first = httpx.post(f"{a.base}/v1/plan-jobs", json=tiny_request(), headers=key, timeout=10)
    again = httpx.post(f"{b.base}/v1/plan-jobs", json=tiny_request(), headers=key, timeout=10)
    assert first.json() == again.json() and again.headers["Idempotent-Replayed"] == "true"


def test_a_job_whose_worker_died_is_finished_by_the_other(replicas, database):
    """The replica planning a job is killed (SIGKILL) mid-job: once its heartbeat is 3 s
    old the other replica takes the job up and finishes it."""
    a, b = replicas
    job_id = httpx.post(f"{a.base}/v1/plan-jobs", json=_slow(4000), timeout=10).json()["id"]
    assert a.wait(job_id, lambda j: j["progress"] is not None)["status"] == "running"
    worker, attempts = _runs(database, job_id)
    runner = next(r for r in replicas if f"-{r.proc.pid}-" in worker)
    survivor = b if runner is a else a
    runner.proc.send_signal(signal.SIGKILL)
    runner.proc.wait(timeout=10)
    done = survivor.wait(job_id, lambda j: j["status"] in ("succeeded", "failed"), seconds=60)
    assert done["status"] == "succeeded" and done["result"] is not None
    worker_after, attempts_after = _runs(database, job_id)
    assert f"-{survivor.proc.pid}-" in worker_after and attempts_after == attempts + 1


def test_a_paused_worker_that_resumes_writes_nothing(replicas, database):
    """The replica planning a job is paused (SIGSTOP) past its lease; the other takes the
    job up and ends it; the paused one, resumed, finds its lease gone: the job keeps the
    survivor's result, and its webhook went out once."""
    from tests.runtime.test_jobs import SECRET
    from tests.runtime.test_jobs_reliability import Receiver

    receiver = Receiver()
    a, b = replicas
    try:
        body = _slow(4000)
        body["callback"] = {"url": receiver.url, "secret": SECRET}
        job_id = httpx.post(f"{a.base}/v1/plan-jobs", json=body, timeout=10).json()["id"]
        assert a.wait(job_id, lambda j: j["progress"] is not None)["status"] == "running"
        worker, attempts = _runs(database, job_id)
        runner = next(r for r in replicas if f"-{r.proc.pid}-" in worker)
        survivor = b if runner is a else a
        runner.proc.send_signal(signal.SIGSTOP)
        try:
            done = survivor.wait(job_id, lambda j: j["status"] in ("succeeded", "failed"), seconds=60)
        finally:
            runner.proc.send_signal(signal.SIGCONT)
        assert done["status"] == "succeeded", done
        time.sleep(3.0)  # the resumed runner's plan ends past its deadline, and finds its lease gone
        after = survivor.get(job_id)
        assert after["result"] == done["result"] and after["finished"] == done["finished"], "rewritten after its end"
        worker_after, attempts_after = _runs(database, job_id)
        # The survivor took it over (on a loaded machine it may have had to take it twice).
        assert f"-{survivor.proc.pid}-" in worker_after and attempts_after > attempts, (worker_after, attempts_after)
        survivor.wait(job_id, lambda j: (j["webhook"] or {}).get("delivered"), seconds=20)
        ids = [headers["webhook-id"] for _, headers, _ in receiver.calls]
        assert ids == [f"msg_{job_id}_plan_job.succeeded"], ids
    finally:
        receiver.close()


def test_a_plan_kept_by_one_replica_is_the_baseline_on_the_other(replicas):
    a, b = replicas
    body = tiny_request(iterations=3, seed=2)
    body["agvs"] = [{"id": "a1"}, {"id": "a2"}]
    first = httpx.post(f"{a.base}/v1/plans", json=body, timeout=30).json()
    assert httpx.get(f"{b.base}/v1/plans/{first['plan_id']}", timeout=10).status_code == 200
    r = httpx.post(f"{b.base}/v1/plans", json={**body, "baseline": {"plan_id": first["plan_id"]}}, timeout=30)
    assert r.status_code == 200 and r.json()["changes"]["dropped"] == 0
