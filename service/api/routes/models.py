from __future__ import annotations

from fastapi import APIRouter, HTTPException

from service.api.deps import AdminDep, ServiceDep

router = APIRouter(prefix="/v1/models", tags=["models"])


@router.get("")
async def list_models(service: ServiceDep) -> dict:
    """Each model, its versions, which is default, and what the store refused."""
    return {"store": str(service.store.root), "models": service.store.listing()}


@router.get("/{name}/{version}", responses={404: {"description": "No such loaded version"}})
async def get_model(name: str, version: int, service: ServiceDep) -> dict:
    """The manifest of one loaded version, validation metrics included."""
    manifest = service.store.manifest(name, version)
    if manifest is None:
        raise HTTPException(404, f"no loaded model {name}/{version}")
    return manifest.model_dump()


@router.post("/reload", responses={401: {"description": "Bad token"}, 403: {"description": "Disabled"}})
async def reload_models(service: ServiceDep, _: AdminDep) -> dict:
    """Rescan the store; failed loads keep the versions already serving."""
    return service.reload_models()
