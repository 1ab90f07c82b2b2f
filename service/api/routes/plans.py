from __future__ import annotations

from fastapi import APIRouter, Request

from service.api.deps import ServiceDep
from service.api.errors import responses, status_of
from service.domain.errors import ServiceError
from service.domain.schemas import PlanRequest, PlanResponse

router = APIRouter(prefix="/v1/plans", tags=["plans"])


@router.post("", response_model=PlanResponse, response_model_by_alias=True,
             responses=responses(400, 413, 422, 500, 503))
async def create_plan(body: PlanRequest, request: Request, service: ServiceDep) -> PlanResponse:
    """Plan routes through the warehouse that serve the cargo, from the AGVs' starts to their ends.

    The time limit counts from the request's arrival; a request the service cannot start
    in time is refused at once with 503 and Retry-After."""
    try:
        response = await service.plan(body, arrival=request.state.arrival)
    except ServiceError as exc:
        service.metrics.requests.labels(str(status_of(exc))).inc()
        raise
    service.metrics.requests.labels("200").inc()
    return response
