from __future__ import annotations

from fastapi import APIRouter, HTTPException

from service.api.deps import AdminDep, ServiceDep
from service.api.errors import responses

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get("", responses=responses(500))
async def list_models(service: ServiceDep) -> dict:
    """Each model, its versions, which is default, and what the store refused."""
    return {"store": str(service.store.root), "models": service.store.listing()}


@router.get("/{name}/{version}", responses=responses(404, 422, 500))
async def get_model(name: str, version: int, service: ServiceDep) -> dict:
    """The manifest of one loaded version, validation metrics included."""
    manifest = service.store.manifest(name, version)
    if manifest is None:
        raise HTTPException(404, f"no loaded model {name}/{version}")
    return manifest.model_dump()


@router.post("/reload", responses=responses(401, 403, 413, 422, 500))
async def reload_models(service: ServiceDep, _: AdminDep) -> dict:
    """Rescan the store; failed loads keep the versions already serving."""
    return service.reload_models()
