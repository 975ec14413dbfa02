"""Downloads of a finished capture: artifacts, raw frames and the whole folder as a zip.

A stored capture never changes (it is written once, then only deleted), so its id, the
file and the format make a strong ``ETag`` without hashing anything.
"""

from __future__ import annotations

import json
import tempfile
import zipfile
from collections.abc import Iterator
from typing import IO, Annotated, Literal

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import BeforeValidator
from starlette.convertors import Convertor, register_url_convertor

from appliance.api.auth import requires
from appliance.api.captures import CaptureId
from appliance.api.schemas import DOWNLOADS_BUSY, decimal_digits, problems
from appliance.errors import NotFound, RigBusy
from appliance.service.capture_service import CaptureService
from appliance.storage import formats
from appliance.storage.results import ARTIFACTS, artifact_bytes
from appliance.storage.store import CaptureStore, check_capture_id

# Depth (also a point cloud) and the print (interchange_routes: also WSQ and ISO records) have
# routes of their own, so that each route's schema offers exactly the formats it serves.
OWN_ROUTES = ("depth", "fingerprint")
ArtifactName = Literal["normals", "albedo", "confidence", "mask", "ridges"]
assert set(ArtifactName.__args__) == set(ARTIFACTS) - set(OWN_ROUTES)  # type: ignore[attr-defined]
Format = Literal["npy", "tiff", "png"]
CHUNK_BYTES = 256 * 1024
ZIP_IN_MEMORY_BYTES = 128 * 1024 * 1024

ETAG_HEADERS = {
    "ETag": {"description": "Strong validator; send it back in If-None-Match", "schema": {"type": "string"}},
}
NOT_MODIFIED = {304: {"description": "Not modified (If-None-Match matched)"}}


def binary_response(*media_types: str) -> dict:
    return {"description": "The file", "headers": ETAG_HEADERS,
            "content": {m: {"schema": {"type": "string", "format": "binary"}} for m in media_types}}


class ArtifactConvertor(Convertor):
    """Matches the names of artifacts without a route of their own only, so ``POST .../cancel``
    is not taken for an artifact."""

    regex = "|".join(name for name in ARTIFACTS if name not in OWN_ROUTES)

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("artifact", ArtifactConvertor())

router = APIRouter(
    tags=["downloads"], dependencies=[requires("reader")],
    responses={**problems(401, 403, 404, 409, 422, 500), **DOWNLOADS_BUSY},
)


def stored_capture(request: Request, capture_id: str) -> CaptureService:
    """The service, once ``capture_id`` is known to be a finished, stored capture."""
    service: CaptureService = request.app.state.service
    record = service.job(check_capture_id(capture_id))
    if record["state"] != "succeeded":
        raise RigBusy(f"capture {capture_id} is {record['state']}; it has no results")
    return service


def _matches(request: Request, etag: str) -> bool:
    wanted = request.headers.get("if-none-match", "")
    return wanted.strip() == "*" or etag in (tag.strip().removeprefix("W/") for tag in wanted.split(","))


def conditional(request: Request, etag: str, build) -> Response:
    """``build()``'s body, or 304 when the client holds ``etag`` already.

    The tag is made from the request alone, and a capture never changes: a client holding
    the exact tag had it from a 200, and is answered without building (a template would
    cost MINDTCT again); a caller that can tell cheaply whether the file exists (a frame)
    does so before. ``If-None-Match: *`` claims no tag, so only building tells an artifact
    the capture lacks (404) or a print without minutiae (422) from one that exists."""
    wanted = request.headers.get("if-none-match", "").strip()
    if wanted != "*" and _matches(request, etag):
        return Response(status_code=304, headers={"ETag": etag})
    body, media_type, headers = build()
    if wanted == "*":
        return Response(status_code=304, headers={"ETag": etag})
    return Response(body, media_type=media_type, headers={**headers, "ETag": etag})


@router.get(
    "/v1/captures/{capture_id}/capture.zip",
    response_class=Response,
    responses={200: binary_response("application/zip"), **NOT_MODIFIED},
    summary="The whole capture folder (frames, results, record) as a zip",
)
def get_zip(capture_id: CaptureId, request: Request) -> Response:
    service = stored_capture(request, capture_id)
    etag = f'"{capture_id}.zip"'
    if _matches(request, etag):
        return Response(status_code=304, headers={"ETag": etag})
    # In memory up to a typical capture's size: a decrypted capture should not touch the disk.
    spool = tempfile.SpooledTemporaryFile(max_size=ZIP_IN_MEMORY_BYTES)
    try:
        write_zip(spool, service.store, capture_id)
    except BaseException:
        spool.close()
        raise
    spool.seek(0)
    return StreamingResponse(
        _chunks(spool), media_type=formats.MEDIA_TYPES["zip"],
        headers={"ETag": etag, "Content-Disposition": f'attachment; filename="{capture_id}.zip"'},
    )


def write_zip(target: IO[bytes], store: CaptureStore, capture_id: str, *, folder: str = "") -> None:
    """The stored files of a capture under ``folder`` (all by default), zipped into ``target``
    as ``<capture_id>/<path>``."""
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as archive:
        for name in store.files(capture_id):
            if name.startswith(folder):
                archive.writestr(f"{capture_id}/{name}", store.read_bytes(capture_id, name))


def _chunks(spool: IO[bytes]) -> Iterator[bytes]:
    """Stream the spooled zip; closing the generator (a client gone) closes and frees it."""
    try:
        while chunk := spool.read(CHUNK_BYTES):
            yield chunk
    finally:
        spool.close()


@router.get(
    "/v1/captures/{capture_id}/frames/{n}",
    response_class=Response,
    responses={200: binary_response("image/png", "application/octet-stream", "image/tiff"), **NOT_MODIFIED},
    summary="A raw frame at the camera's bit depth: LED n's frame, or the ambient frame for n = 0",
)
def get_frame(
    capture_id: CaptureId,
    request: Request,
    n: Annotated[int, Path(ge=0, le=64, description="LED number (from 1); 0 is the ambient frame."),
                 BeforeValidator(decimal_digits)],
    format: Annotated[Literal["png", "npy", "tiff"], Query(description="File format")] = "png",
) -> Response:
    service = stored_capture(request, capture_id)
    # Looked up before the tag is compared: a tag, even an exact one, is no frame the capture lacks.
    meta = json.loads(service.store.read_bytes(capture_id, "capture/capture.json"))
    images = {0: meta.get("ambient")} | {entry.get("led"): entry["image"] for entry in meta["leds"]}
    image = images.get(n)
    if image is None:
        present = sorted(k for k, name in images.items() if name is not None)
        raise NotFound(f"capture {capture_id} has no frame {n}; it has {present}")

    def build():
        data = service.store.read_bytes(capture_id, f"capture/{image}")
        if format == "png":
            return data, formats.MEDIA_TYPES["png"], {}
        pixels = formats.decode_png(data, what=image)
        return formats.encode_array(pixels, format), formats.MEDIA_TYPES[format], {}

    return conditional(request, f'"{capture_id}.frame{n}.{format}"', build)


def _artifact(request: Request, capture_id: str, artifact: str, format: str) -> Response:
    service = stored_capture(request, capture_id)

    def read(name: str) -> bytes:
        return service.store.read_bytes(capture_id, f"results/{name}")

    return conditional(request, f'"{capture_id}.{artifact}.{format}"', lambda: artifact_bytes(read, artifact, format))


@router.get(
    "/v1/captures/{capture_id}/depth",
    response_class=Response,
    responses={200: {**binary_response("application/octet-stream", "image/png", "image/tiff", "application/ply"),
                     "description": "Depth; as png with X-Depth-Offset-mm and X-Depth-Scale-mm"},
               **NOT_MODIFIED, **problems(400)},
    summary="Depth: npy and tiff float32, png 16-bit (offset and scale in headers), ply a point cloud",
)
def get_depth(
    capture_id: CaptureId,
    request: Request,
    format: Annotated[Literal["npy", "tiff", "png", "ply"], Query(description="File format")] = "npy",
) -> Response:
    return _artifact(request, capture_id, "depth", format)


@router.get(
    "/v1/captures/{capture_id}/{artifact:artifact}",
    response_class=Response,
    responses={200: binary_response("application/octet-stream", "image/png", "image/tiff"),
               **NOT_MODIFIED, **problems(400)},
    summary="A result: npy and tiff as float32 (or the mask's and ridges' 8 bits), png the 8-bit preview",
)
def get_artifact(
    capture_id: CaptureId,
    artifact: ArtifactName,
    request: Request,
    format: Annotated[Format, Query(description="File format")] = "npy",
) -> Response:
    return _artifact(request, capture_id, artifact, format)
