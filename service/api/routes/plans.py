from __future__ import annotations

from typing import Annotated

import anyio
from fastapi import APIRouter, Header, Request, Response

from service.api.bodies import fingerprint, openapi_body, parse, peek_time_limit_ms
from service.api.deps import CallerDep, ServiceDep
from service.api.errors import responses, status_of
from service.api.idempotency import idempotent
from service.domain.errors import ServiceError
from service.domain.schemas import KeptPlan, PlanRequest, PlanResponse
from service.planning.view import render

router = APIRouter(prefix="/v1/plans", tags=["plans"])

IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", description=(
    "Retry-safe: the same key with the same body replays the first answer; another body is 422; "
    "while the first is still planning, 409. Keys are kept 24 h."))]


SVG = "image/svg+xml"
_SVG_200 = {200: {"description": "The plan; with `Accept: image/svg+xml`, its picture (one panel per level)",
                  "content": {SVG: {"schema": {"type": "string"}}}}}


def wants_svg(request: Request) -> bool:
    return SVG in request.headers.get("accept", "")


@router.post("", response_model=PlanResponse, response_model_by_alias=True, openapi_extra=openapi_body(PlanRequest),
             responses={**_SVG_200, **responses(400, 401, 409, 413, 422, 500, 503)})
async def create_plan(request: Request, service: ServiceDep, tenant: CallerDep,
                      idempotency_key: IdempotencyKey = None) -> Response:
    """Plan routes through the warehouse that serve the cargo, from the AGVs' starts to their ends.

    The time limit counts from the request's arrival; a request the service cannot start
    in time is refused at once with 503 and Retry-After. `Accept: image/svg+xml` answers
    with the plan's picture instead of its JSON."""
    arrival = request.state.arrival
    try:
        service.check_room(arrival)  # a full service refuses before reading the body
        raw = await request.body()
        service.check_room(arrival, peek_time_limit_ms(raw))  # ... and this one, before parsing it
        body = await parse(raw, PlanRequest)

        svg = wants_svg(request)

        async def answer() -> tuple[int, str, dict]:
            assert service.jobs is not None
            request_ = await anyio.to_thread.run_sync(service.jobs.resolve_baseline, body, tenant)
            plan = await service.plan(request_, arrival=arrival, tenant=tenant)
            if svg:
                return 200, await anyio.to_thread.run_sync(render, request_, plan), {"content-type": SVG}
            # Sent as it is, not validated again by FastAPI (thousands of leg edges would
            # hold the event loop for 100 ms and more).
            return 200, plan.model_dump_json(by_alias=True), {}

        scope = "plans.svg" if svg else "plans"
        response = await idempotent(service, scope, idempotency_key, lambda: fingerprint(raw), answer, tenant)
    except ServiceError as exc:
        service.metrics.requests.labels(str(status_of(exc))).inc()
        raise
    service.metrics.requests.labels("200").inc()
    return response


@router.get("/{plan_id}", response_model=KeptPlan, responses=responses(401, 404, 422, 500))
async def get_plan(plan_id: str, service: ServiceDep, tenant: CallerDep) -> KeptPlan:
    """A plan this service made (kept NAHACO_PLAN_RETENTION_S, a day): its routes' stops and
    totals, what a later request names as its `baseline.plan_id`."""
    assert service.jobs is not None
    return await anyio.to_thread.run_sync(service.jobs.kept, plan_id, tenant)
