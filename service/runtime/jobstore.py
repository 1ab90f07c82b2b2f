"""The durable job store: plan jobs, their event log, and idempotency keys.

One protocol, two backends chosen by ``NAHACO_JOB_STORE``: a SQLite file (stdlib
``sqlite3`` in WAL mode; one replica) and PostgreSQL (``psycopg``; several replicas share
it, and the PostgreSQL job queue lives in the same database). Both speak the same SQL,
written once below with ``?`` placeholders; JSON travels as text.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

JOB_FIELDS = ("id", "status", "created", "started", "finished", "request", "callback", "progress", "result",
              "error", "webhook", "cancel_requested", "attempts", "worker")
_JSON_FIELDS = {"request", "callback", "progress", "result", "error", "webhook"}
FINISHED = ("succeeded", "failed", "cancelled")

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
"""


@dataclass(frozen=True)
class Event:
    id: int
    job_id: str
    at: float
    kind: str
    data: dict


@dataclass(frozen=True)
class KeyState:
    """What an Idempotency-Key says about a request: ``new`` (go ahead), ``replay`` (send
    the stored answer), ``pending`` (the first is still running) or ``mismatch`` (the key
    was used with another body)."""

    outcome: str
    status: int | None = None
    response: dict | None = None


class JobStore(Protocol):
    def create(self, job: dict) -> None: ...
    def get(self, job_id: str) -> dict | None: ...
    def update(self, job_id: str, **fields: Any) -> None: ...
    def claim(self, worker: str) -> dict | None: ...
    def requeue_running(self, max_attempts: int) -> tuple[list[str], list[str]]: ...
    def add_event(self, job_id: str, kind: str, data: dict) -> int: ...
    def events_after(self, job_id: str, after: int) -> list[Event]: ...
    def begin_key(self, key: str, fingerprint: str, ttl: float) -> KeyState: ...
    def finish_key(self, key: str, status: int, response: dict) -> None: ...
    def drop_key(self, key: str) -> None: ...
    def count(self, status: str | None = None) -> int: ...
    def close(self) -> None: ...


class SqlStore:
    """The store over a DB-API connection; subclasses open it and name the dialect."""

    placeholder = "?"
    serial = "INTEGER"

    def _conn(self):  # pragma: no cover - provided by the backends
        raise NotImplementedError

    @contextmanager
    def _tx(self) -> Iterator[Any]:
        raise NotImplementedError

    def _sql(self, text: str) -> str:
        return text.replace("?", self.placeholder)

    def _rows(self, sql: str, args: tuple = ()) -> list[tuple]:
        with self._tx() as cur:
            cur.execute(self._sql(sql), args)
            return cur.fetchall() if cur.description else []

    @staticmethod
    def _decode(row: tuple) -> dict:
        job = dict(zip(JOB_FIELDS, row))
        for k in _JSON_FIELDS:
            if job[k] is not None:
                job[k] = json.loads(job[k])
        job["cancel_requested"] = bool(job["cancel_requested"])
        return job

    # ---------------------------------------------------------------- jobs

    def create(self, job: dict) -> None:
        values = tuple(json.dumps(job.get(k)) if k in _JSON_FIELDS and job.get(k) is not None else job.get(k)
                       for k in JOB_FIELDS)
        values = tuple(0 if k in ("cancel_requested", "attempts") and v is None else v
                       for k, v in zip(JOB_FIELDS, values))
        self._rows(f"INSERT INTO nahaco_jobs ({', '.join(JOB_FIELDS)}) VALUES ({', '.join('?' * len(JOB_FIELDS))})",
                   values)

    def get(self, job_id: str) -> dict | None:
        rows = self._rows(f"SELECT {', '.join(JOB_FIELDS)} FROM nahaco_jobs WHERE id = ?", (job_id,))
        return self._decode(rows[0]) if rows else None

    def update(self, job_id: str, **fields: Any) -> None:
        unknown = set(fields) - set(JOB_FIELDS)
        if unknown:
            raise ValueError(f"no job fields {sorted(unknown)}")
        sets = ", ".join(f"{k} = ?" for k in fields)
        args = tuple(json.dumps(v) if k in _JSON_FIELDS and v is not None else
                     (int(v) if k == "cancel_requested" else v) for k, v in fields.items())
        self._rows(f"UPDATE nahaco_jobs SET {sets} WHERE id = ?", (*args, job_id))

    def claim(self, worker: str) -> dict | None:
        """The oldest queued job, now running on ``worker`` (one replica's local queue)."""
        with self._tx() as cur:
            cur.execute(self._sql("SELECT id FROM nahaco_jobs WHERE status = 'queued' ORDER BY created LIMIT 1"))
            row = cur.fetchone()
            if row is None:
                return None
            cur.execute(self._sql("UPDATE nahaco_jobs SET status = 'running', started = ?, worker = ?, "
                                  "attempts = attempts + 1 WHERE id = ? AND status = 'queued'"),
                        (time.time(), worker, row[0]))
            if cur.rowcount != 1:
                return None
        return self.get(row[0])

    def requeue_running(self, max_attempts: int) -> tuple[list[str], list[str]]:
        """At start (one replica): jobs left running by a stopped process go back to the
        queue, or fail as interrupted once they have had ``max_attempts``."""
        rows = self._rows("SELECT id, attempts FROM nahaco_jobs WHERE status = 'running'")
        again, failed = [], []
        for job_id, attempts in rows:
            if attempts >= max_attempts:
                self.update(job_id, status="failed", finished=time.time(), error={
                    "code": "interrupted", "message": f"the service stopped while planning, {attempts} times",
                    "field": None})
                failed.append(job_id)
            else:
                self.update(job_id, status="queued")
                again.append(job_id)
        return again, failed

    def count(self, status: str | None = None) -> int:
        if status is None:
            return int(self._rows("SELECT COUNT(*) FROM nahaco_jobs")[0][0])
        return int(self._rows("SELECT COUNT(*) FROM nahaco_jobs WHERE status = ?", (status,))[0][0])

    # ---------------------------------------------------------------- events

    def add_event(self, job_id: str, kind: str, data: dict) -> int:
        with self._tx() as cur:
            cur.execute(self._sql("INSERT INTO nahaco_job_events (job_id, at, kind, data) VALUES (?, ?, ?, ?) "
                                  "RETURNING id"), (job_id, time.time(), kind, json.dumps(data)))
            return int(cur.fetchone()[0])

    def events_after(self, job_id: str, after: int) -> list[Event]:
        rows = self._rows("SELECT id, job_id, at, kind, data FROM nahaco_job_events WHERE job_id = ? AND id > ? "
                          "ORDER BY id", (job_id, after))
        return [Event(int(r[0]), r[1], float(r[2]), r[3], json.loads(r[4])) for r in rows]

    # ---------------------------------------------------------------- idempotency keys

    def begin_key(self, key: str, fingerprint: str, ttl: float) -> KeyState:
        now = time.time()
        with self._tx() as cur:
            cur.execute(self._sql("DELETE FROM nahaco_idempotency WHERE expires < ?"), (now,))
            cur.execute(self._sql("INSERT INTO nahaco_idempotency (key, fingerprint, state, created, expires) "
                                  "VALUES (?, ?, 'pending', ?, ?) ON CONFLICT (key) DO NOTHING"),
                        (key, fingerprint, now, now + ttl))
            if cur.rowcount == 1:
                return KeyState("new")
            cur.execute(self._sql("SELECT fingerprint, state, status, response FROM nahaco_idempotency WHERE key = ?"),
                        (key,))
            fp, state, status, response = cur.fetchone()
        if fp != fingerprint:
            return KeyState("mismatch")
        if state == "pending":
            return KeyState("pending")
        return KeyState("replay", int(status), json.loads(response))

    def finish_key(self, key: str, status: int, response: dict) -> None:
        self._rows("UPDATE nahaco_idempotency SET state = 'done', status = ?, response = ? WHERE key = ?",
                   (status, json.dumps(response), key))

    def drop_key(self, key: str) -> None:
        self._rows("DELETE FROM nahaco_idempotency WHERE key = ?", (key,))


class SqliteJobStore(SqlStore):
    """A SQLite file in WAL mode: readers never wait for the writer; one connection per
    thread (sqlite3 connections do not cross threads)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._lock = threading.Lock()  # one writer at a time within the process
        conn = self._conn()
        conn.execute("PRAGMA journal_mode=WAL")
        conn.executescript(_SCHEMA.format(serial="INTEGER"))
        conn.commit()

    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30, isolation_level=None)
            conn.execute("PRAGMA synchronous=NORMAL")
            self._local.conn = conn
        return conn

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Cursor]:
        conn = self._conn()
        with self._lock:
            cur = conn.cursor()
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
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None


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
