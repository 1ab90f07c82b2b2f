"""Idempotency-Key (IETF httpapi draft) on the POSTs that create plans and jobs.

The same key with the same body replays the first answer (and says so in
``Idempotent-Replayed``); with another body it is 422; while the first is still being
served, 409. Answers that say "try again" (5xx: overloaded, deadline, failure) are not
kept, so a retry with the key runs anew. Keys live ``idempotency_ttl_s`` (24 h).

A key being served is held under a lease that the serving replica renews while it
works: if it dies (kill -9), the lease runs out after ``job_stalled_s`` and a retry with
the same body is served anew, instead of 409 for a day.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import Awaitable, Callable

import anyio
from fastapi import Response

from service.api.errors import status_of
from service.domain.errors import Conflict, InvalidRequest, ServiceError
from service.runtime.service import Service

log = logging.getLogger(__name__)

Answer = tuple[int, str, dict]  # status, the body (text), headers (content-type among them)


def _response(status: int, body: str, headers: dict) -> Response:
    headers = dict(headers)
    media = headers.pop("content-type", "application/json")
    return Response(body, status_code=status, headers=headers, media_type=media)


def _checked(key: str) -> str:
    if not 1 <= len(key) <= 255 or not key.isprintable():
        raise InvalidRequest("bad_idempotency_key", "an Idempotency-Key is 1 to 255 printable characters",
                             "Idempotency-Key")
    return key


async def idempotent(service: Service, scope: str, key: str | None, fingerprint: Callable[[], str],
                     answer: Callable[[], Awaitable[Answer]], tenant: str | None = None) -> Response:
    """Run ``answer`` at most once per (tenant, scope, key); ``fingerprint`` identifies the
    body. Tenants' keys never meet: the same key of two tenants is two keys."""
    if key is None:
        return _response(*await answer())
    store = service.jobs.store
    stored = f"{scope}:{_checked(key)}" if tenant is None else f"tenant/{tenant}/{scope}:{_checked(key)}"
    print_ = await anyio.to_thread.run_sync(fingerprint)  # a large body: off the event loop
    lease_s = service.settings.job_stalled_s
    state = await anyio.to_thread.run_sync(store.begin_key, stored, print_, service.settings.idempotency_ttl_s,
                                           lease_s)
    if state.outcome == "mismatch":
        raise InvalidRequest("idempotency_key_reused", "this Idempotency-Key was used with another request body",
                             "Idempotency-Key")
    if state.outcome == "pending":
        raise Conflict("idempotency_key_in_use", "a request with this Idempotency-Key is still being served",
                       "Idempotency-Key")
    if state.outcome == "replay":
        kept = state.response
        return _response(state.status, kept["body"], {**kept["headers"], "Idempotent-Replayed": "true"})
    renewer = asyncio.create_task(_renew(store, stored, lease_s))
    try:
        status, body, headers = await answer()
    except ServiceError as exc:
        code = status_of(exc)
        if code < 500:  # the same request would fail the same way: keep the answer
            kept = {"body": json.dumps(exc.body()), "headers": {}}
            await anyio.to_thread.run_sync(store.finish_key, stored, code, kept)
        else:
            await anyio.to_thread.run_sync(store.drop_key, stored)
        raise
    except BaseException:
        await anyio.to_thread.run_sync(store.drop_key, stored)
        raise
    finally:
        renewer.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await renewer
    await anyio.to_thread.run_sync(store.finish_key, stored, status, {"body": body, "headers": headers})
    return _response(status, body, headers)


async def _renew(store, key: str, lease_s: float) -> None:
    """Renew a pending key's lease while its request is served."""
    while True:
        await asyncio.sleep(lease_s / 3)
        try:
            await anyio.to_thread.run_sync(store.renew_key, key, lease_s)
        except Exception as exc:  # noqa: BLE001 - the store may be briefly away: the lease still has time
            log.warning("could not renew the lease of idempotency key %s (retrying): %s", key, exc)
