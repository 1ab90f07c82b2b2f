from __future__ import annotations

import asyncio
import json
import re

import anyio
from fastapi import APIRouter, Header, Request, Response
from fastapi.responses import StreamingResponse

from service.api.bodies import fingerprint, openapi_body, parse
from service.api.deps import CallerDep, ServiceDep
from service.api.errors import responses
from service.api.idempotency import idempotent
from service.api.routes.plans import IdempotencyKey
from service.domain.errors import InvalidRequest, NotFound
from service.domain.schemas import JobAccepted, PlanJob, PlanJobRequest, PlanRequest, PlanResponse
from service.planning.view import render
from service.runtime.jobs import view
from service.runtime.jobstore import FINISHED

router = APIRouter(prefix="/v1/plan-jobs", tags=["plan-jobs"])

# OpenAPI links: what a client (or a stateful fuzzer) does next with the job it made.
_JOB_LINKS = {
    name: {"operationId": f"plan-jobs-{operation}", "parameters": {"job_id": "$response.body#/id"},
           "description": description}
    for name, operation, description in (
        ("GetJob", "get_plan_job", "The job"), ("CancelJob", "cancel_plan_job", "Cancel it"),
        ("JobEvents", "plan_job_events", "Follow its events"), ("JobView", "plan_job_view", "Its picture"))
}


@router.post("", status_code=202, response_model=JobAccepted, openapi_extra=openapi_body(PlanJobRequest),
             responses={202: {"description": "Accepted; `Location` names the job",
                              "headers": {"Location": {"schema": {"type": "string"}}},
                              "links": _JOB_LINKS},
                        **responses(400, 401, 409, 413, 422, 500, 503)})
async def create_plan_job(request: Request, service: ServiceDep, tenant: CallerDep,
                          idempotency_key: IdempotencyKey = None) -> Response:
    """Queue a plan; poll `GET /v1/plan-jobs/{id}`, follow its events, or get a webhook.

    The job's time limit counts from when it starts planning."""
    if not service.admission.is_open:  # draining: no new work, jobs included
        service.check_room(request.state.arrival)
    raw = await request.body()
    body = await parse(raw, PlanJobRequest)

    async def answer() -> tuple[int, str, dict]:
        job = await anyio.to_thread.run_sync(service.jobs.submit, body, None, tenant)
        accepted = JobAccepted(id=job["id"], status=job["status"])
        return 202, accepted.model_dump_json(), {"Location": f"/v1/plan-jobs/{job['id']}"}

    return await idempotent(service, "plan-jobs", idempotency_key, lambda: fingerprint(raw), answer, tenant)


@router.get("/{job_id}", response_model=PlanJob, responses=responses(401, 404, 422, 500))
async def get_plan_job(job_id: str, service: ServiceDep, tenant: CallerDep) -> Response:
    """The job: status, timestamps, progress, the best plan so far (or the plan), its error."""
    job = await anyio.to_thread.run_sync(service.jobs.get, job_id, tenant)
    return Response(view(job).model_dump_json(by_alias=True), media_type="application/json")


@router.post("/{job_id}/cancel", response_model=PlanJob, responses=responses(401, 404, 422, 500))
async def cancel_plan_job(job_id: str, service: ServiceDep, tenant: CallerDep) -> Response:
    """Stop the job's search within a second and keep its best plan (status `cancelled`)."""
    job = await anyio.to_thread.run_sync(service.jobs.cancel, job_id, tenant)
    return Response(view(job).model_dump_json(by_alias=True), media_type="application/json")


@router.get("/{job_id}/view.svg", response_class=Response,
            responses={200: {"description": "The picture of the job's plan (its best so far while running)",
                             "content": {"image/svg+xml": {"schema": {"type": "string"}}}},
                       **responses(401, 404, 422, 500)})
async def plan_job_view(job_id: str, service: ServiceDep, tenant: CallerDep) -> Response:
    """The job's plan as a picture: one panel per level, each route in its own colour."""
    job = await anyio.to_thread.run_sync(service.jobs.get, job_id, tenant)
    if job["result"] is None:
        raise NotFound("no_plan_yet", f"plan job {job_id!r} has no plan yet (status {job['status']})")
    request = PlanRequest.model_validate(job["request"])
    svg = await anyio.to_thread.run_sync(render, request, PlanResponse.model_validate(job["result"]))
    return Response(svg, media_type="image/svg+xml")


# Event ids are the store's serial numbers: 64-bit at most.
_EVENT_ID = re.compile(r"[0-9]{1,18}")


def _last_event_id(value: str | None) -> int:
    """The id to resume after; absent or empty: from the start. Anything but up to 18
    ASCII digits is refused (str.isdigit accepts '²', which int() does not)."""
    if value is None or value == "":
        return 0
    if not _EVENT_ID.fullmatch(value):
        raise InvalidRequest("bad_last_event_id", "Last-Event-ID is an event id: up to 18 digits 0-9",
                             "Last-Event-ID")
    return int(value)


@router.get("/{job_id}/events", response_class=StreamingResponse,
            responses={200: {"description": "Server-sent events: `status` and `progress`, each with its `id`; "
                             "resume with Last-Event-ID", "content": {"text/event-stream": {}}},
                       **responses(401, 404, 422, 500)})
async def plan_job_events(job_id: str, service: ServiceDep, tenant: CallerDep,
                          last_event_id: str | None = Header(None, alias="Last-Event-ID")) -> StreamingResponse:
    """Progress of the job as server-sent events, until it ends."""
    jobs = service.jobs
    after = _last_event_id(last_event_id)
    await anyio.to_thread.run_sync(jobs.get, job_id, tenant)  # 404 before the stream starts

    async def stream():
        nonlocal after
        idle = 0.0
        while True:
            events = await anyio.to_thread.run_sync(jobs.store.events_after, job_id, after)
            for e in events:
                after = e.id
                yield f"id: {e.id}\nevent: {e.kind}\ndata: {json.dumps(e.data)}\n\n"
            if events:
                idle = 0.0
            if any(e.kind == "status" and e.data.get("status") in FINISHED for e in events):
                return
            if not events:
                job = await anyio.to_thread.run_sync(jobs.store.get, job_id)
                if job is None or (job["status"] in FINISHED and not jobs.store.events_after(job_id, after)):
                    return
            await asyncio.sleep(0.25)
            idle += 0.25
            if idle >= 15:  # a comment keeps proxies from closing a quiet stream
                idle = 0.0
                yield ": keep-alive\n\n"

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"})
