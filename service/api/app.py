"""The app factory: one place that builds the app."""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel

import service
from service.api import errors
from service.api.limits import Arrival, BodySizeLimit
from service.api.routes import health, jobs, models, page, plans
from service.config import Settings, get_settings
from service.domain.schemas import PlanJobRequest, PlanRequest
from service.runtime import Service


def _operation_id(route: APIRoute) -> str:
    return f"{route.tags[0]}-{route.name}"


def _with_request_schemas(app: FastAPI, models: list[type[BaseModel]]):
    """The app's OpenAPI document, with schemas of bodies that routes read themselves
    (their operations refer to them by $ref, so generated clients still type them)."""

    def openapi() -> dict:
        if app.openapi_schema is None:
            spec = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            schemas = spec.setdefault("components", {}).setdefault("schemas", {})
            for model in models:
                schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
                for name, sub in schema.pop("$defs", {}).items():
                    schemas.setdefault(name, sub)
                schemas.setdefault(model.__name__, schema)
            app.openapi_schema = spec
        return app.openapi_schema

    return openapi


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app; the service starts (store, warm-up) in the lifespan."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.service.start()
        yield
        app.state.service.stop()

    app = FastAPI(
        title="NAHACO route planner",
        version=service.__version__,
        description="AGV pick routes in multi-level warehouses: congestion-aware ACO with a learned heuristic.",
        lifespan=lifespan,
        generate_unique_id_function=_operation_id,
    )
    app.state.service = Service(settings)
    errors.install(app)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(Arrival)  # outermost: added last
    for r in (plans.router, jobs.router, models.router, health.router, page.router):
        app.include_router(r)
    app.openapi = _with_request_schemas(app, [PlanRequest, PlanJobRequest])
    return app
