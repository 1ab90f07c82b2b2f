from __future__ import annotations

from importlib import resources

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from service.api.errors import responses

router = APIRouter(tags=["page"])

_PAGE = resources.files("service.api").joinpath("static/index.html").read_text(encoding="utf-8")


@router.get("/", response_class=HTMLResponse, responses=responses(500))
async def page() -> HTMLResponse:
    """One page to look at plans: load a request file, plan it, see its picture and totals
    (no build step, nothing from elsewhere: it works offline)."""
    return HTMLResponse(_PAGE)
