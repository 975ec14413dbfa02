"""ASGI middleware: a request body limit and one log line per request (never a secret)."""

from __future__ import annotations

import logging
import time

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from appliance.api.problems import problem_of
from appliance.errors import PayloadTooLarge

log = logging.getLogger("appliance.access")


class BodyLimit:
    """Refuses bodies over ``max_bytes``, by Content-Length or while a chunked body streams."""

    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        too_large = f"request bodies are limited to {limit} bytes"
        headers = dict(scope["headers"])
        length = headers.get(b"content-length", b"")
        if length.isdigit() and int(length) > limit:
            # Answer before reading the body: there is no point receiving what will be refused.
            await problem_of(PayloadTooLarge(too_large))(scope, receive, send)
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
            log.info("%s %s %d %.1f ms client=%s key=%s", scope["method"], scope["path"], status,
                     (time.perf_counter() - started) * 1000, client[0] if client else "-", key_id or "-")
