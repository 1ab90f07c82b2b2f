"""The job queue of several replicas on one PostgreSQL: procrastinate.

procrastinate hands each queued job to exactly one worker (``SELECT ... FOR UPDATE SKIP
LOCKED``), and every worker sends a heartbeat. Each replica runs a procrastinate worker
(as many jobs at once as it has planning threads) on an event loop of its own, and
checks every heartbeat interval for jobs whose worker has been silent for
``job_stalled_s``: those are retried, so another replica takes them up. The job records
and idempotency keys live in the same database (:class:`PostgresJobStore`).
"""

from __future__ import annotations

import asyncio
import logging
import threading
from typing import TYPE_CHECKING

from procrastinate import App, PsycopgConnector

if TYPE_CHECKING:
    from service.runtime.jobs import Jobs

log = logging.getLogger("service.jobs")

QUEUE = "nahaco-plans"


class ProcrastinateQueue:
    def __init__(self, jobs: Jobs, conninfo: str):
        self.jobs = jobs
        self.conninfo = conninfo
        self.app = App(connector=PsycopgConnector(conninfo=conninfo))
        self.task = self.app.task(name="nahaco.plan_job", queue=QUEUE)(self._run)
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failed: BaseException | None = None
        self._main: asyncio.Task | None = None

    def _run(self, job_id: str) -> None:
        """The task: plan the job (on procrastinate's thread for sync tasks)."""
        self.jobs.run(job_id)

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
        s = self.jobs.settings
        async with self.app.open_async():
            await self._schema()
            self._main = asyncio.current_task()
            watch = asyncio.create_task(self._retry_stalled(), name="retry-stalled")
            self._ready.set()
            try:
                await self.app.run_worker_async(
                    queues=[QUEUE], name=self.jobs.worker, concurrency=s.workers, install_signal_handlers=False,
                    update_heartbeat_interval=s.job_heartbeat_s, stalled_worker_timeout=s.job_stalled_s,
                    fetch_job_polling_interval=1.0, shutdown_graceful_timeout=s.max_time_limit_ms / 1000 + 5,
                )
            except asyncio.CancelledError:
                pass
            finally:
                watch.cancel()

    async def _schema(self) -> None:
        await asyncio.to_thread(self._create_schema)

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
        s = self.jobs.settings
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
