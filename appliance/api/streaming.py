"""Endless responses (an event stream, an MJPEG stream) that never hold anything up.

Each chunk must reach the client within ``send_timeout_s``: a client that reads too slowly
(its socket buffer full) or has gone is dropped, so a stream costs the daemon one idle
task per client and never a growing buffer. A disconnect is noticed at once, not at the
next chunk, by listening for it beside the stream. When the daemon shuts down
(``ends_with`` set, by ``ApplianceServer.shutdown``) every stream ends cleanly at once:
uvicorn's graceful shutdown waits for open responses, and the operator page always holds
one (stops took 5 s, then logged the streams' cancellation as errors).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable, Mapping

import anyio
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

log = logging.getLogger(__name__)


class LiveStream(Response):
    """A response fed by ``chunks`` until the iterator ends or the client goes."""

    def __init__(
        self,
        chunks: AsyncIterator[bytes],
        *,
        media_type: str,
        send_timeout_s: float,
        ends_with: asyncio.Event,
        headers: Mapping[str, str] | None = None,
        on_close: Callable[[], None] | None = None,
    ) -> None:
        self.chunks = chunks
        self.send_timeout_s = send_timeout_s
        self.ends_with = ends_with
        self.on_close = on_close  # called once the response ends, however it ends
        self.status_code = 200
        self.media_type = media_type
        self.background = None
        self.init_headers({"Cache-Control": "no-store", **(headers or {})})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await self._stream(scope, receive, send)
        finally:
            if self.on_close is not None:
                self.on_close()

    async def _stream(self, scope: Scope, receive: Receive, send: Send) -> None:
        await send({"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers})
        async with anyio.create_task_group() as group:

            async def until_disconnect() -> None:
                while (await receive())["type"] != "http.disconnect":
                    pass
                group.cancel_scope.cancel()

            group.start_soon(until_disconnect)
            try:
                with anyio.CancelScope() as feeding:
                    group.start_soon(self._until_ended, feeding)
                    async for chunk in self.chunks:
                        with anyio.fail_after(self.send_timeout_s):
                            await send({"type": "http.response.body", "body": chunk, "more_body": True})
                with anyio.fail_after(self.send_timeout_s):
                    await send({"type": "http.response.body", "body": b"", "more_body": False})
            except TimeoutError:
                log.warning("%s: client too slow (a chunk took over %.1f s); dropped", scope["path"],
                            self.send_timeout_s)
            except OSError:  # the client went while a chunk was on its way
                pass
            finally:
                group.cancel_scope.cancel()
                aclose = getattr(self.chunks, "aclose", None)
                if aclose is not None:
                    with anyio.CancelScope(shield=True):
                        await aclose()

    async def _until_ended(self, feeding: anyio.CancelScope) -> None:
        await self.ends_with.wait()
        feeding.cancel()
