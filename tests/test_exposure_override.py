"""An exposure override: refused at once without exposure control, always undone after."""

from __future__ import annotations

import pytest

from appliance.api.app import create_app
from appliance.api.auth import Authenticator
from appliance.errors import CameraTimeout, ExposureUnsupported, FingerNotDetected
from appliance.hardware.simulated import SimulatedCamera
from appliance.service import capture_service
from appliance.service.jobs import CaptureRequest, Job
from appliance.service.keys import KeyRing
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service


class CameraThatCannotRestore(SimulatedCamera):
    """Takes an exposure override, then fails to go back to the configured exposure."""

    supports_exposure = True

    def __init__(self, world) -> None:
        super().__init__(world)
        self.exposures_us: list[float] = []

    def set_exposure_us(self, exposure_us: float) -> float:
        self.exposures_us.append(exposure_us)
        if len(self.exposures_us) > 1:
            raise CameraTimeout("camera sim: setting the exposure waited behind a blocked read")
        return exposure_us


def test_an_override_on_a_camera_without_exposure_control_is_bad_input(small_config):
    camera = small_config.camera.model_copy(update={"exposure_control": False})
    small_config = small_config.model_copy(update={"camera": camera})
    service = build_service(small_config)
    assert not service.camera.supports_exposure
    with pytest.raises(ExposureUnsupported, match="has no exposure control"):
        service.submit(CaptureRequest(exposure_us=5000))
    app = create_app(service, Authenticator(KeyRing(small_config.api.keys_file), require_keys=False))
    exposure = app.openapi()["components"]["schemas"]["CaptureBody"]["properties"]["exposure_us"]
    assert exposure["anyOf"] == [{"type": "null"}]  # the schema documents what is accepted


def test_a_failed_restore_does_not_hide_why_the_capture_failed(small_config, monkeypatch):
    service = build_service(small_config)
    camera = CameraThatCannotRestore(service.camera.world)
    service.camera = camera

    def no_finger(*args, **kwargs):
        raise FingerNotDetected("no finger in front of the camera")

    monkeypatch.setattr(capture_service, "run_capture", no_finger)
    job = Job(id=new_capture_id(), request=CaptureRequest(exposure_us=5000))
    service._execute(job)
    assert job.error["type"] == "finger_not_detected", job.error
    assert camera.exposures_us == [5000, small_config.camera.exposure_us]  # the restore was tried
