"""ASGI middleware: a request body limit, cross-origin writes refused, HEAD on GET routes,
and one log line per request (never a secret). The bound on concurrent file downloads is
``download_slots``."""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Awaitable, Callable
from urllib.parse import urlsplit

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from appliance.api.problems import loggable, refuse
from appliance.errors import ApplianceError, CrossOrigin, PayloadTooLarge

# Methods that change nothing: any page may send them (the browser keeps it from reading the answer).
SAFE_METHODS = ("GET", "HEAD", "OPTIONS")

log = logging.getLogger("appliance.access")


# A body that is not a file (a capture's options, a login, a WS-BD configuration) is a few
# hundred bytes; FastAPI parses and validates bodies on the event loop, where tens of
# megabytes of JSON stall every route for seconds.
FORM_BODY_BYTES = 64 * 1024


class BodyLimit:
    """Refuses bodies over ``max_bytes`` on the routes whose path matches ``file_routes``
    (uploads of calibrations and reference prints), over ``FORM_BODY_BYTES`` (or
    ``max_bytes`` if smaller) on any other, by Content-Length (answered by ``answer``) or
    while a chunked body streams (an ``HTTPException`` 413 for the route to answer)."""

    def __init__(self, app: ASGIApp, *, max_bytes: int, file_routes: re.Pattern[str],
                 answer: Callable[[ApplianceError, Scope, Receive, Send], Awaitable[None]] = refuse) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.file_routes = file_routes
        self.answer = answer

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes if self.file_routes.fullmatch(scope["path"]) else min(self.max_bytes, FORM_BODY_BYTES)
        too_large = f"request bodies are limited to {limit} bytes"
        headers = dict(scope["headers"])
        length = headers.get(b"content-length", b"")
        if length.isdigit() and int(length) > limit:
            # Refused by its declared length: see refuse() for how much of the body is still read.
            await self.answer(PayloadTooLarge(too_large), scope, receive, send)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    # Only an HTTPException passes through FastAPI's body parsing (others become a 400).
                    raise HTTPException(PayloadTooLarge.status, too_large)
            return message

        await self.app(scope, limited_receive, send)


class SameOrigin:
    """Refuses a state-changing request sent by a page of another origin, by its ``Origin``
    (or ``Sec-Fetch-Site``) header, which browsers add and pages cannot forge. This guards
    the keyless loopback mode too, where any web page could otherwise post a capture to
    127.0.0.1; clients that are not browsers send neither header and pass."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] not in SAFE_METHODS:
            headers = dict(scope["headers"])
            origin = headers.get(b"origin")
            host = headers.get(b"host", b"").decode("latin-1")
            cross_site = headers.get(b"sec-fetch-site") == b"cross-site"
            if cross_site or (origin is not None and urlsplit(origin.decode("latin-1")).netloc != host):
                refused = CrossOrigin(f"{scope['method']} from origin {(origin or b'?').decode('latin-1')} refused: "
                                      f"only pages served by this appliance may change it")
                await refuse(refused, scope, receive, send)
                return
        await self.app(scope, receive, send)


class HeadAsGet:
    """HEAD answers as GET would, headers only (RFC 9110), on every GET route."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return

        async def headers_only(message: Message) -> None:
            # The response ends with its headers: the server then tells the app the client
            # is gone, so an endless stream (SSE, MJPEG) stops instead of holding the connection.
            if message["type"] == "http.response.start":
                await send(message)
                await send({"type": "http.response.body", "body": b"", "more_body": False})

        # A copy: the request log outside still sees HEAD; ``state`` is shared, so it sees the key's id.
        await self.app({**scope, "method": "GET"}, receive, headers_only)


class RequestLog:
    """Logs method, path, status, duration and the key's id; not headers, bodies or queries."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status = 500

        async def recording_send(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, recording_send)
        finally:
            client = scope.get("client")
            key_id = scope.get("state", {}).get("key_id")
            log.info("%s %s %d %.1f ms client=%s key=%s", scope["method"], loggable(scope["path"]), status,
                     (time.perf_counter() - started) * 1000, client[0] if client else "-", key_id or "-")
