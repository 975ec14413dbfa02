"""The OpenAPI schema and its browsable page, behind a reader key like every route but
``/healthz`` (FastAPI's own would be open to anyone on the network)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse

from appliance.api.auth import requires

router = APIRouter(include_in_schema=False, dependencies=[requires("reader")])


@router.get("/openapi.json")
async def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs")
async def docs(request: Request) -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title=request.app.title)
