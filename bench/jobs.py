"""Plan jobs on PostgreSQL under faults: a replica killed mid-run, a replica paused past
its leases, a replica killed while its webhooks are being delivered.

    python -m bench.jobs                  # a throwaway PostgreSQL cluster (Debian's postgresql)
    python -m bench.jobs --jobs 60 --only pause

Each scenario starts two `python -m service serve` replicas on a fresh database of one
PostgreSQL cluster (heartbeat 0.5 s, stalled and leases after 3 s), submits the jobs
(50-cargo warehouses, 400 ms each, convergence off), each with a callback to a receiver
on loopback, to one replica while the fault strikes the other (after 2 s, or once half
the jobs have ended for the crash), and waits for every job and every webhook through
the replica left. Then it reads the job store and the receiver:

- lost: jobs not ended; ended twice: jobs with two end events;
- stale writes: progress events written under an attempt older than one already
  running (a worker that lost its lease and wrote on) -- fencing makes them impossible;
- webhooks: event ids delivered, those never delivered, and those that arrived more
  than once (at-least-once: a receiver drops repeats by ``webhook-id``).
"""

from __future__ import annotations

import argparse
import base64
import json
import signal
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

from service.instances import warehouse_request

SECRET = "whsec_" + base64.b64encode(b"bench-jobs-webhook-secret-0123456").decode()


def _scenario(kind: str, jobs: int, database: str, tmp: Path) -> dict:
    import psycopg

    from tests.runtime.test_jobs_postgres import Replica
    from tests.runtime.test_jobs_reliability import Receiver

    # Crash during delivery: each answer takes 2 s, so deliveries are under way at the kill.
    receiver = Receiver(delay=2.0 if kind == "crash" else 0.0)
    replicas = [Replica(database, tmp, f"{kind}-a"), Replica(database, tmp, f"{kind}-b")]
    victim, survivor = replicas
    body = warehouse_request(50, 3, levels=2, aisles=8, slots=20,
                             solver={"time_limit_ms": 400, "seed": 1, "stop_when_converged": False})
    body["callback"] = {"url": receiver.url, "secret": SECRET}
    fault_at = None
    try:
        start = time.time()
        ids: list[str] = []
        # Submitted to the survivor while the fault strikes the other (both plan from the
        # shared queue): the fault finds jobs under way.
        submitter = threading.Thread(target=lambda: ids.extend(
            httpx.post(f"{survivor.base}/v1/plan-jobs", json=body, timeout=30).json()["id"] for _ in range(jobs)))
        submitter.start()
        if kind != "crash":
            time.sleep(2.0)
        else:
            submitter.join()
        if kind == "kill":
            fault_at = time.time()
            victim.proc.send_signal(signal.SIGKILL)
            victim.proc.wait(timeout=10)
        elif kind == "pause":
            time.sleep(1.0)
            fault_at = time.time()
            victim.proc.send_signal(signal.SIGSTOP)
            time.sleep(8.0)  # past the 3 s stall and lease: the other replica takes its jobs up
            victim.proc.send_signal(signal.SIGCONT)
        elif kind == "crash":
            while sum(survivor.get(i)["status"] == "succeeded" for i in ids) < jobs // 2:
                time.sleep(0.5)
            time.sleep(1.0)
            fault_at = time.time()
            victim.proc.send_signal(signal.SIGKILL)
            victim.proc.wait(timeout=10)
        submitter.join()
        deadline = time.time() + 600
        while time.time() < deadline:
            with psycopg.connect(database) as conn:
                active = conn.execute("SELECT COUNT(*) FROM nahaco_jobs WHERE status IN "
                                      "('queued', 'waiting', 'running')").fetchone()[0]
                pending = conn.execute("SELECT COUNT(*) FROM nahaco_webhooks WHERE state = 'pending'").fetchone()[0]
            if active == 0 and pending == 0:
                break
            time.sleep(1)
        ended = time.time() - start
        with psycopg.connect(database) as conn:
            rows = conn.execute("SELECT id, status FROM nahaco_jobs").fetchall()
            events = conn.execute("SELECT job_id, kind, data FROM nahaco_job_events ORDER BY id").fetchall()
            hooks = conn.execute("SELECT msg_id, state FROM nahaco_webhooks").fetchall()
    finally:
        for r in replicas:
            if r.proc.poll() is None:
                r.proc.send_signal(signal.SIGCONT)
            r.close()
        receiver.close()

    ends, stale, runs = Counter(), 0, Counter()
    newest: dict[str, int] = {}
    for job_id, kind_, raw in events:
        data = json.loads(raw)
        if kind_ == "status" and data["status"] in ("succeeded", "failed", "cancelled"):
            ends[job_id] += 1
        elif kind_ == "status" and data["status"] == "waiting":
            newest[job_id] = data["attempt"]
            runs[job_id] += 1
        elif kind_ == "progress" and data.get("attempt", newest.get(job_id)) < newest.get(job_id, 0):
            stale += 1
    arrived = Counter(headers["webhook-id"] for _, headers, _ in receiver.calls)
    status = Counter(s for _, s in rows)
    return {
        "scenario": kind, "jobs": len(rows), "succeeded": status["succeeded"],
        "lost": sum(1 for _, s in rows if s in ("queued", "waiting", "running")),
        "ended twice": sum(1 for n in ends.values() if n > 1), "taken over": sum(1 for n in runs.values() if n > 1),
        "stale writes": stale, "webhooks": len(hooks),
        "not delivered": sum(1 for m, _ in hooks if m not in arrived),
        "arrived twice": sum(1 for n in arrived.values() if n > 1),
        "fault at s": round(fault_at - start, 1) if fault_at else None, "all ended s": round(ended, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.jobs")
    parser.add_argument("--jobs", type=int, default=60)
    parser.add_argument("--only", choices=["kill", "pause", "crash"])
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from tests.pg import Cluster

    cluster = Cluster()
    rows = []
    try:
        for kind in [args.only] if args.only else ["kill", "pause", "crash"]:
            tmp = Path(tempfile.mkdtemp(prefix=f"nahaco-bench-jobs-{kind}-"))
            rows.append(_scenario(kind, args.jobs, cluster.fresh_database(), tmp))
    finally:
        cluster.stop()
    keys = list(rows[0])
    print("\n| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for row in rows:
        print("| " + " | ".join(str(row[k]) for k in keys) + " |")
    ok = all(r["succeeded"] == r["jobs"] and r["lost"] == r["ended twice"] == r["stale writes"] == 0
             and r["not delivered"] == 0 for r in rows)
    print(f"\n{'PASS' if ok else 'FAIL'}: every job succeeded once, none lost, no write from a lost lease, "
          "every webhook delivered (repeats carry their webhook-id)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
