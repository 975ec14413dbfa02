"""The API's own routes, for the middleware that must know a request's route before the
router runs (to check its key) and for the ``Allow`` header of a 405."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.routing import APIRoute, APIRouter
from starlette.routing import Match
from starlette.types import Scope


def include_router(app: FastAPI, router: APIRouter, *, prefix: str = "", **options: Any) -> None:
    """``app.include_router``, remembering the router's routes and prefix in order (FastAPI's
    own route list nests included routers differently from version to version)."""
    app.include_router(router, prefix=prefix, **options)
    known = getattr(app.state, "api_routes", [])
    app.state.api_routes = [*known, *((prefix, route) for route in router.routes if isinstance(route, APIRoute))]


def _matches(prefix: str, route: APIRoute, scope: Scope) -> bool:
    path = scope["path"]
    if prefix and not path.startswith(prefix + "/"):
        return False
    return route.matches({**scope, "path": path[len(prefix):], "root_path": ""})[0] == Match.FULL


def matching_route(scope: Scope) -> APIRoute | None:
    """The route that will serve this request (path and method match), if any."""
    for prefix, route in scope["app"].state.api_routes:
        if _matches(prefix, route, scope):
            return route
    return None


def routes_on_path(scope: Scope) -> list[APIRoute]:
    """Every route on this request's path, whatever its method."""
    return [route for prefix, route in scope["app"].state.api_routes
            if _matches(prefix, route, {**scope, "method": next(iter(route.methods))})]


def allowed_methods(scope: Scope) -> list[str]:
    """Every method some route offers on this request's path (RFC 9110 wants them all in
    ``Allow``), HEAD wherever GET is."""
    methods: set[str] = set()
    for route in routes_on_path(scope):
        methods |= route.methods
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)
