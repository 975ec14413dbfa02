"""Health, status and metrics of the daemon."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import PlainTextResponse

from appliance.api.auth import requires
from appliance.api.schemas import Health, Status, problem_response, problems
from appliance.errors import HardwareThreadDead

router = APIRouter(tags=["service"])
PROMETHEUS_TEXT = "text/plain; version=0.0.4; charset=utf-8"


@router.get(
    "/healthz",
    response_model=Health,
    responses={503: problem_response("The hardware thread is dead or stuck"), **problems(500)},
    summary="Liveness for systemd and load checks (no key needed)",
)
async def healthz(request: Request) -> dict:
    service = request.app.state.service
    if not service.hardware_alive:
        raise HardwareThreadDead("the hardware thread is not running or is stuck")
    return {"status": "fault" if service.rig_state == "fault" else "ok", "hardware_thread": "alive"}


# async: status is built from in-memory state only, so it answers on the event loop even
# when every worker thread is busy with downloads and the pipeline holds the GIL.
@router.get("/v1/status", response_model=Status, dependencies=[requires("reader")],
            responses=problems(401, 403, 500), summary="Rig, devices, calibration, store and versions")
async def status(request: Request) -> dict:
    return request.app.state.service.status()


@router.get(
    "/metrics",
    response_class=PlainTextResponse,
    dependencies=[requires("reader")],
    responses={200: {"content": {PROMETHEUS_TEXT: {"schema": {"type": "string"}}}}, **problems(401, 403, 500)},
    summary="Prometheus metrics: captures by outcome, stage durations, controller counters",
)
async def metrics(request: Request) -> PlainTextResponse:
    return PlainTextResponse(request.app.state.service.metrics.render(), media_type=PROMETHEUS_TEXT)
