"""Dependencies as Annotated aliases: route signatures stay short, tests override one."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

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


_bearer = HTTPBearer(auto_error=False, description="An API key of NAHACO_API_KEYS (when the service sets any)")


async def caller(service: ServiceDep,
           credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None) -> str | None:
    """The tenant a request comes from: None when the service has no API keys; else the
    tenant of its bearer key (401 without a valid one). Every key is compared, in
    constant time, so the answer's timing says nothing of which keys exist."""
    tenants = service.settings.tenants
    if not tenants:
        return None
    given = (credentials.credentials if credentials is not None else "").encode()
    found = None
    for key, tenant in tenants.items():
        if hmac.compare_digest(given, key.encode()):
            found = tenant
    if found is None:
        raise HTTPException(401, "a valid 'Authorization: Bearer <API key>' header is required",
                            headers={"WWW-Authenticate": "Bearer"})
    return found


CallerDep = Annotated[str | None, Depends(caller)]
