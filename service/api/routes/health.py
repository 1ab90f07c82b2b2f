from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from pydantic import BaseModel, ConfigDict

from service.api.deps import ServiceDep
from service.api.errors import responses

router = APIRouter(tags=["health"])


class Liveness(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    model_config = ConfigDict(extra="allow", protected_namespaces=())
    status: Literal["ready", "starting"]
    kernels_warm: bool
    draining: bool
    mode: str
    model: dict | None


@router.get("/healthz", response_model=Liveness, responses=responses(500))
async def healthz() -> dict:
    """Liveness: the process answers."""
    return {"status": "ok"}


@router.get("/readyz", response_model=Readiness,
            responses={503: {"model": Readiness, "description": "Not ready: warming up, model missing, "
                             "or draining for shutdown"}, **responses(500)})
async def readyz(service: ServiceDep) -> JSONResponse:
    """Readiness: kernels compiled and the default model loaded (or expert-only mode)."""
    ready, body = service.readiness()
    return JSONResponse({"status": "ready" if ready else "starting", **body}, status_code=200 if ready else 503)


@router.get("/metrics", response_class=Response, responses=responses(500))
async def metrics(service: ServiceDep) -> Response:
    """Prometheus metrics."""
    return Response(generate_latest(service.metrics.registry), media_type=CONTENT_TYPE_LATEST)
