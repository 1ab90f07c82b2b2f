"""The one error the domain raises for a request it cannot plan."""

from __future__ import annotations


class InvalidRequest(ValueError):
    """A request that is well-formed JSON but cannot be planned.

    Parameters
    ----------
    code
        Machine-readable reason, e.g. ``"unknown_node"``.
    message
        What is wrong, naming the offending value.
    field
        Location of the offending field, e.g. ``"warehouse.edges[3].target"``.
    status
        HTTP status the API layer should answer with (the domain only suggests it).
    """

    def __init__(self, code: str, message: str, field: str | None = None, status: int = 422):
        super().__init__(message)
        self.code = code
        self.message = message
        self.field = field
        self.status = status
