"""The running service: settings, store, planner, admission, thread pool, metrics, readiness."""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from service.config import Settings
from service.domain.errors import DeadlineExceeded, Overloaded, ServiceError, TooLarge
from service.domain.schemas import PlanRequest, PlanResponse
from service.model.features import KINDS
from service.model.threads import single_threaded_kernels
from service.planning.planner import Planner, check_estimate, check_limits, deadline_of
from service.runtime import warmup
from service.runtime.admission import Admission, Ticket
from service.runtime.jobs import Executor, Jobs
from service.runtime.jobstore import open_store
from service.runtime.metrics import Metrics
from service.runtime.watchdog import Watchdog
from service.store import ModelStore

log = logging.getLogger("service")

# Planning threads run a little below the thread that serves HTTP: on a machine whose
# cores the plans fill, /healthz, admission and refusals still answer at once.
_PLAN_NICENESS = 5


def _lower_priority() -> None:
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), _PLAN_NICENESS)
    except (AttributeError, OSError):  # not Linux, or not permitted: plan at normal priority
        pass


def _planning_pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(workers, thread_name_prefix="plan", initializer=_lower_priority)

class Service:
    """One instance of the service. Routes reach it through ``service.api.deps``."""

    def __init__(self, settings: Settings):
        self.settings = settings
        single_threaded_kernels()  # the planning pool is the parallelism
        self.metrics = Metrics()
        self.watchdog = Watchdog(settings.stall_margin_s)
        self.metrics.overdue.set_function(lambda: len(self.watchdog.overdue()))
        self.store = ModelStore(settings.model_store, settings.model_name, settings.model_version)
        self.planner = Planner(settings, self.store)
        self.pool = _planning_pool(settings.workers)
        self.admission = self._admission()
        self._warm = threading.Event()
        self._draining = threading.Event()
        self._stopped = False
        self.jobs: Jobs | None = None  # opened at start: the job store may be a database

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Load the store now and warm the kernels in the background. A stopped service
        starts again with a fresh pool and queue (an app's lifespan may run twice); a
        started one is left as it is."""
        if self.jobs is not None and not self._stopped:
            return
        if self._stopped:
            self.pool = _planning_pool(self.settings.workers)
            self.admission = self._admission()
            self._draining.clear()
            self._stopped = False
        self.store.reload()
        self._publish_model()
        executor = Executor(self.settings, self.planner, self.pool, self.admission, self.metrics, self.watchdog)
        self.jobs = Jobs(executor, open_store(self.settings.job_store_url))
        self.jobs.start()
        # Everything alive now (modules, torch, the model) lives as long as the process:
        # moving it out of the collector's reach keeps full collections, which a plan's
        # report of thousands of small objects triggers, from pausing the plan for 100 ms+.
        gc.freeze()
        if self.settings.warmup:
            threading.Thread(target=self._warmup, name="warmup", daemon=True).start()
        else:
            self._warm.set()

    def _admission(self) -> Admission:
        s = self.settings
        return Admission(s.workers, s.max_queue, memory_mb=s.memory_budget_mb)

    def drain(self) -> None:
        """Graceful shutdown begins: not ready, nothing new admitted; plans in flight go on."""
        if not self._draining.is_set():
            log.info("draining: %d plans in flight finish, no new ones are admitted", self.admission.in_flight)
        self._draining.set()
        self.admission.close()

    def stop(self) -> bool:
        """Drain, let the plans in flight finish, close the job store. Waits for a plan no
        longer than its deadline plus the stall margin; returns False if some are still
        running then (overdue: the process should exit without waiting for them)."""
        self.drain()
        grace = self.settings.max_time_limit_ms / 1000.0 + self.settings.stall_margin_s
        if self.jobs is not None:
            self.jobs.stop(grace)  # its running jobs finish on the pool first
        self.pool.shutdown(wait=False, cancel_futures=True)
        idle = self.watchdog.wait_idle()
        if not idle:
            log.error("stopping with %d plans still running past their deadline", self.watchdog.running())
        self._stopped = True
        return idle

    def _warmup(self) -> None:
        t = time.perf_counter()
        try:
            warmup.compile_kernels(self.planner, neural=self.store.default() is not None)
        except Exception:  # readiness stays false, and the log says why
            log.exception("warm-up failed; the service will not report ready")
            return
        warmup.freeze_heap()
        self._warm.set()
        log.info("kernels warm after %.1f s", time.perf_counter() - t)

    def _publish_model(self) -> None:
        self.metrics.model_info.clear()
        for purpose in KINDS:
            model = self.store.default(purpose=purpose)
            if model is not None:
                self.metrics.model_info.labels(model.ref.name, str(model.ref.version), purpose).set(1)

    def reload_models(self) -> dict:
        report = self.store.reload()
        self._publish_model()
        return report

    # ---------------------------------------------------------------- readiness

    def readiness(self) -> tuple[bool, dict]:
        """Ready once the kernels are warm and the default model is loaded, or the
        store is empty (expert-only mode, said in the body); never while draining, nor while
        a planning thread is overdue (a defect: the body says how many)."""
        model = self.store.default()
        expert_only = model is None and self.store.expert_only()
        overdue = self.watchdog.overdue()
        body = {
            "kernels_warm": self._warm.is_set(),
            "draining": self._draining.is_set(),
            "model": model.ref.model_dump() if model is not None else None,
            "mode": "neural+expert" if model is not None else ("expert-only" if expert_only else "model-missing"),
        }
        if model is None:
            body["reason"] = self.store.empty_reason()
        if overdue:
            body["overdue_plans"] = len(overdue)
            body["reason"] = (f"{len(overdue)} planning threads have run over {self.settings.stall_margin_s:g} s "
                              "past their deadline")
        ready = (self._warm.is_set() and (model is not None or expert_only) and not self._draining.is_set()
                 and not overdue)
        return ready, body

    # ---------------------------------------------------------------- planning

    def check_room(self, arrival: float, time_limit_ms: int | None = None) -> None:
        """Refuse at once (Overloaded) what admission would refuse, before the request is
        parsed: when every place is taken, or, given the request's time limit, when the
        plans ahead would leave it too little of it."""
        try:
            if time_limit_ms is None:
                self.admission.check_room()
            else:
                self.admission.precheck(arrival, arrival + time_limit_ms / 1000.0)
        except Overloaded as exc:
            self.metrics.rejections.labels(exc.code).inc()
            raise

    async def plan(self, request: PlanRequest, arrival: float | None = None, tenant: str | None = None) -> PlanResponse:
        """Admit, queue and plan on the thread pool, so the event loop keeps serving.

        The time limit counts from ``arrival`` (default now): the queue wait is spent from
        it, and a plan whose deadline passes before a thread is free never starts.

        Raises
        ------
        ServiceError
            TooLarge before queueing, Overloaded when refused, DeadlineExceeded when the
            time limit ran out in the queue, or whatever the planner raises.
        """
        arrival = time.perf_counter() if arrival is None else arrival
        m = self.metrics
        try:
            check_limits(self.settings, request)  # before it takes a place in the queue
            cost = await asyncio.to_thread(check_estimate, self.settings, request)
            ticket = self.admission.admit(arrival, deadline_of(self.settings, request, arrival), cost.memory_mb)
        except (TooLarge, Overloaded) as exc:
            m.rejections.labels("too_large" if isinstance(exc, TooLarge) else exc.code).inc()
            raise
        self._gauges()
        try:
            work = self.pool.submit(self._run, request, ticket)
            waiting = asyncio.wrap_future(work)
            # A queued plan is answered at its deadline if it has not started by then; one
            # that got a free worker plans whatever its time limit (it may be tiny).
            timeout = ticket.deadline - time.perf_counter() if ticket.queued else None
            try:
                response = await asyncio.wait_for(asyncio.shield(waiting), timeout)
            except TimeoutError:
                if not work.cancel():  # already running: it ends by its own deadline
                    response = await waiting
                else:
                    raise self._expired(ticket) from None
        finally:
            self.admission.release(ticket)
            self._gauges()
        assert self.jobs is not None
        self.jobs.keep(response, tenant)  # a baseline for the next plan (written off this path)
        m.latency.observe(time.perf_counter() - arrival)
        m.cost.observe(response.totals.cost)
        m.congestion.observe(response.totals.congestion)
        m.stops.observe(len(request.cargo))
        version = str(response.model.version) if response.model else "none"
        m.model_plans.labels(response.solver.heuristic, version).inc()
        return response

    def _run(self, request: PlanRequest, ticket: Ticket) -> PlanResponse:
        """On a planning thread: start the plan unless its deadline passed in the queue."""
        self.admission.start(ticket)
        self._gauges()
        self.metrics.queue_wait.observe(ticket.started - ticket.arrival)
        if ticket.queued and ticket.started >= ticket.deadline:
            raise self._expired(ticket)
        with self.watchdog.watch(ticket.deadline):
            return self.planner.plan(request, start=ticket.arrival)

    def _expired(self, ticket: Ticket) -> DeadlineExceeded:
        self.metrics.rejections.labels("deadline_exceeded").inc()
        waited = time.perf_counter() - ticket.arrival
        return DeadlineExceeded(
            "deadline_exceeded", f"the time limit ran out after {waited:.2f} s waiting for a planning thread; "
            "the plan was not started", "solver.time_limit_ms",
        )

    def _gauges(self) -> None:
        self.metrics.in_flight.set(self.admission.in_flight)
        self.metrics.queue_depth.set(self.admission.queued)


__all__ = ["Service", "ServiceError"]
