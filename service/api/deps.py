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
    scheme, _, given = (authorization or "").partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), token.encode()):
        raise HTTPException(401, "a valid 'Authorization: Bearer <token>' header is required")


AdminDep = Annotated[None, Depends(require_admin)]
