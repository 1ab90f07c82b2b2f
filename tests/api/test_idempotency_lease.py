"""The lease of a pending Idempotency-Key is renewed while its request is served; a
store that is briefly away is retried and said in the log, never silently skipped."""

from __future__ import annotations

import asyncio
import logging

from service.api.idempotency import _renew


class _FlakyStore:
    def __init__(self) -> None:
        self.calls = 0

    def renew_key(self, key: str, lease_s: float) -> None:
        self.calls += 1
        if self.calls == 1:
            raise ConnectionError("the database is restarting")


def test_a_failed_renewal_is_logged_and_retried(caplog):
    store = _FlakyStore()

    async def serve_a_while() -> None:
        renewer = asyncio.create_task(_renew(store, "plans:k1", 0.03))
        await asyncio.sleep(0.1)
        renewer.cancel()

    with caplog.at_level(logging.WARNING, logger="service.api.idempotency"):
        asyncio.run(serve_a_while())
    assert store.calls >= 2  # retried after the failure
    assert any("plans:k1" in r.getMessage() and "restarting" in r.getMessage() for r in caplog.records)
