"""The live preview (a JPEG, an MJPEG stream) and the placement guidance drawn from it.

Asking for any of them keeps the preview running for ``preview.idle_s``; the hardware
thread grabs frames only while someone asks and no capture runs.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator

from fastapi import APIRouter, Request, Response

from appliance.api.auth import requires
from appliance.api.schemas import Placement, problems
from appliance.api.streaming import LiveStream
from appliance.errors import PreviewUnavailable, QueueFull
from appliance.service.capture_service import CaptureService
from appliance.service.preview import PreviewFrame

router = APIRouter(tags=["preview"], dependencies=[requires("reader")])
# A frame older than this is not live; a request waits up to START_S for the preview to start.
FRESH_S = 1.0
START_S = 10.0  # the first frame of a simulated rig renders its scene: seconds on a busy board
BOUNDARY = "frame"


def _service(request: Request) -> CaptureService:
    return request.app.state.service


async def fresh_frame(service: CaptureService) -> PreviewFrame:
    """The latest preview frame, waiting up to ``START_S`` for the preview to start."""
    service.preview.watch()
    deadline = time.monotonic() + START_S
    while True:
        frame = service.preview.frame
        if frame is not None and time.monotonic() - frame.taken_s < FRESH_S:
            return frame
        if time.monotonic() > deadline:
            raise PreviewUnavailable(f"no preview frame: the rig is {service.rig_state}", retry_after_s=1)
        await asyncio.sleep(0.02)


@router.get("/v1/preview.jpg", response_class=Response, summary="The latest preview frame",
            responses={200: {"content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}},
                             "description": "A downscaled frame under the dimmed LEDs (display only)"},
                       **problems(401, 403, 500, 503)})
async def preview_jpeg(request: Request) -> Response:
    """503 `preview_unavailable` while a capture holds the camera or the rig has a fault."""
    frame = await fresh_frame(_service(request))
    return Response(frame.jpeg, media_type="image/jpeg",
                    headers={"Cache-Control": "no-store", "X-Preview-Frame": str(frame.sequence)})


async def mjpeg_parts(service: CaptureService, first: PreviewFrame) -> AsyncIterator[bytes]:
    """Each new frame as a multipart part; while a capture runs, nothing (the stream waits)."""
    period_s = 1.0 / service.config.preview.frame_rate_hz
    frame, sent = first, 0
    while True:
        service.preview.watch()
        if frame is not None and frame.sequence != sent:
            sent = frame.sequence
            yield (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(frame.jpeg)}\r\n"
                   f"X-Preview-Frame: {frame.sequence}\r\n\r\n").encode() + frame.jpeg + b"\r\n"
        await asyncio.sleep(period_s / 2)
        frame = service.preview.frame


@router.get("/v1/preview.mjpeg", response_class=Response, summary="The live preview as an MJPEG stream",
            responses={200: {"content": {f"multipart/x-mixed-replace; boundary={BOUNDARY}": {
                                 "schema": {"type": "string", "format": "binary"}}},
                             "description": "One JPEG part per preview frame, until the client goes"},
                       **problems(401, 403, 429, 500, 503)})
async def preview_mjpeg(request: Request) -> Response:
    """A client that takes longer than `preview.send_timeout_s` for one frame is dropped;
    at most `preview.max_stream_clients` streams at once (429 beyond)."""
    service = _service(request)
    state = request.app.state
    limit = service.config.preview.max_stream_clients
    if state.mjpeg_clients >= limit:
        raise QueueFull(f"{limit} preview streams are open already", retry_after_s=2)
    # Taken before the wait for a first frame: clients arriving while an idle preview starts
    # must see this one (30 at once all got a stream of 8 when counted later).
    state.mjpeg_clients += 1
    try:
        first = await fresh_frame(service)
    except BaseException:
        state.mjpeg_clients -= 1
        raise

    def release() -> None:
        state.mjpeg_clients -= 1

    return LiveStream(mjpeg_parts(service, first), media_type=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
                      send_timeout_s=service.config.preview.send_timeout_s, ends_with=request.app.state.streams_end,
                      on_close=release)


@router.get("/v1/placement", response_model=Placement, responses=problems(401, 403, 500, 503),
            summary="Placement guidance from the live preview")
async def placement(request: Request) -> dict:
    """The guidance code and text for the latest preview frame, and the figures behind it."""
    service = _service(request)
    frame = await fresh_frame(service)
    current = service.preview.placement
    if current is None or current.sequence < frame.sequence:
        raise PreviewUnavailable("no placement yet", retry_after_s=1)
    return current.to_record()
