"""Enrolments: collect one accepted print per finger of a subject, then one transaction."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Path, Request, Response

from appliance.api.auth import requires
from appliance.api.captures import job_body
from appliance.api.interchange_routes import attachment
from appliance.api.schemas import DOWNLOADS_BUSY, AttemptBody, CaptureJob, Enrolment, EnrolmentBody, problems
from appliance.interchange.fingers import finger_position
from appliance.service.enrolments import EnrolmentService
from appliance.storage.interchange_files import INTERCHANGE_FORMATS

router = APIRouter(tags=["enrolments"], responses=problems(401, 403, 422, 500, 503))
EnrolmentId = Annotated[str, Path(description="Enrolment id, e.g. 20260101T120000Z-0123abcd; anything else is 404.")]


def enrolments(request: Request) -> EnrolmentService:
    return request.app.state.enrolments


def enrolment_body(view: dict, request: Request) -> dict:
    return {**view, "url": str(request.url_for("get_enrolment", enrolment_id=view["id"]))}


@router.post("/v1/enrolments", status_code=201, response_model=Enrolment, dependencies=[requires("operator")],
             responses={201: {"headers": {"Location": {"description": "URL of the enrolment",
                                                       "schema": {"type": "string"}}}},
                        **problems(400, 413)},
             summary="Start an enrolment")
def post_enrolment(body: EnrolmentBody, request: Request, response: Response) -> dict:
    """Lists the fingers to collect and how many attempts each may take; ``next`` says what to capture."""
    view = enrolments(request).create(subject=body.subject, fingers=[finger_position(f) for f in body.fingers],
                                      attempts=body.attempts)
    record = enrolment_body(view, request)
    response.headers["Location"] = record["url"]
    return record


@router.get("/v1/enrolments/{enrolment_id}", response_model=Enrolment, dependencies=[requires("reader")],
            responses=problems(404), summary="An enrolment's progress")
def get_enrolment(enrolment_id: EnrolmentId, request: Request) -> dict:
    return enrolment_body(enrolments(request).get(enrolment_id), request)


@router.delete("/v1/enrolments/{enrolment_id}", status_code=204, response_class=Response,
               dependencies=[requires("operator")], responses=problems(404, 409),
               summary="Delete an enrolment and every capture taken for it")
def delete_enrolment(enrolment_id: EnrolmentId, request: Request) -> Response:
    enrolments(request).delete(enrolment_id)
    return Response(status_code=204)


@router.post("/v1/enrolments/{enrolment_id}/captures", status_code=202, response_model=CaptureJob,
             dependencies=[requires("operator")],
             responses={202: {"headers": {"Location": {"description": "URL of the capture job",
                                                       "schema": {"type": "string"}}}},
                        **problems(400, 404, 409, 413, 429)},
             summary="Capture the next finger of the enrolment")
def post_attempt(enrolment_id: EnrolmentId, request: Request, response: Response,
                 body: Annotated[AttemptBody | None, Body()] = None) -> dict:
    """Queues a capture of the finger ``next`` names; 409 while the previous attempt runs or once complete."""
    body = body or AttemptBody()
    record = job_body(enrolments(request).submit_attempt(enrolment_id, leds=body.leds, exposure_us=body.exposure_us),
                      request)
    response.headers["Location"] = record["url"]
    return record


@router.get("/v1/enrolments/{enrolment_id}/transaction.an2", response_class=Response,
            dependencies=[requires("reader")],
            responses={200: {"description": "The transaction",
                             "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
                       **problems(404, 409), **DOWNLOADS_BUSY},
            summary="One ANSI/NIST-ITL transaction with the best print of every finger; 409 until complete")
def get_enrolment_transaction(enrolment_id: EnrolmentId, request: Request) -> Response:
    body = enrolments(request).transaction(enrolment_id)
    return Response(body, media_type=INTERCHANGE_FORMATS["an2"][0], headers=attachment(f"{enrolment_id}.an2"))
