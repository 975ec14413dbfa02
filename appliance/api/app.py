"""The REST API: thin routes over the capture service."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import Body, FastAPI, Query, Request, Response


from appliance import __version__
from appliance.api.problems import install_problem_handlers
from appliance.api.schemas import PROBLEM_RESPONSE, CaptureBody, CaptureJob, Status
from appliance.errors import RigBusy
from appliance.service.capture_service import CaptureService
from appliance.service.jobs import CaptureRequest
from appliance.storage.results import ARTIFACTS, artifact_bytes
from appliance.storage.store import check_capture_id

ArtifactName = Literal["depth", "normals", "albedo", "confidence", "mask", "ridges", "fingerprint"]
assert set(ArtifactName.__args__) == set(ARTIFACTS)  # type: ignore[attr-defined]

ERRORS = {code: PROBLEM_RESPONSE for code in (400, 404, 409, 422, 429, 500, 503)}


def create_app(service: CaptureService) -> FastAPI:
    app = FastAPI(
        title="Fingerprint capture appliance",
        version=__version__,
        description="Contactless 3D fingerprint capture: photometric stereo on a ring of LEDs.",
        responses={422: PROBLEM_RESPONSE, 500: PROBLEM_RESPONSE},
    )
    install_problem_handlers(app)

    def job_body(record: dict, request: Request) -> dict:
        return {**record, "url": str(request.url_for("get_capture", capture_id=record["id"]))}

    @app.get("/healthz", include_in_schema=True, tags=["service"])
    def healthz() -> dict:
        return {"status": "ok" if service.hardware_alive else "degraded"}

    @app.get("/v1/status", response_model=Status, tags=["service"])
    def status() -> dict:
        return service.status()

    @app.post(
        "/v1/captures", status_code=202, response_model=CaptureJob, tags=["captures"], responses=ERRORS
    )
    def post_capture(request: Request, response: Response, body: Annotated[CaptureBody | None, Body()] = None) -> dict:
        body = body or CaptureBody()
        job = service.submit(CaptureRequest(leds=body.leds, label=body.label))
        record = job_body(job.to_record(), request)
        response.headers["Location"] = record["url"]
        return record

    @app.get("/v1/captures/{capture_id}", response_model=CaptureJob, tags=["captures"], responses=ERRORS)
    def get_capture(capture_id: str, request: Request) -> dict:
        return job_body(service.job(check_capture_id(capture_id)), request)

    @app.get(
        "/v1/captures/{capture_id}/{artifact}",
        tags=["captures"],
        responses={200: {"content": {"application/octet-stream": {}, "image/png": {}, "image/tiff": {}}}, **ERRORS},
        response_class=Response,
    )
    def get_artifact(
        capture_id: str,
        artifact: ArtifactName,
        format: Annotated[Literal["npy", "png", "tiff"], Query(description="File format")] = "npy",
    ) -> Response:
        record = service.job(check_capture_id(capture_id))
        if record["state"] != "succeeded":
            raise RigBusy(f"capture {capture_id} is {record['state']}; it has no results")
        folder = service.store.path(capture_id) / "results"
        body, media_type, headers = artifact_bytes(folder, artifact, format)
        return Response(body, media_type=media_type, headers=headers)

    return app



