"""Every error leaves as ``{"error": {"code", "message", "field"}}``."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.domain.errors import InvalidRequest

log = logging.getLogger("service.api")


def error_response(status: int, code: str, message: str, field: str | None = None, **extra) -> JSONResponse:
    body = {"error": {"code": code, "message": message, "field": field, **extra}}
    return JSONResponse(body, status_code=status)


def field_path(loc: tuple | list) -> str | None:
    """('body', 'cargo', 3, 'weight') -> 'cargo[3].weight'."""
    out = ""
    for part in loc:
        if part == "body" and not out:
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
        return error_response(400, "invalid_json", f"malformed JSON: {first.get('ctx', {}).get('error', first['msg'])}")
    details = [{"field": field_path(e["loc"]), "message": e["msg"], "type": e["type"]} for e in errors]
    return error_response(
        422, "validation_error", first["msg"], field_path(first["loc"]), details=details[:20]
    )


async def _invalid(request: Request, exc: InvalidRequest) -> JSONResponse:
    return error_response(exc.status, exc.code, exc.message, exc.field)


async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    code = {404: "not_found", 405: "method_not_allowed", 401: "unauthorized", 403: "forbidden"}
    return error_response(exc.status_code, code.get(exc.status_code, "http_error"), str(exc.detail))


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, "internal_error", "the service failed to handle this request")


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, _validation)
    app.add_exception_handler(InvalidRequest, _invalid)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(Exception, _unexpected)
