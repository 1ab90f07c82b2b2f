"""The running service: settings, store, planner, thread pool, metrics and readiness."""

from __future__ import annotations

import asyncio
import gc
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from service.config import Settings
from service.domain.schemas import PlanRequest, PlanResponse
from service.metrics import Metrics
from service.planning.planner import Planner
from service.store import ModelStore

log = logging.getLogger("service")

_WARMUP_REQUESTS = [
    # A tiny one-way-aisle warehouse (asymmetric costs) and a metric instance: between
    # them they compile every kernel, so no user request pays for the JIT.
    {
        "warehouse": {
            "nodes": [{"id": i, "x": i % 4, "y": i // 4, "z": 0} for i in range(12)],
            "edges": [{"source": i, "target": i + 1, "directed": i % 2 == 0, "traffic": 3}
                      for i in range(11)]
            + [{"source": i, "target": i + 4} for i in range(8)],
        },
        "depot": 0,
        "cargo": [{"id": f"c{i}", "node": i, "size": 1, "weight": 2} for i in range(1, 12)],
        "solver": {"iterations": 3, "seed": 1},
    },
    {
        "depot": {"x": 0, "y": 0},
        "metric": "euclidean",
        "cargo": [{"id": i, "x": (i * 37) % 11, "y": (i * 53) % 13} for i in range(1, 20)],
        "solver": {"iterations": 3, "seed": 1},
    },
    # A fleet on two levels (flows between routes) compiles the fleet kernels.
    {
        "warehouse": {
            "nodes": [{"id": i, "x": i % 6, "y": 0, "z": 4 * (i // 6)} for i in range(12)],
            "edges": [{"source": i, "target": i + 1, "traffic": 1} for i in range(11) if i != 5]
            + [{"source": 0, "target": 6, "capacity": 2}, {"source": 5, "target": 11, "directed": True}],
        },
        "depot": 0,
        "cargo": [{"id": f"c{i}", "node": i, "weight": 1 + i % 3} for i in range(1, 12)],
        "agvs": [{"id": k, "capacity": {"weight": 9, "items": 5}} for k in range(3)],
        "solver": {"iterations": 2, "seed": 1},
    },
]


class Service:
    """One instance of the service. Routes reach it through ``service.api.deps``."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.metrics = Metrics()
        self.store = ModelStore(settings.model_store, settings.model_name, settings.model_version)
        self.planner = Planner(settings, self.store)
        self.pool = ThreadPoolExecutor(settings.workers, thread_name_prefix="plan")
        self._warm = threading.Event()
        self._pending = 0
        self._lock = threading.Lock()

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Load the store now and warm the kernels in the background."""
        self.store.reload()
        self._publish_model()
        # Everything alive now (modules, torch, the model) lives as long as the process:
        # moving it out of the collector's reach keeps full collections, which a plan's
        # report of thousands of small objects triggers, from pausing the plan for 100 ms+.
        gc.freeze()
        if self.settings.warmup:
            threading.Thread(target=self._warmup, name="warmup", daemon=True).start()
        else:
            self._warm.set()

    def stop(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)

    def _warmup(self) -> None:
        t = time.perf_counter()
        try:
            for body in _WARMUP_REQUESTS:
                self.planner.plan(PlanRequest.model_validate(body))
                if self.store.default() is not None:
                    neural = {**body, "solver": {**body["solver"], "heuristic": "neural"}}
                    self.planner.plan(PlanRequest.model_validate(neural))
        except Exception:  # readiness stays false, and the log says why
            log.exception("warm-up failed; the service will not report ready")
            return
        self._warm.set()
        log.info("kernels warm after %.1f s", time.perf_counter() - t)

    def _publish_model(self) -> None:
        self.metrics.model_info.clear()
        model = self.store.default()
        if model is not None:
            self.metrics.model_info.labels(model.ref.name, str(model.ref.version)).set(1)

    def reload_models(self) -> dict:
        report = self.store.reload()
        self._publish_model()
        return report

    # ---------------------------------------------------------------- readiness

    def readiness(self) -> tuple[bool, dict]:
        """Ready once the kernels are warm and the default model is loaded, or the
        store is empty (expert-only mode, said in the body)."""
        model = self.store.default()
        expert_only = model is None and self.store.expert_only()
        body = {
            "kernels_warm": self._warm.is_set(),
            "model": model.ref.model_dump() if model is not None else None,
            "mode": "neural+expert" if model is not None else ("expert-only" if expert_only else "model-missing"),
        }
        if model is None:
            body["reason"] = self.store.empty_reason()
        return self._warm.is_set() and (model is not None or expert_only), body

    # ---------------------------------------------------------------- planning

    async def plan(self, request: PlanRequest) -> PlanResponse:
        """Plan on the thread pool, so the event loop keeps serving other requests."""
        with self._lock:
            self._pending += 1
            self.metrics.queue_depth.set(self._pending)
        t = time.perf_counter()
        try:
            loop = asyncio.get_running_loop()
            response = await loop.run_in_executor(self.pool, self.planner.plan, request)
        except Exception as exc:
            status = getattr(exc, "status", 500)
            self.metrics.requests.labels(str(status)).inc()
            raise
        finally:
            with self._lock:
                self._pending -= 1
                self.metrics.queue_depth.set(self._pending)
        m = self.metrics
        m.requests.labels("200").inc()
        m.latency.observe(time.perf_counter() - t)
        m.cost.observe(response.totals.cost)
        m.congestion.observe(response.totals.congestion)
        m.stops.observe(len(request.cargo))
        version = str(response.model.version) if response.model else "none"
        m.model_plans.labels(response.solver.heuristic, version).inc()
        return response
