"""The WS-BD operations as HTTP routes under the configured prefix.

Every answer is a ``result`` document with HTTP 200; the outcome is its ``status``, as the
standard says, including a missing or wrong API key (``failure`` with a message). Answers
are ``application/xml`` (``text/xml`` to a client that accepts only that); configuration
bodies may come as either. The routes are left out of the OpenAPI document: the standard
is their specification.
"""

from __future__ import annotations

from collections.abc import Callable

from fastapi import APIRouter, FastAPI, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from fastapi.routing import APIRoute
from starlette.types import Receive, Scope, Send

from appliance.api.routes import include_router, matching_route
from appliance.api.wsbd.documents import Result, render
from appliance.api.wsbd.facade import WsbdFacade
from appliance.api.wsbd.status import Status
from appliance.api.problems import refuse
from appliance.errors import ApplianceError, DownloadsBusy
from appliance.service.capture_service import CaptureService
from appliance.service.keys import Role

XML_TYPES = ("application/xml", "text/xml")


def _media_type(request: Request) -> str:
    accepted = request.headers.get("accept", "")
    return "text/xml" if "text/xml" in accepted and "application/xml" not in accepted else "application/xml"


def _answer(request: Request, result: Result) -> Response:
    facade: WsbdFacade = request.app.state.wsbd
    return Response(render(result, facade.settings.namespace), media_type=_media_type(request))


async def answer_refusal(exc: ApplianceError, scope: Scope, receive: Receive, send: Send) -> None:
    """A request the middleware refused (a body too large, no free download slot), as a
    result document: WS-BD answers everything so. Its word for "ask again later" is
    ``preparingDownload``; anything else is a ``failure`` saying why."""
    # The key before the body: a request without a valid key is told so, not about its body.
    result = route_key_refusal(scope) or Result(
        Status.PREPARING_DOWNLOAD if isinstance(exc, DownloadsBusy) else Status.FAILURE, message=exc.detail)
    await refuse(exc, scope, receive, send, answer=_answer(Request(scope), result))


def key_refusal(request: Request, role: Role) -> Result | None:
    """A failure result if the request's API key may not act as ``role``, else None."""
    try:
        request.state.key_id = request.app.state.authenticator.check(request.headers.get("x-api-key"), role)
    except ApplianceError as exc:
        return Result(Status.FAILURE, message=exc.detail)
    return None


def route_key_refusal(scope: Scope, route: APIRoute | None = None) -> Result | None:
    """``key_refusal`` for the WS-BD route (``route``, default the one ``scope`` matches)
    and its role; None for a key that may act, or for any other route."""
    route = matching_route(scope) if route is None else route
    role = None if route is None else ROLES.get(route.name)
    return None if role is None else key_refusal(Request(scope), role)


def _run(request: Request, role: Role, operation: Callable[[WsbdFacade], Result]) -> Response:
    result = key_refusal(request, role)
    if result is None:
        try:
            result = operation(request.app.state.wsbd)
        except ApplianceError as exc:
            result = Result(Status.FAILURE, message=exc.detail)
    return _answer(request, result)


router = APIRouter()

# (method, path, role, operation): the standard's operations, with path parameters passed on by name.
OPERATIONS: tuple[tuple[str, str, Role, Callable[..., Result]], ...] = (
    ("POST", "/register", "operator", WsbdFacade.register),
    ("DELETE", "/register/{session_id}", "operator", WsbdFacade.unregister),
    ("POST", "/lock/{session_id}", "operator", WsbdFacade.lock),
    ("PUT", "/lock/{session_id}", "operator", WsbdFacade.steal_lock),
    ("DELETE", "/lock/{session_id}", "operator", WsbdFacade.unlock),
    ("GET", "/info", "reader", WsbdFacade.info),
    ("POST", "/initialize/{session_id}", "operator", WsbdFacade.initialize),
    ("GET", "/configure/{session_id}", "operator", WsbdFacade.get_configuration),
    ("POST", "/capture/{session_id}", "operator", WsbdFacade.capture),
    ("POST", "/cancel/{session_id}", "operator", WsbdFacade.cancel),
    ("GET", "/download/{capture_uuid}", "reader", WsbdFacade.download),
    ("GET", "/download/{capture_uuid}/info", "reader", WsbdFacade.download_info),
    ("GET", "/download/{capture_uuid}/{max_size}", "reader", WsbdFacade.thumbnail),
)


def _endpoint(role: Role, operation: Callable[..., Result]):
    def endpoint(request: Request) -> Response:
        return _run(request, role, lambda wsbd: operation(wsbd, **request.path_params))

    return endpoint


# The role each WS-BD route's key must have, by route name.
ROLES: dict[str, Role] = {}

for _method, _path, _role, _operation in OPERATIONS:
    ROLES[f"wsbd_{_operation.__name__}"] = _role
    router.add_api_route(_path, _endpoint(_role, _operation), methods=[_method], name=f"wsbd_{_operation.__name__}")


@router.post("/configure/{session_id}", name="wsbd_set_configuration")
async def set_configuration(request: Request, session_id: str) -> Response:
    refused = key_refusal(request, "operator")  # before the body is read
    if refused is not None:
        return _answer(request, refused)
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type and content_type not in XML_TYPES:
        return _answer(request, Result(Status.FAILURE, message="send the configuration as application/xml or text/xml"))
    try:
        body = await request.body()
    except HTTPException as exc:  # BodyLimit: a chunked body that grew past the limit
        return _answer(request, Result(Status.FAILURE, message=str(exc.detail)))
    return await run_in_threadpool(_run, request, "operator", lambda wsbd: wsbd.set_configuration(session_id, body))


def install(app: FastAPI, service: CaptureService) -> None:
    """Serve WS-BD under the configured prefix, over ``service`` (nothing if disabled)."""
    settings = service.config.wsbd
    if settings.enabled:
        app.state.wsbd = WsbdFacade(service)
        include_router(app, router, prefix=settings.prefix, include_in_schema=False)
