"""``GET /v1/events``: Server-Sent Events of job stages, placement and faults."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, Header, Request

from appliance.api.auth import requires
from appliance.api.schemas import problems
from appliance.api.streaming import LiveStream
from appliance.errors import QueueFull
from appliance.service.events import Subscription

router = APIRouter(tags=["service"])
KEEPALIVE_S = 15.0
SEND_TIMEOUT_S = 10.0
RECONNECT_MS = 2000

EVENT_KINDS = ["job", "placement", "rig", "fault", "auto_capture"]
# Before OpenAPI 3.2 (itemSchema), an event stream's schema describes one event.
EVENT_SCHEMA = {
    "type": "object",
    "required": ["event", "data"],
    "properties": {
        "event": {"type": "string", "enum": EVENT_KINDS},
        "data": {"type": "string", "contentMediaType": "application/json", "description": "One JSON object."},
        "id": {"type": "string", "pattern": "^[0-9]+$"},
        "retry": {"type": "integer"},
    },
}

EVENTS_DESCRIPTION = """A `text/event-stream` that does not end. Events (each `data` is one JSON object):

- `job`: a job changed (queued, each frame while `capturing`, `reconstructing`, `storing`, finished);
  the data is the job as `GET /v1/captures/{id}` gives it, without `url`.
- `placement`: the guidance from the live preview (as `GET /v1/placement`), while the preview runs.
- `rig`: the rig's state changed (`idle`, `capturing`, `processing`, `fault`, ...), with `fault`.
- `fault`: the rig has a fault (`type`, `detail`); captures are refused until it recovers.
- `auto_capture`: placement held `ready` and a capture was queued (`id`).

The first event is the current `rig` state. Events carry ids; a client that reconnects with
`Last-Event-ID` gets what it missed from a short history. A client that falls far behind is
dropped (it reconnects); a comment line every 15 s keeps proxies from closing the stream."""


async def event_stream(subscription: Subscription, first: bytes) -> AsyncIterator[bytes]:
    try:
        yield f"retry: {RECONNECT_MS}\n\n".encode() + first
        while True:
            try:
                event = await subscription.next(KEEPALIVE_S)
            except TimeoutError:
                yield b": keep-alive\n\n"
                continue
            if event is None:  # dropped for falling behind
                return
            yield event.sse()
    finally:
        subscription.close()


@router.get(
    "/v1/events",
    dependencies=[requires("reader")],
    responses={200: {"content": {"text/event-stream": {"schema": EVENT_SCHEMA}},
                     "description": "The event stream (the schema is that of each event)"},
               **problems(401, 403, 429, 500)},
    summary="Server-Sent Events: job stages, placement guidance, faults",
    description=EVENTS_DESCRIPTION,
)
async def events(
    request: Request,
    last_event_id: Annotated[str, Header(pattern="^[0-9]{0,18}$", description="Resume after this event id.")] = "",
) -> LiveStream:
    service = request.app.state.service
    limit = service.config.api.max_event_clients
    if service.events.subscriber_count >= limit:
        raise QueueFull(f"{limit} event clients are connected already", retry_after_s=5)
    subscription = service.events.subscribe(after_id=int(last_event_id) if last_event_id else None)
    rig = f"event: rig\ndata: {json.dumps({'rig': service.rig_state, 'fault': service.fault})}\n\n".encode()
    return LiveStream(event_stream(subscription, rig), media_type="text/event-stream", send_timeout_s=SEND_TIMEOUT_S,
                      ends_with=request.app.state.streams_end, headers={"X-Accel-Buffering": "no"})
