from __future__ import annotations

import re

import anyio
from fastapi import APIRouter, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from service.api.deps import ServiceDep
from service.api.errors import responses, status_of
from service.domain.errors import ServiceError
from service.domain.schemas import PlanRequest, PlanResponse

router = APIRouter(prefix="/v1/plans", tags=["plans"])

_BODY = {"requestBody": {"required": True, "content": {"application/json": {
    "schema": {"$ref": "#/components/schemas/PlanRequest"}}}}}


# Bodies are parsed off the event loop, one at a time: a large warehouse takes tens of
# milliseconds to validate, holding the GIL; a burst parsed on many threads at once would
# starve the event loop (and /healthz) of it as surely as parsing on the loop itself.
_PARSING = anyio.CapacityLimiter(1)


# The one place a key of this name is valid is solver.time_limit_ms (every model forbids
# unknown keys), so one match in the raw body is the request's time limit; no match, or
# several, and admission waits for the parse.
_TIME_LIMIT = re.compile(rb'"time_limit_ms"\s*:\s*(\d{1,9})\s*[,}]')


def peek_time_limit_ms(raw: bytes) -> int | None:
    found = _TIME_LIMIT.findall(raw)
    return int(found[0]) if len(found) == 1 else None


async def parse_plan_request(raw: bytes) -> PlanRequest:
    """The body as a PlanRequest; validation errors as FastAPI's, located in the body."""
    try:
        return await anyio.to_thread.run_sync(PlanRequest.model_validate_json, raw, limiter=_PARSING)
    except ValidationError as exc:
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]) from None


@router.post("", response_model=PlanResponse, response_model_by_alias=True, openapi_extra=_BODY,
             responses=responses(400, 413, 422, 500, 503))
async def create_plan(request: Request, service: ServiceDep) -> Response:
    """Plan routes through the warehouse that serve the cargo, from the AGVs' starts to their ends.

    The time limit counts from the request's arrival; a request the service cannot start
    in time is refused at once with 503 and Retry-After."""
    try:
        arrival = request.state.arrival
        service.check_room(arrival)  # a full service refuses before reading the body
        raw = await request.body()
        service.check_room(arrival, peek_time_limit_ms(raw))  # ... and this one, before parsing it
        body = await parse_plan_request(raw)
        response = await service.plan(body, arrival=arrival)
    except ServiceError as exc:
        service.metrics.requests.labels(str(status_of(exc))).inc()
        raise
    service.metrics.requests.labels("200").inc()
    # The plan is a PlanResponse already: send it as is, not validated again (a fleet plan
    # holds thousands of leg edges; that would hold the event loop for 100 ms and more).
    return Response(response.model_dump_json(by_alias=True), media_type="application/json")
