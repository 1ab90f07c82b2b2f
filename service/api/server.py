"""uvicorn, with a graceful shutdown that drains first.

On SIGTERM or SIGINT the service stops admitting plans and ``/readyz`` answers 503 at
once; uvicorn then closes the listening socket and waits for the requests in flight,
for as long as the longest time limit allows, before the process exits 0. A planning
thread still running past its deadline and the stall margin is not waited for: the
process exits 1 without it.
"""

from __future__ import annotations

import logging
import os
import signal

import uvicorn

from service.api.app import create_app
from service.config import Settings


class DrainingServer(uvicorn.Server):
    """A uvicorn server that tells the service to drain before it shuts down."""

    def __init__(self, config: uvicorn.Config, service):
        super().__init__(config)
        self.service = service

    def handle_exit(self, sig, frame) -> None:
        self.service.drain()
        super().handle_exit(sig, frame)


def serve(settings: Settings, host: str, port: int) -> None:
    app = create_app(settings)
    config = uvicorn.Config(
        app, host=host, port=port, log_level="info",
        # Long enough for a plan admitted just before the signal to use all its time.
        timeout_graceful_shutdown=int(settings.max_time_limit_ms / 1000) + 5,
    )
    # uvicorn re-raises the signal it stopped on once it has shut down, so that the
    # default action ends the process (exit status -15). A drained stop is a normal exit:
    # let the re-raised SIGTERM find a handler that does nothing, and return (status 0).
    signal.signal(signal.SIGTERM, lambda *_: None)
    service = app.state.service
    DrainingServer(config, service).run()
    if service.watchdog.running():
        # A planning thread outlived its deadline and the grace period (a defect, logged and
        # counted while it ran): the interpreter would wait for it at exit, for good.
        logging.getLogger("service").error("exiting without the %d planning threads still running",
                                           service.watchdog.running())
        logging.shutdown()
        os._exit(1)
