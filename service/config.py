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

    # Request limits (413 beyond them).
    max_body_bytes: int = Field(20_000_000, gt=0)
    max_nodes: int = Field(50_000, gt=0)
    max_edges: int = Field(200_000, gt=0)
    max_cargo: int = Field(2_000, gt=0)
    max_agvs: int = Field(500, gt=0)

    # Solver defaults and bounds.
    default_time_limit_ms: int = Field(2_000, gt=0)
    max_time_limit_ms: int = Field(60_000, gt=0)
    max_iterations: int = Field(100_000, gt=0)
    max_ants: int = Field(1_024, gt=0)
    candidates: int = Field(12, ge=2, description="Candidate-list size per stop")
    # Convergence stop (tuned on generated warehouses and TSP, bench/RESULTS.md): no better
    # plan for this many iterations and for this share of the time spent so far.
    converge_iterations: int = Field(6, ge=1)
    converge_share: float = Field(0.35, gt=0, lt=1)
    fleet_converge_iterations: int = Field(10, ge=1)
    fleet_converge_share: float = Field(0.5, gt=0, lt=1)

    # Execution.
    workers: int = Field(2, ge=1, description="Planning thread-pool size")
    max_queue: int | None = Field(
        None, ge=0, description="Plans admitted beyond the workers, waiting for one (default 2 x workers); "
        "the next is refused at once with 503 and Retry-After"
    )
    warmup: bool = Field(True, description="Compile the kernels before /readyz turns 200")

    @field_validator("model_store")
    @classmethod
    def _expand(cls, v: Path) -> Path:
        return v.expanduser()

    @model_validator(mode="after")
    def _queue(self) -> Settings:
        if self.max_queue is None:
            self.max_queue = 2 * self.workers
        return self


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once."""
    return Settings()
