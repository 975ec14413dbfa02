"""The print in the formats AFIS and ID systems ingest: WSQ, ISO/IEC 19794-4 and -2, ANSI/NIST-ITL."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from appliance.api.auth import requires
from appliance.api.captures import CaptureId
from appliance.api.downloads import NOT_MODIFIED, binary_response, conditional, stored_capture
from appliance.api.schemas import DOWNLOADS_BUSY, Verification, problems
from appliance.interchange import nbis_engine
from appliance.interchange.matching import minutiae_of, verify
from appliance.storage.interchange_files import (
    INTERCHANGE_FORMATS,
    StoredPrint,
    fingerprint_bytes,
    read_print,
    template_bytes,
    transaction_bytes,
)
from appliance.storage.results import artifact_bytes
from appliance.storage.store import capture_time

router = APIRouter(
    tags=["interchange"], dependencies=[requires("reader")],
    responses={**problems(401, 403, 404, 409, 422, 500), **DOWNLOADS_BUSY},
)


def attachment(filename: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{filename}"'}


def stored_print(request: Request, capture_id: str) -> StoredPrint:
    service = stored_capture(request, capture_id)
    return read_print(lambda name: service.store.read_bytes(capture_id, f"results/{name}"),
                      source_file=f"{capture_id}.zip", captured_utc=capture_time(capture_id))


@router.get(
    "/v1/captures/{capture_id}/fingerprint",
    response_class=Response,
    responses={200: binary_response("image/png", "image/x-wsq", "application/octet-stream", "image/tiff"),
               **NOT_MODIFIED, **problems(400)},
    summary="The 500 ppi print: png, wsq (FBI WSQ, 0.75 bpp), iso19794-4 (finger image record), npy, tiff",
)
def get_fingerprint(
    capture_id: CaptureId,
    request: Request,
    format: Annotated[Literal["png", "wsq", "iso19794-4", "npy", "tiff"], Query(description="File format")] = "npy",
) -> Response:
    service = stored_capture(request, capture_id)

    def build():
        if format in INTERCHANGE_FORMATS:
            media_type, suffix = INTERCHANGE_FORMATS[format]
            stored = stored_print(request, capture_id)
            body = fingerprint_bytes(stored, format, service.config.interchange)
            return body, media_type, attachment(stored.file_stem + suffix)
        body, media_type, headers = artifact_bytes(
            lambda name: service.store.read_bytes(capture_id, f"results/{name}"), "fingerprint", format)
        return body, media_type, {**headers, **attachment(f"{capture_id}-fingerprint.{format}")}

    return conditional(request, f'"{capture_id}.fingerprint.{format}"', build)


@router.get(
    "/v1/captures/{capture_id}/template",
    response_class=Response,
    responses={200: binary_response("application/octet-stream"), **NOT_MODIFIED},
    summary="The ISO/IEC 19794-2:2005 minutiae template of the print (MINDTCT); 422 no_minutiae if it has none",
)
def get_template(
    capture_id: CaptureId,
    request: Request,
    format: Annotated[Literal["iso19794-2"], Query(description="Template format")] = "iso19794-2",
) -> Response:
    def build():
        stored = stored_print(request, capture_id)
        media_type, suffix = INTERCHANGE_FORMATS[format]
        return template_bytes(stored, request.app.state.service.config.interchange), media_type, attachment(stored.file_stem + suffix)

    return conditional(request, f'"{capture_id}.template.{format}"', build)


@router.get(
    "/v1/captures/{capture_id}/transaction.an2",
    response_class=Response,
    responses={200: binary_response("application/octet-stream"), **NOT_MODIFIED},
    summary="ANSI/NIST-ITL 1-2011 transaction: Type-1, Type-2 (subject), Type-14 (WSQ print)",
)
def get_transaction(capture_id: CaptureId, request: Request) -> Response:
    service = stored_capture(request, capture_id)

    def build():
        body = transaction_bytes([stored_print(request, capture_id)], service.config.interchange,
                                 control_number=capture_id)
        return body, INTERCHANGE_FORMATS["an2"][0], attachment(f"{capture_id}.an2")

    return conditional(request, f'"{capture_id}.an2"', build)


REFERENCE_BODY = {"requestBody": {"required": True, "description": "The reference: a PNG or WSQ print at 500 ppi, "
                                  "or an ISO/IEC 19794-2:2005 minutiae template, as the raw body.",
                                  "content": {m: {"schema": {"type": "string", "format": "binary"}}
                                              for m in ("image/png", "image/x-wsq", "application/octet-stream")}}}


@router.post(
    "/v1/captures/{capture_id}/verify",
    response_model=Verification,
    dependencies=[requires("operator")],
    openapi_extra=REFERENCE_BODY,
    responses=problems(400, 413, 503),
    summary="Compare the capture's print with a reference print or template (Bozorth3)",
)
async def verify_capture(capture_id: CaptureId, request: Request) -> dict:
    """400 names the reference when it is not a 500 ppi PNG/WSQ print or a 19794-2 template, or shows no fingerprint."""
    stored_capture(request, capture_id)
    data = await request.body()

    def compare() -> dict:
        reference, kind = minutiae_of(data, what="reference")
        probe = nbis_engine.minutiae(stored_print(request, capture_id).image)
        threshold = request.app.state.service.config.quality.match_threshold
        return {"capture": capture_id, "reference": kind, **verify(probe, reference, threshold=threshold)}

    return await run_in_threadpool(compare)
