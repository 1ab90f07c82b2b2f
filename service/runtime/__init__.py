"""The running service: admission, the planning pool, warm-up, readiness, metrics."""

from service.runtime.service import Service

__all__ = ["Service"]
