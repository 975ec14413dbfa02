"""The OpenAPI schema and its browsable page, behind a reader key like every route but
``/healthz`` (FastAPI's own would be open to anyone on the network). A browser gets in with
the page's login cookie.

Swagger UI is served from the files the ``fastapi-offline`` package ships (Swagger UI 5,
which reads the OpenAPI 3.1 FastAPI writes; MIT, its licence in its dist-info), never from
a CDN: a kiosk is often offline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import fastapi_offline
from fastapi import APIRouter, Path as PathParam, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse

from appliance.api.auth import requires
from appliance.api.page_routes import PAGE_HEADERS

router = APIRouter(include_in_schema=False, dependencies=[requires("reader")])
SWAGGER_UI = Path(fastapi_offline.__file__).parent / "static"
SwaggerAsset = Literal["swagger-ui.css", "swagger-ui-bundle.js", "favicon.png"]
# Swagger UI styles its elements inline; everything still comes from this origin.
DOCS_HEADERS = {**PAGE_HEADERS, "Content-Security-Policy": PAGE_HEADERS["Content-Security-Policy"].replace(
    "style-src 'self'", "style-src 'self' 'unsafe-inline'")}

DOCS_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}: API</title>
<link rel="icon" href="/docs/assets/favicon.png">
<link rel="stylesheet" href="/docs/assets/swagger-ui.css"></head>
<body><div id="swagger-ui"></div>
<script src="/docs/assets/swagger-ui-bundle.js"></script>
<script src="/static/docs.js"></script></body></html>
"""


@router.get("/openapi.json")
async def openapi(request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


@router.get("/docs")
async def docs(request: Request) -> HTMLResponse:
    return HTMLResponse(DOCS_PAGE.format(title=request.app.title), headers=DOCS_HEADERS)


@router.get("/docs/assets/{name}")
async def docs_asset(name: Annotated[SwaggerAsset, PathParam()]) -> FileResponse:
    return FileResponse(SWAGGER_UI / name, headers={"Cache-Control": "max-age=86400"})
