"""Request bodies read by the routes themselves: parsed off the event loop, one at a time,
and fingerprinted for Idempotency-Key."""

from __future__ import annotations

import hashlib
import json
import re
from typing import TypeVar

import anyio
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)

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


async def parse(raw: bytes, model: type[M]) -> M:
    """The body as ``model``; validation errors as FastAPI's, located in the body."""
    try:
        return await anyio.to_thread.run_sync(model.model_validate_json, raw, limiter=_PARSING)
    except ValidationError as exc:
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in exc.errors()]) from None


def fingerprint(raw: bytes) -> str:
    """sha256 of the body as canonical JSON: the same request however it is spaced or ordered."""
    try:
        canonical = json.dumps(json.loads(raw), sort_keys=True, separators=(",", ":")).encode()
    except ValueError:
        canonical = raw
    return hashlib.sha256(canonical).hexdigest()


def openapi_body(model: type[BaseModel]) -> dict:
    """``openapi_extra`` declaring a JSON body of ``model`` for a route that reads it itself."""
    return {"requestBody": {"required": True, "content": {"application/json": {
        "schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}}}
