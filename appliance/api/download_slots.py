"""A bound on the file downloads built and sent at once.

A file download (a capture's zip, a frame, an artifact, a print, a template, a
transaction, a WS-BD payload) is built whole in memory on a worker thread; Starlette runs a
synchronous route on one of 40. Sixty concurrent zips of a 1.3 MP capture took the daemon
to about 1 GB, and every route waiting on those threads stalled. ``DownloadSlots`` lets
``slots`` of them through at once; the others wait their turn on the event loop, holding
no thread, until ``wait_s`` has passed (then ``busy`` answers them: by default a 503 with
Retry-After), their client hangs up, or the daemon stops.

A slot is held while the file is sent, so a client that reads slowly would hold it for as
long as it likes: the whole answer must reach the client within ``send_timeout_s`` plus a
second per ``MIN_BYTES_PER_S`` of it, or the connection is cut. The answer is sent in
pieces of ``PIECE_BYTES``, each after the socket has taken the last: one message of a whole
file would otherwise be copied into the server's buffer at once, whether or not its
client ever reads it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Awaitable, Callable

import anyio
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from appliance.api.problems import loggable, refuse
from appliance.api.routes import matching_route
from appliance.api.wsbd import routes as wsbd_routes
from appliance.errors import ApplianceError, DownloadsBusy

log = logging.getLogger("appliance.downloads")

# The routes whose answer is a file built in memory (WS-BD's download info is not).
DOWNLOAD_ROUTES = frozenset({
    "get_zip", "get_frame", "get_depth", "get_artifact", "get_fingerprint", "get_template", "get_transaction",
    "get_enrolment_transaction", "wsbd_download", "wsbd_thumbnail",
})
# A client must take an answer at this rate at least, after ``send_timeout_s``.
MIN_BYTES_PER_S = 100_000
PIECE_BYTES = 256 * 1024


class DownloadCut(Exception):
    """The answer was cut short: its client read too slowly, or the daemon is stopping."""


def takes_a_slot(scope: Scope) -> bool:
    """Whether this request is a file download. WS-BD checks keys in its routes, not in
    ``Authenticate``: a WS-BD request without a valid key is answered there, at once."""
    route = matching_route(scope)
    if route is None or route.name not in DOWNLOAD_ROUTES:
        return False
    return wsbd_routes.route_key_refusal(scope, route) is None


class DownloadSlots:
    def __init__(self, app: ASGIApp, *, slots: int, wait_s: float, send_timeout_s: float,
                 busy: Callable[[ApplianceError, Scope, Receive, Send], Awaitable[None]] = refuse) -> None:
        self.app = app
        self.wait_s = wait_s
        self.send_timeout_s = send_timeout_s
        self.busy = busy
        self.slots = anyio.CapacityLimiter(slots)  # bound to the server's event loop at first use

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("GET", "HEAD") or not takes_a_slot(scope):
            await self.app(scope, receive, send)
            return
        holder = object()
        outcome, received = await self._wait_for_slot(holder, receive, scope["app"].state.streams_end)
        if outcome == "gone":
            return  # nobody to answer
        if outcome != "slot":
            why = ("the daemon is stopping" if outcome == "stopping" else
                   f"{int(self.slots.total_tokens)} downloads are being prepared and sent")
            busy = DownloadsBusy(f"{why}; ask again shortly", retry_after_s=max(1, round(self.wait_s)))
            await self.busy(busy, scope, receive, send)
            return

        async def receive_again() -> Message:  # what the wait took from the client first
            return received.pop(0) if received else await receive()

        try:
            await self.app(scope, receive_again, self._paced(send, scope["app"].state.streams_end))
        except DownloadCut as exc:  # the answer is cut short: the server closes the connection
            log.warning("%s: %s; the download was cut short", loggable(scope["path"]), exc)
        finally:
            self.slots.release_on_behalf_of(holder)

    async def _wait_for_slot(self, holder: object, receive: Receive, stopping) -> tuple[str, list[Message]]:
        """Wait for a slot for ``holder``; how the wait ended ("slot", "busy", "gone": the
        client hung up, "stopping") and the client's messages it read meanwhile."""
        outcome, received = "busy", []
        async with anyio.create_task_group() as group:

            async def take_slot() -> None:
                nonlocal outcome
                with anyio.move_on_after(self.wait_s):
                    await self.slots.acquire_on_behalf_of(holder)
                    outcome = "slot"
                group.cancel_scope.cancel()

            async def until_gone() -> None:
                nonlocal outcome
                while (message := await receive())["type"] != "http.disconnect":
                    received.append(message)
                outcome = "gone" if outcome != "slot" else outcome
                group.cancel_scope.cancel()

            async def until_stopping() -> None:
                nonlocal outcome
                await stopping.wait()
                outcome = "stopping" if outcome != "slot" else outcome
                group.cancel_scope.cancel()

            for task in (take_slot, until_gone, until_stopping):
                group.start_soon(task)
        return outcome, received  # a slot is held only when it says so: a cancelled acquire takes none

    def _paced(self, send: Send, stopping) -> Send:
        """``send``, in pieces, each within the time the answer so far may take."""
        started, sent = time.monotonic(), 0

        async def send_in_time(message: Message) -> None:
            nonlocal sent
            if message["type"] != "http.response.body":
                await send(message)
                return
            body, more = message.get("body", b""), message.get("more_body", False)
            pieces = [body[at:at + PIECE_BYTES] for at in range(0, len(body), PIECE_BYTES)] or [b""]
            for index, piece in enumerate(pieces):
                sent += len(piece)
                allowed_s = started + self.send_timeout_s + sent / MIN_BYTES_PER_S - time.monotonic()
                last = index == len(pieces) - 1
                try:
                    with anyio.fail_after(max(allowed_s, 0.0)):
                        await _unless(stopping, send({"type": "http.response.body", "body": piece,
                                                      "more_body": more or not last}))
                except TimeoutError:
                    raise DownloadCut(f"its client took {sent} bytes in over "
                                      f"{time.monotonic() - started:.0f} s") from None

        return send_in_time


async def _unless(stopping, step: Awaitable[None]) -> None:
    """Await ``step``, unless ``stopping`` is set first: then ``DownloadCut``."""
    async with anyio.create_task_group() as group:

        async def until_stopping() -> None:
            await stopping.wait()
            group.cancel_scope.cancel()

        group.start_soon(until_stopping)
        await step
        group.cancel_scope.cancel()
        return
    raise DownloadCut("the daemon is stopping")
