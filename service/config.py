"""The one settings object: every tunable a deployment may change lives here."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

_REPO_STORE = Path(__file__).resolve().parent.parent / "model_store"


class Settings(BaseSettings):
    """Service configuration, read from ``NAHACO_*`` environment variables."""

    model_config = SettingsConfigDict(env_prefix="NAHACO_", extra="ignore")

    # Model store.
    model_store: Path = Field(_REPO_STORE, description="Folder of <name>/<version>/ models")
    model_name: str = Field("nahaco", description="Model served by default")
    model_version: int | None = Field(None, description="Pin the default version (else newest)")
    admin_token: str | None = Field(None, description="Enables model management writes")
    api_keys: str | None = Field(None, description="Comma-separated tenant:key pairs; set, every plan and job "
                                 "request needs 'Authorization: Bearer <key>', and a tenant sees only its own jobs "
                                 "and Idempotency-Keys")

    @property
    def tenants(self) -> dict[str, str]:
        """key -> tenant, from api_keys."""
        out: dict[str, str] = {}
        for pair in (self.api_keys or "").split(","):
            if pair.strip():
                tenant, _, key = pair.strip().partition(":")
                out[key.strip()] = tenant.strip()
        return out

    # Request limits (413 beyond them).
    max_body_bytes: int = Field(20_000_000, gt=0)
    max_nodes: int = Field(50_000, gt=0)
    max_edges: int = Field(200_000, gt=0)
    max_cargo: int = Field(2_000, gt=0)
    max_agvs: int = Field(500, gt=0)
    max_plan_memory_mb: float = Field(
        1024, gt=0, description="Largest estimated memory of one plan; a larger request is refused (413) at once"
    )
    memory_budget_mb: float = Field(
        2048, gt=0, description="Estimated memory of all plans in flight together; beyond it admission waits (503)"
    )

    # Solver defaults and bounds.
    default_time_limit_ms: int = Field(2_000, gt=0)
    max_time_limit_ms: int = Field(60_000, gt=0)
    max_iterations: int = Field(100_000, gt=0)
    max_ants: int = Field(1_024, gt=0)
    candidates: int = Field(12, ge=2, description="Candidate-list size per stop")
    # Convergence stop (tuned on generated warehouses, `python -m bench.convergence`,
    # bench/RESULTS.md): no better plan for max(converge_iterations, stops /
    # converge_stops_per_iteration) iterations and for converge_share of the time spent.
    # Small searches lose next to nothing from 3 iterations (200 cargo: a p50 of 78-85 ms
    # instead of 163-184 at 6, for 0.01 points); 500 cargo lost 0.03 points below 6, hence
    # the patience that grows.
    converge_iterations: int = Field(3, ge=1)
    converge_stops_per_iteration: int = Field(85, ge=1)
    converge_share: float = Field(0.35, gt=0, lt=1)
    # Asymmetric costs (one-way aisles) have no 3-opt or Lin-Kernighan moves and improve in
    # rarer steps: the rule above stopped them at +0.11-0.19% of LKH-3, this one at
    # +0.05-0.06% in twice the time.
    converge_iterations_asymmetric: int = Field(8, ge=1)
    converge_share_asymmetric: float = Field(0.5, gt=0, lt=1)
    # Fleets converge by work, not by a quiet spell (service.aco.stop.Coolings): their
    # annealing cools over max(fleet_converge_min_steps, fleet_converge_steps_per_pair *
    # n^2) ruin-and-recreate steps for n cargo, then over twice as many, and so on, until a
    # cooling takes less than fleet_converge_tolerance off the best cost (or the time
    # limit ends one). A quiet spell of 10 iterations had stopped 300-cargo fleets at
    # 20-50% of their limit, still hot; one cooling of 3 n^2 steps, 100-cargo fleets
    # 0.3-1% above the same search run to its limit. A first cooling of 1.5 n^2 steps
    # ended CVRPLIB X instances of 105-156 customers at 0.4-4.8 s of 5 s, +0.64% against
    # +0.31% run to the limit; 10 n^2: +0.26% in 4.4 s (tuning seeds 2-3, 10 runs).
    fleet_converge_steps_per_pair: float = Field(10.0, gt=0)
    fleet_converge_min_steps: int = Field(5_000, ge=1)
    fleet_converge_tolerance: float = Field(1e-3, ge=0)

    # Plan jobs.
    data_dir: Path = Field(Path("~/.local/share/nahaco"), description="Where the default job store lives")
    job_store: str | None = Field(
        None, description="sqlite:///PATH (default: jobs.sqlite3 in data_dir) or postgresql://... (several replicas)"
    )
    job_attempts: int = Field(3, ge=1, description="Starts a job gets before a restart fails it as interrupted")
    job_progress_s: float = Field(0.5, gt=0, description="How often a running job publishes its best plan")
    job_heartbeat_s: float = Field(2.0, gt=0, description="PostgreSQL: workers' heartbeat interval")
    job_stalled_s: float = Field(10.0, gt=0, description="PostgreSQL: a worker silent this long has died; its "
                                 "jobs are taken up by another")
    max_jobs: int = Field(1_000, ge=1, description="Plan jobs queued or running at once; beyond, 503 and Retry-After")
    max_job_bytes: int = Field(5_000_000, gt=0, description="Largest stored request of a job (413 beyond)")
    job_retention_s: float = Field(7 * 86_400.0, gt=0, description="Finished jobs and their events are deleted "
                                   "this long after they end (7 days)")
    plan_retention_s: float = Field(86_400.0, gt=0, description="How long plans are kept for baselines and "
                                    "GET /v1/plans/{id} (a day)")
    webhook_secret: str | None = Field(None, description="Standard Webhooks secret for callbacks without their own")
    secrets_key: str | None = Field(None, description="Fernet key sealing callbacks' own secrets in the job store "
                                    "(required with PostgreSQL; SQLite makes a key file beside its database); "
                                    "several, comma-separated and the new one first, rotate it")
    webhook_max_seconds: float = Field(60.0, gt=0, description="How long a webhook is retried")
    webhook_allow: str | None = Field(None, description="Comma-separated hosts and CIDR networks callbacks may "
                                      "reach besides public addresses (e.g. 10.1.0.0/16,hooks.internal)")
    webhook_workers: int = Field(8, ge=1, description="Webhook deliveries at once, per replica")
    webhook_per_host: int = Field(2, ge=1, description="Webhook deliveries at once to one host, per replica")
    idempotency_ttl_s: float = Field(86_400.0, gt=0, description="How long Idempotency-Keys are kept (24 h)")

    # Execution.
    workers: int = Field(2, ge=1, description="Planning thread-pool size")
    max_queue: int | None = Field(
        None, ge=0, description="Plans admitted beyond the workers, waiting for one (default 2 x workers); "
        "the next is refused at once with 503 and Retry-After"
    )
    warmup: bool = Field(True, description="Compile the kernels before /readyz turns 200")
    stall_margin_s: float = Field(
        5.0, gt=0, description="A plan still running this long past its deadline is overdue: counted in "
        "nahaco_planning_threads_overdue, /readyz answers 503, and shutdown stops waiting for it"
    )

    @field_validator("model_store", "data_dir")
    @classmethod
    def _expand(cls, v: Path) -> Path:
        return v.expanduser()

    @property
    def job_store_url(self) -> str:
        return self.job_store or f"sqlite:///{self.data_dir / 'jobs.sqlite3'}"

    @field_validator("api_keys")
    @classmethod
    def _pairs(cls, v: str | None) -> str | None:
        for pair in (v or "").split(","):
            tenant, sep, key = pair.strip().partition(":")
            if pair.strip() and (not sep or not tenant.strip() or len(key.strip()) < 16):
                raise ValueError("NAHACO_API_KEYS is tenant:key pairs, each key at least 16 characters")
        return v

    @model_validator(mode="after")
    def _queue(self) -> Settings:
        if self.max_queue is None:
            self.max_queue = 2 * self.workers
        return self


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once."""
    return Settings()
