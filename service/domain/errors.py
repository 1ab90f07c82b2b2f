"""Error kinds: what went wrong, never how HTTP says it (only ``api/errors.py`` maps a
kind to a status code). Every error leaves the service as :func:`envelope`."""

from __future__ import annotations

from typing import Any


def envelope(code: str, message: str, field: str | None = None, **extra: Any) -> dict:
    """The one error body: ``{"error": {"code", "message", "field", ...}}``."""
    return {"error": {"code": code, "message": message, "field": field, **extra}}


class ServiceError(Exception):
    """A request the service will not or cannot plan, with a machine-readable code.

    Parameters
    ----------
    code
        Machine-readable reason, e.g. ``"unknown_node"``.
    message
        What is wrong, naming the offending value.
    field
        Location of the offending field, e.g. ``"warehouse.edges[3].target"``.
    """

    def __init__(self, code: str, message: str, field: str | None = None):
        super().__init__(message)
        self.code = code
        self.message = message
        self.field = field

    def body(self) -> dict:
        return envelope(self.code, self.message, self.field)


class InvalidRequest(ServiceError, ValueError):
    """Well-formed JSON that cannot be planned: unknown nodes, bad matrices, ..."""


class TooLarge(ServiceError):
    """Over a configured size limit (cargo, nodes, edges, AGVs, body bytes)."""


class ModelUnavailable(ServiceError):
    """The neural heuristic was asked for but no model is loaded."""


class Overloaded(ServiceError):
    """Every planning slot and queue place is taken, or the service is shutting down.

    ``retry_after`` (whole seconds) says when a slot is likely free again."""

    def __init__(self, code: str, message: str, retry_after: int):
        super().__init__(code, message)
        self.retry_after = retry_after

    def body(self) -> dict:
        return envelope(self.code, self.message, None, retry_after=self.retry_after)


class Conflict(ServiceError):
    """The request conflicts with one in progress (an Idempotency-Key still being served)."""


class NotFound(ServiceError):
    """No such resource (a plan job id)."""


class DeadlineExceeded(ServiceError):
    """The request's time limit ran out before its plan could start."""
