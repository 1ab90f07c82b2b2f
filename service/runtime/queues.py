"""Job queues: who hands a queued job to which worker. Chosen with the store
(:func:`open_queue`): a local queue for a SQLite store (one replica), procrastinate for a
PostgreSQL one (several replicas).

Either hands a job id to a ``runner`` (:meth:`service.runtime.jobs.Jobs.run`, which takes
the job under a lease before planning it) on a thread of its own, as many at once as
there are planning threads.

procrastinate hands each queued job to exactly one worker (``SELECT ... FOR UPDATE SKIP
LOCKED``), and every worker sends a heartbeat. Each replica runs a procrastinate worker
on an event loop of its own and checks every heartbeat interval for jobs whose worker has
been silent for ``job_stalled_s``: those are retried, so another replica takes them up,
once the silent worker's lease on the job has run out too.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

from service.config import Settings
from service.runtime.jobstore import JobStore, Lease

log = logging.getLogger("service.jobs")

QUEUE = "nahaco-plans"
Runner = Callable[[str, Lease | None], None]  # (job id, the lease if the queue took it already)


class Queue(Protocol):
    def start(self) -> None: ...
    def enqueue(self, job_id: str) -> None: ...
    def stop(self, grace: float) -> None: ...


def open_queue(settings: Settings, store: JobStore, worker: str, runner: Runner,
               free: Callable[[], bool]) -> Queue:
    """The queue that goes with the store; ``free``: whether a planning thread is free."""
    if settings.job_store_url.startswith("sqlite:"):
        return LocalQueue(settings, store, worker, runner, free)
    return ProcrastinateQueue(settings, worker, runner)


class LocalQueue:
    """One replica's queue over a SQLite store: takes the oldest queued job while a
    planning thread is free and runs it on a thread of its own."""

    def __init__(self, settings: Settings, store: JobStore, worker: str, runner: Runner, free: Callable[[], bool]):
        self.settings = settings
        self.store = store
        self.worker = worker
        self.runner = runner
        self.free = free
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._running: list[threading.Thread] = []
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="job-queue", daemon=True)
        self._thread.start()

    def enqueue(self, job_id: str) -> None:
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._running = [t for t in self._running if t.is_alive()]
            if len(self._running) < self.settings.workers and self.free():
                lease = self.store.claim_next(self.worker, self.settings.job_stalled_s)
                if lease is not None:
                    t = threading.Thread(target=self.runner, args=(lease.job_id, lease),
                                         name=f"job-{lease.job_id[:8]}")
                    t.start()
                    self._running.append(t)
                    continue
            self._wake.wait(0.2)
            self._wake.clear()

    def stop(self, grace: float) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        end = time.monotonic() + grace
        for t in self._running:
            t.join(timeout=max(0.0, end - time.monotonic()))


class ProcrastinateQueue:
    def __init__(self, settings: Settings, worker: str, runner: Runner):
        from procrastinate import App, PsycopgConnector

        self.settings = settings
        self.worker = worker
        self.conninfo = settings.job_store_url
        self.app = App(connector=PsycopgConnector(conninfo=self.conninfo))
        self.task = self.app.task(name="nahaco.plan_job", queue=QUEUE)(self._run)
        self.runner = runner
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failed: BaseException | None = None
        self._main: asyncio.Task | None = None

    def _run(self, job_id: str) -> None:
        """The task: plan the job (on procrastinate's thread for sync tasks)."""
        self.runner(job_id, None)

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="job-queue", daemon=True)
        self._thread.start()
        if not self._ready.wait(60):
            raise RuntimeError("the PostgreSQL job queue did not start within 60 s")
        if self._failed is not None:
            raise RuntimeError(f"the PostgreSQL job queue did not start: {self._failed}") from self._failed

    def _serve(self) -> None:
        self.loop = asyncio.new_event_loop()
        try:
            self.loop.run_until_complete(self._worker())
        except BaseException as exc:  # surfaced by start() when it happens before ready
            self._failed = exc
            self._ready.set()
        finally:
            self.loop.close()

    async def _worker(self) -> None:
        s = self.settings
        async with self.app.open_async():
            await asyncio.to_thread(self._create_schema)
            self._main = asyncio.current_task()
            watch = asyncio.create_task(self._retry_stalled(), name="retry-stalled")
            self._ready.set()
            try:
                await self.app.run_worker_async(
                    queues=[QUEUE], name=self.worker, concurrency=s.workers, install_signal_handlers=False,
                    update_heartbeat_interval=s.job_heartbeat_s, stalled_worker_timeout=s.job_stalled_s,
                    fetch_job_polling_interval=1.0, shutdown_graceful_timeout=s.max_time_limit_ms / 1000 + 5,
                )
            except asyncio.CancelledError:
                pass
            finally:
                watch.cancel()

    def _create_schema(self) -> None:
        """procrastinate's tables, once per database: in one transaction holding an advisory
        lock, so replicas starting together neither race nor wait on each other for long."""
        import psycopg

        with psycopg.connect(self.conninfo) as conn, conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(727273)")
            present = conn.execute("SELECT to_regclass('procrastinate_jobs') IS NOT NULL").fetchone()[0]
            if not present:
                conn.execute(self.app.schema_manager.get_schema())
                log.info("created procrastinate's schema")

    async def _retry_stalled(self) -> None:
        s = self.settings
        manager = self.app.job_manager
        while True:
            await asyncio.sleep(s.job_heartbeat_s)
            try:
                for job in await manager.get_stalled_jobs(queue=QUEUE, seconds_since_heartbeat=s.job_stalled_s):
                    log.warning("job %s's worker fell silent: retrying it", job.task_kwargs.get("job_id"))
                    await manager.retry_job(job)
            except Exception:  # the database may be briefly away; the next round tries again
                log.exception("checking for stalled jobs failed")

    def enqueue(self, job_id: str) -> None:
        assert self.loop is not None
        asyncio.run_coroutine_threadsafe(self.task.defer_async(job_id=job_id), self.loop).result(timeout=30)

    def stop(self, grace: float) -> None:
        """Stop fetching; the jobs planning here finish first (procrastinate's graceful stop)."""
        if self.loop is not None and self._main is not None and not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self._main.cancel)
        if self._thread is not None:
            self._thread.join(timeout=grace + 5)
