"""The operator page at ``/``: static files inside the package, nothing from elsewhere.

The page and its assets hold no data, so they are served without a key; everything the
page shows comes from the API, behind the login.
"""

from __future__ import annotations

from importlib import resources

from fastapi import APIRouter, Response
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import Receive, Scope, Send

router = APIRouter(include_in_schema=False)
# Only this origin, no inline script: the page works offline and injected markup cannot run.
PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; "
    "script-src 'self'; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}


class PageAssets(StaticFiles):
    """The page's files, always whole. They are a few kilobytes, so a ``Range`` is ignored,
    as RFC 9110 allows, rather than refused with Starlette's text/plain 400 or 416: every
    error of this API is problem+json."""

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            scope = {**scope, "headers": [(name, value) for name, value in scope["headers"] if name != b"range"]}
        await super().__call__(scope, receive, send)

    def file_response(self, *arguments, **options) -> Response:
        response = super().file_response(*arguments, **options)
        response.headers["accept-ranges"] = "none"
        return response


def static_files() -> StaticFiles:
    return PageAssets(packages=[("appliance.api", "static")])


@router.get("/")
async def operator_page() -> HTMLResponse:
    page = resources.files("appliance.api").joinpath("static/index.html").read_text(encoding="utf-8")
    return HTMLResponse(page, headers=PAGE_HEADERS)
