"""The one place that knows HTTP status codes: error kind -> status, and the handlers
that send every error as the envelope of :func:`service.domain.errors.envelope`."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.domain.errors import (
    Conflict,
    DeadlineExceeded,
    InvalidRequest,
    ModelUnavailable,
    NotFound,
    Overloaded,
    ServiceError,
    TooLarge,
    envelope,
)
from service.domain.schemas import ErrorResponse

log = logging.getLogger("service.api")

STATUS: dict[type[ServiceError], int] = {
    InvalidRequest: 422,
    NotFound: 404,
    Conflict: 409,
    TooLarge: 413,
    ModelUnavailable: 503,
    Overloaded: 503,
    DeadlineExceeded: 503,
}

_DESCRIPTIONS = {
    400: "Malformed JSON",
    401: "A valid 'Authorization: Bearer <token>' header is required",
    403: "Disabled by configuration",
    404: "Not found",
    409: "A request with this Idempotency-Key is still being served: retry later",
    413: "Over a size limit (body bytes, cargo, nodes, edges, AGVs); `error.field` names which",
    422: "Invalid request; `error.field` names the offending field",
    500: "Unexpected failure",
    503: "Refused for now: overloaded or shutting down (with Retry-After), the time limit ran out "
         "in the queue (deadline_exceeded), or no model for the neural heuristic (no_model)",
}


def responses(*codes: int) -> dict:
    """OpenAPI ``responses`` for an operation: each status with the one error schema, as
    JSON whatever the operation's own media type (errors are always JSON)."""
    schema = {"$ref": "#/components/schemas/ErrorResponse"}
    return {c: {"model": ErrorResponse, "description": _DESCRIPTIONS[c],
                "content": {"application/json": {"schema": schema}}} for c in codes}


def status_of(exc: Exception) -> int:
    for kind in type(exc).__mro__:
        if kind in STATUS:
            return STATUS[kind]
    return 500


def error_response(status: int, body: dict, headers: dict | None = None) -> JSONResponse:
    return JSONResponse(body, status_code=status, headers=headers)


def field_path(loc: tuple | list) -> str | None:
    """('body', 'cargo', 3, 'weight') -> 'cargo[3].weight'."""
    out = ""
    for part in loc:
        if part in ("body", "path", "query") and not out:
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or None


async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = exc.errors()
    first = errors[0] if errors else {"type": "invalid", "msg": "invalid request", "loc": ()}
    if first.get("type") == "json_invalid":
        message = f"malformed JSON: {first.get('ctx', {}).get('error', first['msg'])}"
        return error_response(400, envelope("invalid_json", message))
    details = [{"field": field_path(e["loc"]), "message": e["msg"], "type": e["type"]} for e in errors]
    body = envelope("validation_error", first["msg"], field_path(first["loc"]), details=details[:20])
    return error_response(422, body)


async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
    headers = {"Retry-After": str(exc.retry_after)} if isinstance(exc, Overloaded) else None
    return error_response(status_of(exc), exc.body(), headers)


async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    code = {404: "not_found", 405: "method_not_allowed", 401: "unauthorized", 403: "forbidden"}
    body = envelope(code.get(exc.status_code, "http_error"), str(exc.detail))
    return error_response(exc.status_code, body, getattr(exc, "headers", None))


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, envelope("internal_error", "the service failed to handle this request"))


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(Exception, _unexpected)
