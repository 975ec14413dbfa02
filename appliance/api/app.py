"""The REST API: thin routes over the capture service."""

from __future__ import annotations

import asyncio
import re

from fastapi import Depends, FastAPI
from starlette.types import Receive, Scope, Send

from appliance import __version__
from appliance.api import (
    calibration_routes, captures, docs_routes, downloads, enrolments, events_routes, interchange_routes, page_routes,
    preview_routes, service_routes, session_routes,
)
from appliance.api.auth import Authenticate, Authenticator
from appliance.api.download_slots import DownloadSlots
from appliance.api.middleware import BodyLimit, HeadAsGet, RequestLog, SameOrigin
from appliance.api.problems import install_problem_handlers, refuse
from appliance.api.routes import include_router
from appliance.api.schemas import problems
from appliance.api.strict_query import refuse_unknown_query_parameters
from appliance.api.wsbd import routes as wsbd_routes
from appliance.errors import ApplianceError
from appliance.service.capture_service import CaptureService
from appliance.service.enrolments import EnrolmentService


# The routes whose bodies are files (a calibration with gain maps, a reference print or
# template to verify against): only these take bodies up to api.max_body_bytes.
FILE_ROUTES = re.compile(r"/v1/calibration|/v1/captures/[^/]+/verify")


def document_rig(app: FastAPI, *, led_count: int, supports_exposure: bool) -> None:
    """Put this rig's limits into the schema, so that it documents what is accepted: LEDs up
    to the ring's count, and an exposure override only where the camera has exposure control."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            body = generate()["components"]["schemas"]["CaptureBody"]["properties"]
            leds = body["leds"]["anyOf"][0]
            leds["items"]["maximum"] = led_count
            leds["maxItems"] = led_count
            if not supports_exposure:
                exposure = body["exposure_us"]
                exposure["anyOf"] = [{"type": "null"}]
                exposure["description"] += " This rig's camera has no exposure control: null only."
        return app.openapi_schema

    app.openapi = openapi


def create_app(service: CaptureService, authenticator: Authenticator) -> FastAPI:
    app = FastAPI(
        title="Fingerprint capture appliance",
        version=__version__,
        description=(
            "Contactless 3D fingerprint capture: photometric stereo on a ring of LEDs. Every error is "
            "application/problem+json (RFC 9457) with a stable `type`. Send an API key as X-API-Key."
        ),
        responses=problems(422, 500),
        openapi_url=None,  # served by docs_routes, behind a key
        docs_url=None,
        redoc_url=None,
        redirect_slashes=False,  # a trailing slash is a 404 like any unknown path, not a redirect
        dependencies=[Depends(refuse_unknown_query_parameters)],
    )
    app.state.service = service
    app.state.authenticator = authenticator
    install_problem_handlers(app)
    app.state.enrolments = EnrolmentService(service)
    app.state.mjpeg_clients = 0
    app.state.streams_end = asyncio.Event()  # set at shutdown: every live stream ends
    for module in (service_routes, captures, interchange_routes, downloads, enrolments, calibration_routes, docs_routes,
                   events_routes, preview_routes, session_routes, page_routes):
        include_router(app, module.router)
    app.mount("/static", page_routes.static_files(), name="static")
    wsbd_routes.install(app, service)
    document_rig(app, led_count=service.config.rig.leds.count, supports_exposure=service.camera.supports_exposure)
    api, wsbd_prefix = service.config.api, service.config.wsbd.prefix

    async def refusal(exc: ApplianceError, scope: Scope, receive: Receive, send: Send) -> None:
        """problem+json, but a WS-BD client is answered in WS-BD's terms."""
        answer = wsbd_routes.answer_refusal if scope["path"].startswith(f"{wsbd_prefix}/") else refuse
        await answer(exc, scope, receive, send)

    app.add_middleware(DownloadSlots, slots=api.download_slots, wait_s=api.download_wait_s,
                       send_timeout_s=api.download_send_timeout_s, busy=refusal)  # innermost: no key, no slot
    app.add_middleware(BodyLimit, max_bytes=api.max_body_bytes, file_routes=FILE_ROUTES, answer=refusal)
    app.add_middleware(Authenticate)  # outside the body limit: no key, no word about bodies
    app.add_middleware(SameOrigin)
    app.add_middleware(HeadAsGet)
    app.add_middleware(RequestLog)  # added last, so it is outermost and logs even refused bodies
    return app
