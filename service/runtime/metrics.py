"""Prometheus metrics of one service instance (its own registry, so apps don't collide)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram


class Metrics:
    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter(
            "nahaco_plan_requests", "Plan requests by outcome", ["status"], registry=r
        )
        self.latency = Histogram(
            "nahaco_plan_latency_seconds", "Wall time of successful plans", registry=r,
            buckets=(0.05, 0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60),
        )
        self.cost = Histogram(
            "nahaco_plan_cost", "Total planned cost (Eq. 9)", registry=r,
            buckets=(1, 10, 100, 1e3, 1e4, 1e5, 1e6),
        )
        self.congestion = Histogram(
            "nahaco_plan_congestion", "Total planned congestion (Eq. 10)", registry=r,
            buckets=(0, 0.1, 1, 10, 100, 1e3, 1e4),
        )
        self.stops = Histogram(
            "nahaco_plan_stops", "Cargo stops per plan request", registry=r,
            buckets=(1, 10, 50, 100, 200, 500, 1000, 2000),
        )
        self.queue_depth = Gauge(
            "nahaco_pool_queue_depth", "Admitted plans waiting for a planning thread", registry=r
        )
        self.in_flight = Gauge(
            "nahaco_plans_in_flight", "Admitted plans, waiting or running", registry=r
        )
        self.rejections = Counter(
            "nahaco_plan_rejections", "Plans refused before they ran, by reason "
            "(overloaded, shutting_down, deadline_exceeded, too_large)", ["reason"], registry=r,
        )
        self.jobs = Counter(
            "nahaco_plan_jobs_finished", "Plan jobs finished, by status", ["status"], registry=r
        )
        self.queue_wait = Histogram(
            "nahaco_plan_queue_wait_seconds", "Time from a plan's arrival to its start on a planning thread",
            registry=r, buckets=(0.001, 0.005, 0.01, 0.05, 0.1, 0.25, 0.5, 1, 2, 5, 10),
        )
        self.overdue = Gauge(
            "nahaco_planning_threads_overdue", "Plans still running NAHACO_STALL_MARGIN_S past their deadline",
            registry=r,
        )
        self.model_info = Gauge(
            "nahaco_model_in_use", "1 for the default model version of each purpose (route, fleet)",
            ["name", "version", "purpose"], registry=r
        )
        self.model_plans = Counter(
            "nahaco_model_plans", "Plans made per heuristic and model version",
            ["heuristic", "version"], registry=r,
        )
