"""Plan jobs on PostgreSQL: 100 jobs over 2 replicas, one replica killed mid-run.

    python -m bench.jobs                  # a throwaway PostgreSQL cluster (Debian's postgresql)
    python -m bench.jobs --jobs 100 --kill-after 3

Starts a PostgreSQL cluster and two `python -m service serve` replicas on it, submits
the jobs alternately to both (50-cargo warehouses, 400 ms each, convergence off), kills
one replica with SIGKILL after ``--kill-after`` seconds, and waits for every job through
the survivor. Then it reads the job store: every job must have succeeded (none lost),
and no job may have been run by two workers at once: a job that ran twice must have
started its second run after the kill, on the survivor.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path

import httpx

from service.instances import warehouse_request


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.jobs")
    parser.add_argument("--jobs", type=int, default=100)
    parser.add_argument("--kill-after", type=float, default=3.0)
    args = parser.parse_args(argv)

    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))
    import psycopg

    from tests.pg import Cluster
    from tests.runtime.test_jobs_postgres import Replica

    cluster = Cluster()
    database = cluster.fresh_database()
    tmp = Path(tempfile.mkdtemp(prefix="nahaco-bench-jobs-"))
    replicas = [Replica(database, tmp, "a"), Replica(database, tmp, "b")]
    try:
        body = warehouse_request(50, 3, levels=2, aisles=8, slots=20,
                                 solver={"time_limit_ms": 400, "seed": 1, "stop_when_converged": False})
        start = time.time()
        ids = []
        for k in range(args.jobs):
            r = replicas[k % 2]
            ids.append(httpx.post(f"{r.base}/v1/plan-jobs", json=body, timeout=30).json()["id"])
        submitted = time.time() - start
        time.sleep(max(0.0, args.kill_after - submitted))
        victim, survivor = replicas
        killed_at = time.time()
        victim.proc.send_signal(signal.SIGKILL)
        victim.proc.wait(timeout=10)
        deadline = time.time() + 600
        while time.time() < deadline:
            statuses = [survivor.get(i)["status"] for i in ids]
            if all(s in ("succeeded", "failed", "cancelled") for s in statuses):
                break
            time.sleep(1)
        finished = time.time() - start
        with psycopg.connect(database) as conn:
            jobs = conn.execute("SELECT id, status, attempts FROM nahaco_jobs").fetchall()
            runs = conn.execute("SELECT job_id, at, data FROM nahaco_job_events WHERE kind = 'status' "
                                "AND data LIKE '%\"running\"%' ORDER BY id").fetchall()
    finally:
        for r in replicas:
            r.close()
        cluster.stop()

    by_job: dict[str, list[tuple[float, str]]] = {}
    for job_id, at, data in runs:
        worker = data.split('"worker": "')[1].split('"')[0]
        by_job.setdefault(job_id, []).append((at, worker))
    statuses = {s: sum(1 for _, st, _ in jobs if st == s) for s in ("succeeded", "failed", "queued", "running")}
    twice = {j: r for j, r in by_job.items() if len(r) > 1}
    overlapping = [j for j, r in twice.items() if not all(at >= killed_at for at, _ in r[1:])]
    victim_worker = f"-{victim.proc.pid}-"
    print(f"\n{args.jobs} jobs on 2 replicas, one killed (SIGKILL) {killed_at - start:.1f} s after the first "
          f"submission; all submitted in {submitted:.1f} s, all ended after {finished:.1f} s\n")
    print("| jobs | succeeded | failed | lost (not ended) | run by the killed replica | run twice | "
          "second run before the kill |")
    print("|---|---|---|---|---|---|---|")
    lost = len(ids) - sum(1 for _, st, _ in jobs if st in ("succeeded", "failed", "cancelled"))
    on_victim = sum(1 for r in by_job.values() if any(victim_worker in w for _, w in r))
    print(f"| {len(jobs)} | {statuses['succeeded']} | {statuses['failed']} | {lost} | {on_victim} | "
          f"{len(twice)} | {len(overlapping)} |")
    ok = statuses["succeeded"] == args.jobs and lost == 0 and not overlapping
    print(f"\n{'PASS' if ok else 'FAIL'}: every job succeeded, none lost, none run twice at the same time")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
