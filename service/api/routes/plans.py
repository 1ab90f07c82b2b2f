from __future__ import annotations

from fastapi import APIRouter

from service.api.deps import ServiceDep
from service.domain.schemas import PlanRequest, PlanResponse

router = APIRouter(prefix="/v1/plans", tags=["plans"])

_ERRORS = {
    400: {"description": "Malformed JSON"},
    413: {"description": "Request over the configured size limits"},
    422: {"description": "Invalid request; `error.field` names the offending field"},
    503: {"description": "Neural heuristic asked for but no model is loaded"},
}


@router.post("", response_model=PlanResponse, response_model_by_alias=True, responses=_ERRORS)
async def create_plan(request: PlanRequest, service: ServiceDep) -> PlanResponse:
    """Plan a route through the warehouse visiting every cargo once, from the depot and back."""
    return await service.plan(request)
