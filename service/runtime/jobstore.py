"""The durable job store: plan jobs and their state machine, the event log, the webhook
outbox, and idempotency keys.

One protocol, two backends chosen by ``NAHACO_JOB_STORE``: a SQLite file (stdlib
``sqlite3`` in WAL mode; one replica, which holds the file's lock) and PostgreSQL
(``psycopg``; several replicas share it, and the PostgreSQL job queue lives in the same
database). Both speak the same SQL, written once below with ``?`` placeholders; JSON
travels as text.

A job moves through :data:`TRANSITIONS` only, each move one conditional ``UPDATE``. A
worker holds a job under a :class:`Lease` (its name and the attempt number): every write
it makes is fenced by both, so a worker that lost the job (paused past its lease, then
resumed) writes nothing, and it renews the lease with heartbeats while it plans. A job
ends in one transaction with its last event and its webhook (the outbox): no end is seen
without its notification, nor sent twice under one id.
"""

from __future__ import annotations

import fcntl
import json
import os
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

Status = Literal["queued", "waiting", "running", "succeeded", "failed", "cancelled"]
ACTIVE: tuple[Status, ...] = ("queued", "waiting", "running")
FINISHED: tuple[Status, ...] = ("succeeded", "failed", "cancelled")
# queued: accepted, in the queue. waiting: a worker holds it and waits for a planning
# thread. running: planning. A held job goes back to the queue when its replica stops
# before it ends.
TRANSITIONS: dict[Status, tuple[Status, ...]] = {
    "queued": ("waiting", "cancelled", "failed"),
    "waiting": ("running", "queued", "waiting", "cancelled", "failed"),
    "running": ("succeeded", "failed", "cancelled", "queued", "waiting"),
}


def sources(to: Status) -> tuple[Status, ...]:
    """The states a job may move to ``to`` from."""
    return tuple(s for s, targets in TRANSITIONS.items() if to in targets)


JOB_FIELDS = ("id", "status", "created", "started", "finished", "request", "callback", "progress", "result",
              "error", "webhook", "cancel_requested", "attempts", "worker", "lease_until", "tenant", "size")
_JSON_FIELDS = {"request", "callback", "progress", "result", "error", "webhook"}
_OUTBOX_FIELDS = ("id", "job_id", "msg_id", "event_type", "url", "payload", "created", "next_at", "attempts",
                  "state", "lease_until", "lease_owner")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS nahaco_jobs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    created DOUBLE PRECISION NOT NULL,
    started DOUBLE PRECISION,
    finished DOUBLE PRECISION,
    request TEXT NOT NULL,
    callback TEXT,
    progress TEXT,
    result TEXT,
    error TEXT,
    webhook TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    attempts INTEGER NOT NULL DEFAULT 0,
    worker TEXT
);
CREATE INDEX IF NOT EXISTS nahaco_jobs_status ON nahaco_jobs (status, created);
CREATE TABLE IF NOT EXISTS nahaco_job_events (
    id {serial} PRIMARY KEY,
    job_id TEXT NOT NULL,
    at DOUBLE PRECISION NOT NULL,
    kind TEXT NOT NULL,
    data TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS nahaco_job_events_job ON nahaco_job_events (job_id, id);
CREATE TABLE IF NOT EXISTS nahaco_idempotency (
    key TEXT PRIMARY KEY,
    fingerprint TEXT NOT NULL,
    state TEXT NOT NULL,
    status INTEGER,
    response TEXT,
    created DOUBLE PRECISION NOT NULL,
    expires DOUBLE PRECISION NOT NULL
);
CREATE TABLE IF NOT EXISTS nahaco_webhooks (
    id {serial} PRIMARY KEY,
    job_id TEXT NOT NULL,
    msg_id TEXT NOT NULL UNIQUE,
    event_type TEXT NOT NULL,
    url TEXT NOT NULL,
    payload TEXT NOT NULL,
    created DOUBLE PRECISION NOT NULL,
    next_at DOUBLE PRECISION NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    state TEXT NOT NULL DEFAULT 'pending',
    lease_until DOUBLE PRECISION,
    lease_owner TEXT
);
CREATE INDEX IF NOT EXISTS nahaco_webhooks_due ON nahaco_webhooks (state, next_at);
CREATE TABLE IF NOT EXISTS nahaco_plans (
    id TEXT PRIMARY KEY,
    tenant TEXT,
    created DOUBLE PRECISION NOT NULL,
    plan TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS nahaco_plans_created ON nahaco_plans (created);
"""
# Columns added after the first release: a store made by it gains them at start.
_ADDED = {
    "nahaco_jobs": {"lease_until": "DOUBLE PRECISION", "tenant": "TEXT", "size": "INTEGER NOT NULL DEFAULT 0"},
    "nahaco_idempotency": {"lease_until": "DOUBLE PRECISION"},
}


@dataclass(frozen=True)
class Event:
    id: int
    job_id: str
    at: float
    kind: str
    data: dict


@dataclass(frozen=True)
class Lease:
    """A worker's hold on a job: its writes are fenced by both."""

    job_id: str
    worker: str
    attempt: int


@dataclass(frozen=True)
class KeyState:
    """What an Idempotency-Key says about a request: ``new`` (go ahead), ``replay`` (send
    the stored answer), ``pending`` (the first is still running) or ``mismatch`` (the key
    was used with another body)."""

    outcome: str
    status: int | None = None
    response: dict | None = None


@dataclass(frozen=True)
class Notice:
    """A webhook to send when a job ends: where, its event type, its body."""

    url: str
    event_type: str
    payload: str


class StoreLocked(RuntimeError):
    """Another process holds the SQLite job store."""


class JobStore(Protocol):
    def create(self, job: dict) -> None: ...
    def get(self, job_id: str, fields: tuple[str, ...] = JOB_FIELDS) -> dict | None: ...
    def update(self, job_id: str, **fields: Any) -> None: ...
    def claim_next(self, worker: str, lease_s: float) -> Lease | None: ...
    def take(self, job_id: str, worker: str, lease_s: float) -> Lease | None: ...
    def advance(self, lease: Lease, to: Status, lease_s: float | None = None, **fields: Any) -> bool: ...
    def heartbeat(self, lease: Lease, lease_s: float, event: tuple[str, dict] | None = None,
                  **fields: Any) -> bool: ...
    def end(self, job_id: str, to: Status, fields: dict, lease: Lease | None = None, expired_only: bool = False,
            notice: Callable[[dict], Notice | None] | None = None) -> bool: ...
    def held(self) -> list[tuple[str, str, int]]: ...
    def events_after(self, job_id: str, after: int) -> list[Event]: ...
    def begin_key(self, key: str, fingerprint: str, ttl: float, lease_s: float) -> KeyState: ...
    def renew_key(self, key: str, lease_s: float) -> None: ...
    def finish_key(self, key: str, status: int, response: dict) -> None: ...
    def drop_key(self, key: str) -> None: ...
    def due_deliveries(self, limit: int) -> list[dict]: ...
    def lease_delivery(self, delivery_id: int, owner: str, lease_s: float) -> bool: ...
    def record_delivery(self, delivery_id: int, owner: str, attempts: int, state: str, next_at: float) -> bool: ...
    def count(self, status: str | None = None) -> int: ...
    def count_active(self) -> int: ...
    def purge(self, finished_before: float) -> int: ...
    def keep_plan(self, plan_id: str, tenant: str | None, plan: dict) -> None: ...
    def kept_plan(self, plan_id: str) -> tuple[str | None, dict] | None: ...
    def purge_plans(self, before: float) -> int: ...
    def close(self) -> None: ...


class SqlStore:
    """The store over a DB-API connection; subclasses open it and name the dialect."""

    placeholder = "?"

    @contextmanager
    def _tx(self) -> Iterator[Any]:  # pragma: no cover - provided by the backends
        raise NotImplementedError

    def _columns(self, cur: Any, table: str) -> set[str]:  # pragma: no cover - provided by the backends
        raise NotImplementedError

    def _sql(self, text: str) -> str:
        return text.replace("?", self.placeholder)

    def _rows(self, sql: str, args: tuple = ()) -> list[tuple]:
        with self._tx() as cur:
            cur.execute(self._sql(sql), args)
            return cur.fetchall() if cur.description else []

    def _migrate(self, cur: Any) -> None:
        for table, columns in _ADDED.items():
            present = self._columns(cur, table)
            for name, kind in columns.items():
                if name not in present:
                    cur.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")

    @staticmethod
    def _decode(row: tuple, fields: tuple[str, ...] = JOB_FIELDS) -> dict:
        job = dict(zip(fields, row))
        for k in _JSON_FIELDS & job.keys():
            if job[k] is not None:
                job[k] = json.loads(job[k])
        if "cancel_requested" in job:
            job["cancel_requested"] = bool(job["cancel_requested"])
        return job

    @staticmethod
    def _encode(fields: dict) -> tuple[str, tuple]:
        unknown = set(fields) - set(JOB_FIELDS)
        if unknown:
            raise ValueError(f"no job fields {sorted(unknown)}")
        sets = ", ".join(f"{k} = ?" for k in fields)
        args = tuple(json.dumps(v) if k in _JSON_FIELDS and v is not None else
                     (int(v) if k == "cancel_requested" else v) for k, v in fields.items())
        return sets, args

    @staticmethod
    def _in(states: tuple[str, ...]) -> str:
        return "(" + ", ".join(f"'{s}'" for s in states) + ")"

    # ---------------------------------------------------------------- jobs

    def create(self, job: dict) -> None:
        values = tuple(json.dumps(job.get(k)) if k in _JSON_FIELDS and job.get(k) is not None else job.get(k)
                       for k in JOB_FIELDS)
        values = tuple(0 if k in ("cancel_requested", "attempts", "size") and v is None else v
                       for k, v in zip(JOB_FIELDS, values))
        with self._tx() as cur:
            cur.execute(self._sql(f"INSERT INTO nahaco_jobs ({', '.join(JOB_FIELDS)}) "
                                  f"VALUES ({', '.join('?' * len(JOB_FIELDS))})"), values)
            self._event(cur, job["id"], "status", {"status": job["status"]})

    def get(self, job_id: str, fields: tuple[str, ...] = JOB_FIELDS) -> dict | None:
        """The job, or only ``fields`` of it: the loops that poll a job read a flag, not its
        request and best plan (megabytes for a large one), four times a second."""
        unknown = set(fields) - set(JOB_FIELDS)
        if unknown:
            raise ValueError(f"no job fields {sorted(unknown)}")
        rows = self._rows(f"SELECT {', '.join(fields)} FROM nahaco_jobs WHERE id = ?", (job_id,))
        return self._decode(rows[0], fields) if rows else None

    def update(self, job_id: str, **fields: Any) -> None:
        """Unfenced fields a job's owner is not the only writer of (cancel_requested,
        webhook); never its status."""
        if "status" in fields:
            raise ValueError("a job's status changes by its transitions only")
        sets, args = self._encode(fields)
        self._rows(f"UPDATE nahaco_jobs SET {sets} WHERE id = ?", (*args, job_id))

    def _hold(self, cur: Any, job_id: str, worker: str, lease_s: float, condition: str, args: tuple) -> Lease | None:
        now = time.time()
        cur.execute(self._sql(f"UPDATE nahaco_jobs SET status = 'waiting', worker = ?, attempts = attempts + 1, "
                              f"lease_until = ? WHERE id = ? AND ({condition})"),
                    (worker, now + lease_s, job_id, *args))
        if cur.rowcount != 1:
            return None
        cur.execute(self._sql("SELECT attempts FROM nahaco_jobs WHERE id = ?"), (job_id,))
        attempt = int(cur.fetchone()[0])
        self._event(cur, job_id, "status", {"status": "waiting", "worker": worker, "attempt": attempt})
        return Lease(job_id, worker, attempt)

    def claim_next(self, worker: str, lease_s: float) -> Lease | None:
        """The oldest queued job, now held by ``worker`` (one replica's local queue)."""
        with self._tx() as cur:
            cur.execute(self._sql("SELECT id FROM nahaco_jobs WHERE status = 'queued' AND cancel_requested = 0 "
                                  "ORDER BY created LIMIT 1"))
            row = cur.fetchone()
            if row is None:
                return None
            return self._hold(cur, row[0], worker, lease_s, "status = 'queued'", ())

    def take(self, job_id: str, worker: str, lease_s: float) -> Lease | None:
        """Hold one job: a queued one, or one whose holder's lease ran out (it died, or is
        paused; it writes nothing more). None: it has ended or someone holds it."""
        with self._tx() as cur:
            return self._hold(cur, job_id, worker, lease_s,
                              "status = 'queued' OR (status IN ('waiting', 'running') AND lease_until < ?)",
                              (time.time(),))

    def _fence(self, lease: Lease) -> tuple[str, tuple]:
        return "id = ? AND worker = ? AND attempts = ?", (lease.job_id, lease.worker, lease.attempt)

    def advance(self, lease: Lease, to: Status, lease_s: float | None = None, **fields: Any) -> bool:
        """Move a held job to ``to`` (not an end: see :meth:`end`); False if the lease is lost."""
        assert to not in FINISHED, "a job ends by end()"
        if to == "queued":
            fields = {**fields, "worker": None, "lease_until": None}
        elif lease_s is not None:
            fields = {**fields, "lease_until": time.time() + lease_s}
        sets, args = self._encode({"status": to, **fields})
        where, fence = self._fence(lease)
        with self._tx() as cur:
            cur.execute(self._sql(f"UPDATE nahaco_jobs SET {sets} WHERE {where} AND status IN {self._in(sources(to))}"),
                        (*args, *fence))
            if cur.rowcount != 1:
                return False
            data = {"status": to} if to != "running" else {"status": to, "worker": lease.worker}
            self._event(cur, lease.job_id, "status", data)
            return True

    def heartbeat(self, lease: Lease, lease_s: float, event: tuple[str, dict] | None = None, **fields: Any) -> bool:
        """Renew the lease (and write progress fields, and an event, in the same
        transaction: a worker paused between the two writes nothing); False if the job is
        no longer ours."""
        sets, args = self._encode({"lease_until": time.time() + lease_s, **fields})
        where, fence = self._fence(lease)
        with self._tx() as cur:
            cur.execute(self._sql(f"UPDATE nahaco_jobs SET {sets} WHERE {where} AND status IN ('waiting', 'running')"),
                        (*args, *fence))
            if cur.rowcount != 1:
                return False
            if event is not None:
                self._event(cur, lease.job_id, *event)
            return True

    def end(self, job_id: str, to: Status, fields: dict, lease: Lease | None = None, expired_only: bool = False,
            notice: Callable[[dict], Notice | None] | None = None) -> bool:
        """End a job: with ``lease``, fenced by it; without, only a queued job or (with
        ``expired_only``) one whose holder's lease ran out. Its status event and its
        webhook (``notice`` of the ended job) are written in the same transaction."""
        assert to in FINISHED
        sets, args = self._encode({"status": to, "finished": time.time(), "lease_until": None, **fields})
        if lease is not None:
            where, fence = self._fence(lease)
            where += f" AND status IN {self._in(sources(to))}"
        elif expired_only:
            where, fence = "id = ? AND status IN ('waiting', 'running') AND lease_until < ?", (job_id, time.time())
        else:
            where, fence = "id = ? AND status = 'queued'", (job_id,)
        with self._tx() as cur:
            cur.execute(self._sql(f"UPDATE nahaco_jobs SET {sets} WHERE {where}"), (*args, *fence))
            if cur.rowcount != 1:
                return False
            self._event(cur, job_id, "status", {"status": to})
            if notice is not None:
                cur.execute(self._sql(f"SELECT {', '.join(JOB_FIELDS)} FROM nahaco_jobs WHERE id = ?"), (job_id,))
                note = notice(self._decode(cur.fetchone()))
                if note is not None:
                    now = time.time()
                    cur.execute(self._sql("INSERT INTO nahaco_webhooks (job_id, msg_id, event_type, url, payload, "
                                          "created, next_at) VALUES (?, ?, ?, ?, ?, ?, ?) "
                                          "ON CONFLICT (msg_id) DO NOTHING"),
                                (job_id, f"msg_{job_id}_{note.event_type}", note.event_type, note.url,
                                 note.payload, now, now))
            return True

    def held(self) -> list[tuple[str, str, int]]:
        """(id, worker, attempt) of every job a worker holds (waiting or running)."""
        return [(r[0], r[1], int(r[2])) for r in
                self._rows("SELECT id, worker, attempts FROM nahaco_jobs WHERE status IN ('waiting', 'running')")]

    def count(self, status: str | None = None) -> int:
        if status is None:
            return int(self._rows("SELECT COUNT(*) FROM nahaco_jobs")[0][0])
        return int(self._rows("SELECT COUNT(*) FROM nahaco_jobs WHERE status = ?", (status,))[0][0])

    def count_active(self) -> int:
        return int(self._rows(f"SELECT COUNT(*) FROM nahaco_jobs WHERE status IN {self._in(ACTIVE)}")[0][0])

    def purge(self, finished_before: float) -> int:
        """Delete jobs that ended before ``finished_before``, their events and webhooks
        (those still being delivered stay, and keep their job)."""
        with self._tx() as cur:
            old = (f"SELECT id FROM nahaco_jobs WHERE status IN {self._in(FINISHED)} AND finished < ? "
                   "AND id NOT IN (SELECT job_id FROM nahaco_webhooks WHERE state = 'pending')")
            cur.execute(self._sql(f"DELETE FROM nahaco_job_events WHERE job_id IN ({old})"), (finished_before,))
            cur.execute(self._sql(f"DELETE FROM nahaco_webhooks WHERE job_id IN ({old})"), (finished_before,))
            cur.execute(self._sql(f"DELETE FROM nahaco_jobs WHERE id IN ({old})"), (finished_before,))
            return int(cur.rowcount)

    # ---------------------------------------------------------------- kept plans

    def keep_plan(self, plan_id: str, tenant: str | None, plan: dict) -> None:
        """Keep a plan (its routes' stops and totals) for baselines and GET /v1/plans/{id}."""
        self._rows("INSERT INTO nahaco_plans (id, tenant, created, plan) VALUES (?, ?, ?, ?) "
                   "ON CONFLICT (id) DO NOTHING", (plan_id, tenant, time.time(), json.dumps(plan)))

    def kept_plan(self, plan_id: str) -> tuple[str | None, dict] | None:
        """(tenant, plan) of a kept plan, or of a job's plan (its id is the job's)."""
        rows = self._rows("SELECT tenant, plan FROM nahaco_plans WHERE id = ?", (plan_id,))
        if rows:
            return rows[0][0], json.loads(rows[0][1])
        job = self.get(plan_id)
        if job is None or job["result"] is None or job["status"] not in FINISHED:
            return None
        return job["tenant"], job["result"]

    def purge_plans(self, before: float) -> int:
        with self._tx() as cur:
            cur.execute(self._sql("DELETE FROM nahaco_plans WHERE created < ?"), (before,))
            return int(cur.rowcount)

    # ---------------------------------------------------------------- events

    def _event(self, cur: Any, job_id: str, kind: str, data: dict) -> int:
        cur.execute(self._sql("INSERT INTO nahaco_job_events (job_id, at, kind, data) VALUES (?, ?, ?, ?) "
                              "RETURNING id"), (job_id, time.time(), kind, json.dumps(data)))
        return int(cur.fetchone()[0])

    def events_after(self, job_id: str, after: int) -> list[Event]:
        rows = self._rows("SELECT id, job_id, at, kind, data FROM nahaco_job_events WHERE job_id = ? AND id > ? "
                          "ORDER BY id", (job_id, after))
        return [Event(int(r[0]), r[1], float(r[2]), r[3], json.loads(r[4])) for r in rows]

    # ---------------------------------------------------------------- webhook outbox

    def due_deliveries(self, limit: int) -> list[dict]:
        """Webhooks due now and held by no live lease, oldest first (not yet leased)."""
        now = time.time()
        rows = self._rows(f"SELECT {', '.join(_OUTBOX_FIELDS)} FROM nahaco_webhooks WHERE state = 'pending' "
                          "AND next_at <= ? AND (lease_until IS NULL OR lease_until < ?) ORDER BY next_at LIMIT ?",
                          (now, now, limit))
        return [dict(zip(_OUTBOX_FIELDS, r)) for r in rows]

    def lease_delivery(self, delivery_id: int, owner: str, lease_s: float) -> bool:
        now = time.time()
        with self._tx() as cur:
            cur.execute(self._sql("UPDATE nahaco_webhooks SET lease_until = ?, lease_owner = ? WHERE id = ? "
                                  "AND state = 'pending' AND (lease_until IS NULL OR lease_until < ?)"),
                        (now + lease_s, owner, delivery_id, now))
            return cur.rowcount == 1

    def record_delivery(self, delivery_id: int, owner: str, attempts: int, state: str, next_at: float) -> bool:
        with self._tx() as cur:
            cur.execute(self._sql("UPDATE nahaco_webhooks SET attempts = ?, state = ?, next_at = ?, lease_until = NULL, "
                                  "lease_owner = NULL WHERE id = ? AND lease_owner = ?"),
                        (attempts, state, next_at, delivery_id, owner))
            return cur.rowcount == 1

    # ---------------------------------------------------------------- idempotency keys

    def begin_key(self, key: str, fingerprint: str, ttl: float, lease_s: float) -> KeyState:
        """Claim ``key`` for a request; a pending claim whose lease ran out (its server
        died serving it) is taken over by the same request."""
        now = time.time()
        with self._tx() as cur:
            cur.execute(self._sql("DELETE FROM nahaco_idempotency WHERE expires < ?"), (now,))
            cur.execute(self._sql("INSERT INTO nahaco_idempotency (key, fingerprint, state, created, expires, "
                                  "lease_until) VALUES (?, ?, 'pending', ?, ?, ?) ON CONFLICT (key) DO NOTHING"),
                        (key, fingerprint, now, now + ttl, now + lease_s))
            if cur.rowcount == 1:
                return KeyState("new")
            cur.execute(self._sql("SELECT fingerprint, state, status, response, lease_until FROM nahaco_idempotency "
                                  "WHERE key = ?"), (key,))
            fp, state, status, response, lease_until = cur.fetchone()
            if fp != fingerprint:
                return KeyState("mismatch")
            if state == "pending":
                if lease_until is not None and lease_until < now:
                    cur.execute(self._sql("UPDATE nahaco_idempotency SET lease_until = ? WHERE key = ? "
                                          "AND state = 'pending' AND lease_until < ?"), (now + lease_s, key, now))
                    if cur.rowcount == 1:
                        return KeyState("new")
                return KeyState("pending")
        return KeyState("replay", int(status), json.loads(response))

    def renew_key(self, key: str, lease_s: float) -> None:
        self._rows("UPDATE nahaco_idempotency SET lease_until = ? WHERE key = ? AND state = 'pending'",
                   (time.time() + lease_s, key))

    def finish_key(self, key: str, status: int, response: dict) -> None:
        self._rows("UPDATE nahaco_idempotency SET state = 'done', status = ?, response = ?, lease_until = NULL "
                   "WHERE key = ?", (status, json.dumps(response), key))

    def drop_key(self, key: str) -> None:
        self._rows("DELETE FROM nahaco_idempotency WHERE key = ?", (key,))


class SqliteJobStore(SqlStore):
    """A SQLite file in WAL mode. Every statement of the process runs in a transaction
    under one lock (one writer at a time), so one connection serves every thread: a
    connection per thread bought no concurrency, and left a file descriptor behind for
    each of a job's short-lived threads. One process holds the file: a second replica on
    it would take the first's jobs for its own predecessor's."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lockfile = os.open(f"{self.path}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(self._lockfile, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._lockfile)
            raise StoreLocked(f"another process holds the job store {self.path}: a SQLite store serves one "
                              "replica (several share a PostgreSQL one)") from None
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, timeout=30, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA.format(serial="INTEGER"))
        with self._tx() as cur:
            self._migrate(cur)

    def _columns(self, cur: Any, table: str) -> set[str]:
        cur.execute(f"PRAGMA table_info({table})")
        return {r[1] for r in cur.fetchall()}

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Cursor]:
        with self._lock:
            cur = self._db.cursor()
            cur.execute("BEGIN IMMEDIATE")
            try:
                yield cur
                cur.execute("COMMIT")
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            finally:
                cur.close()

    def close(self) -> None:
        with self._lock:
            if self._lockfile >= 0:
                self._db.close()
                os.close(self._lockfile)  # releases the file
                self._lockfile = -1


class PostgresJobStore(SqlStore):
    """PostgreSQL through a psycopg connection pool; several replicas share one database."""

    placeholder = "%s"

    def __init__(self, conninfo: str, max_size: int = 8):
        from psycopg_pool import ConnectionPool

        self.conninfo = conninfo
        self.pool = ConnectionPool(conninfo, min_size=1, max_size=max_size, open=True, kwargs={"autocommit": False})
        with self._tx() as cur:
            cur.execute("SELECT pg_advisory_xact_lock(727272)")  # replicas starting at once
            cur.execute(_SCHEMA.format(serial="BIGSERIAL"))
            self._migrate(cur)

    def _columns(self, cur: Any, table: str) -> set[str]:
        cur.execute("SELECT column_name FROM information_schema.columns WHERE table_name = %s", (table,))
        return {r[0] for r in cur.fetchall()}

    @contextmanager
    def _tx(self) -> Iterator[Any]:
        with self.pool.connection() as conn:
            with conn.transaction():
                with conn.cursor() as cur:
                    yield cur

    def close(self) -> None:
        self.pool.close()


def open_store(url: str) -> JobStore:
    """``sqlite:///PATH`` or ``postgresql://...``."""
    if url.startswith("sqlite:///"):
        return SqliteJobStore(Path(url.removeprefix("sqlite:///")))
    if url.startswith(("postgresql://", "postgres://")):
        return PostgresJobStore(url)
    raise ValueError(f"NAHACO_JOB_STORE must be sqlite:///PATH or postgresql://..., got {url!r}")
