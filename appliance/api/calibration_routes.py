"""The installed calibration: read it, or install a new one."""

from __future__ import annotations

import base64
import binascii

from fastapi import APIRouter, Request

from appliance.api.auth import requires
from appliance.api.schemas import Calibration, CalibrationBody, problems
from appliance.errors import InvalidCalibration
from appliance.storage.calibration import parse_gain_map

router = APIRouter(tags=["calibration"], responses=problems(401, 403, 422, 500))


@router.get("/v1/calibration", response_model=Calibration, dependencies=[requires("reader")],
            responses=problems(404), summary="The installed calibration and its age")
def get_calibration(request: Request) -> dict:
    return request.app.state.service.calibration.current()


@router.put("/v1/calibration", response_model=Calibration, dependencies=[requires("operator")],
            responses=problems(400, 413, 507), summary="Install a calibration (atomically replaces the current one)")
def put_calibration(body: CalibrationBody, request: Request) -> dict:
    service = request.app.state.service
    gain_maps = {}
    for name, encoded in body.gain_maps.items():
        try:
            data = base64.b64decode(encoded, validate=True)
        except (binascii.Error, ValueError):
            raise InvalidCalibration(f"gain map {name} is not valid base64") from None
        gain_maps[name] = parse_gain_map(name, data, service.camera.shape)
    return service.calibration.install(body.document.model_dump(), gain_maps)
