"""The published contract: rendered from the app, stable across runs."""

from __future__ import annotations

import json

from service.api.app import create_app
from service.config import Settings


def render() -> str:
    app = create_app(Settings(warmup=False))
    return json.dumps(app.openapi(), indent=2, sort_keys=True) + "\n"
