"""Dependencies as Annotated aliases: route signatures stay short, tests override one."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request

from service.runtime import Service


def get_service(request: Request) -> Service:
    return request.app.state.service


ServiceDep = Annotated[Service, Depends(get_service)]


def require_admin(service: ServiceDep, authorization: Annotated[str | None, Header()] = None) -> None:
    """Management writes: off without a configured token, else 'Bearer <token>'."""
    token = service.settings.admin_token
    if not token:
        raise HTTPException(403, "model management is disabled: set NAHACO_ADMIN_TOKEN to enable it")
    given = (authorization or "").removeprefix("Bearer ").strip()
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise HTTPException(401, "a valid 'Authorization: Bearer <token>' header is required")


AdminDep = Annotated[None, Depends(require_admin)]
