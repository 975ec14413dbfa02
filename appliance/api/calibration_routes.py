"""The installed calibration: read it, install a new one, or remove it."""

from __future__ import annotations

import base64
import binascii

from fastapi import APIRouter, Request, Response

from appliance.api.auth import requires
from appliance.api.schemas import Calibration, CalibrationBody, problems
from appliance.errors import InvalidCalibration
from appliance.storage.calibration import parse_gain_map

router = APIRouter(tags=["calibration"], responses=problems(401, 403, 422, 500, 503))


@router.get("/v1/calibration", response_model=Calibration, dependencies=[requires("reader")],
            responses=problems(404), summary="The installed calibration and its age")
def get_calibration(request: Request) -> dict:
    return request.app.state.service.calibration.current()


@router.put("/v1/calibration", response_model=Calibration, dependencies=[requires("operator")],
            responses=problems(400, 413, 507),
            summary="Install a calibration (atomically replaces the current one); refused with 422 "
                    "invalid_calibration if it would make captures fail")
def put_calibration(body: CalibrationBody, request: Request) -> dict:
    service = request.app.state.service
    document = body.document.model_dump()
    if _deeper_than(document, MAX_DOCUMENT_DEPTH):  # its unknown fields are kept, and served back
        raise InvalidCalibration(f"the calibration document nests deeper than {MAX_DOCUMENT_DEPTH} levels")
    gain_maps = {}
    for name, encoded in body.gain_maps.items():
        try:
            data = base64.b64decode(encoded, validate=True)
        except (binascii.Error, ValueError):
            raise InvalidCalibration(f"gain map {name} is not valid base64") from None
        gain_maps[name] = parse_gain_map(name, data, service.camera.shape)
    for led in body.document.leds:
        if led.gain is not None and led.gain.removesuffix(".npy") not in gain_maps:
            raise InvalidCalibration(
                f"LED {led.led}: its gain {led.gain} is the gain map {led.gain.removesuffix('.npy')!r}, which "
                f"gain_maps does not hold (it holds {', '.join(map(repr, sorted(gain_maps))) or 'none'})")
    return service.install_calibration(document, gain_maps)


# A calibration record nests four levels (leds, an LED, its position); fields of newer
# records are kept as they come, so an unknown field could nest past what serialises.
MAX_DOCUMENT_DEPTH = 16


def _deeper_than(value, levels: int) -> bool:
    """Whether JSON ``value`` nests lists and objects more than ``levels`` deep (level by
    level, not recursively: the nesting is the caller's)."""
    layer = [value]
    for _ in range(levels + 1):
        layer = [inner for item in layer if isinstance(item, (dict, list))
                 for inner in (item.values() if isinstance(item, dict) else item)]
        if not layer:
            return False
    return True


@router.delete("/v1/calibration", status_code=204, dependencies=[requires("operator")], responses=problems(404),
               summary="Remove the installed calibration: captures use the configured rig again")
def delete_calibration(request: Request) -> Response:
    request.app.state.service.remove_calibration()
    return Response(status_code=204)
