"""Capture jobs: submit, list, poll, cancel, delete."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Path, Query, Request, Response
from pydantic import BeforeValidator

from appliance.api.auth import requires
from appliance.api.schemas import CaptureBody, CaptureJob, CapturePage, decimal_digits, problems
from appliance.interchange.fingers import finger_position
from appliance.service.jobs import CaptureRequest
from appliance.storage.store import CAPTURE_ID

router = APIRouter(tags=["captures"], responses=problems(401, 422, 500, 503))
CaptureId = Annotated[str, Path(description="Capture id, e.g. 20260101T120000Z-0123abcd; anything else is 404.")]


def job_body(record: dict, request: Request) -> dict:
    return {**record, "url": str(request.url_for("get_capture", capture_id=record["id"]))}


@router.post(
    "/v1/captures",
    status_code=202,
    response_model=CaptureJob,
    dependencies=[requires("operator")],
    responses={202: {"headers": {"Location": {"description": "URL of the job", "schema": {"type": "string"}}}},
               **problems(400, 403, 409, 413, 507),
               429: {**problems(429)[429], "headers": {"Retry-After": {
                   "description": "Seconds until a place in the queue is likely", "schema": {"type": "integer"}}}}},
    summary="Queue a capture",
)
def post_capture(
    request: Request, response: Response, body: Annotated[CaptureBody | None, Body()] = None
) -> dict:
    """One capture runs at a time; a few more may wait. 409 if the rig has a fault, 429 if the queue is full."""
    body = body or CaptureBody()
    job = request.app.state.service.submit(
        CaptureRequest(leds=body.leds, label=body.label, exposure_us=body.exposure_us,
                       finger=finger_position(body.finger), subject=body.subject)
    )
    record = job_body(job.to_record(), request)
    response.headers["Location"] = record["url"]
    return record


@router.get("/v1/captures", response_model=CapturePage, dependencies=[requires("reader")],
            responses=problems(403), summary="List captures, newest first")
def list_captures(
    request: Request,
    limit: Annotated[int, Query(ge=1, le=100, description="Captures per page."), BeforeValidator(decimal_digits)] = 20,
    before: Annotated[
        str | None, Query(pattern=f"^{CAPTURE_ID.pattern}$", description="Cursor: list captures older than this id.")
    ] = None,
) -> dict:
    records, cursor = request.app.state.service.list_jobs(limit=limit, before=before)
    next_url = str(request.url.include_query_params(before=cursor)) if cursor else None
    return {"items": [job_body(r, request) for r in records], "next": next_url}


@router.get("/v1/captures/{capture_id}", response_model=CaptureJob, dependencies=[requires("reader")],
            responses=problems(403, 404), summary="A capture job")
def get_capture(capture_id: CaptureId, request: Request) -> dict:
    return job_body(request.app.state.service.job(capture_id), request)


@router.delete("/v1/captures/{capture_id}", status_code=204, response_class=Response,
               dependencies=[requires("operator")], responses=problems(403, 404, 409), summary="Delete a capture")
def delete_capture(capture_id: CaptureId, request: Request) -> Response:
    """Removes every file of the capture; 409 while it is queued or running (cancel it first)."""
    request.app.state.service.delete(capture_id)
    return Response(status_code=204)


@router.post("/v1/captures/{capture_id}/cancel", response_model=CaptureJob, dependencies=[requires("operator")],
             responses=problems(403, 404, 409), summary="Cancel a queued or running capture")
def cancel_capture(capture_id: CaptureId, request: Request) -> dict:
    """A queued capture is cancelled at once, a running one before its next frame or during
    reconstruction; the answer shows the job before it stops. 409 `cancel_too_late` once the job
    is storing its results (it will succeed), 409 `rig_busy` for a finished one."""
    return job_body(request.app.state.service.cancel(capture_id), request)
