"""A controller with more channels than the ring has LEDs: captures use the ring's LEDs."""

from __future__ import annotations

import pytest
from firmware_protocol import Command
from led_helpers import serial_rig_config

from appliance import cli
from appliance.api.app import create_app
from appliance.api.auth import Authenticator
from appliance.config import AppConfig
from appliance.errors import BadInput
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.service.jobs import CaptureRequest, Job
from appliance.service.keys import KeyRing
from appliance.storage.store import new_capture_id
from tests.inprocess_server import build_service

RING_LEDS, CONTROLLER_CHANNELS = 7, 8


@pytest.fixture
def emulator():
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=CONTROLLER_CHANNELS)) as emulator:
        yield emulator


@pytest.fixture
def serial_config(emulator, tmp_path) -> AppConfig:
    return serial_rig_config(emulator.port, tmp_path)


def test_default_capture_lights_only_the_rings_leds(serial_config, emulator):
    service = build_service(serial_config)
    assert service._open_hardware()
    try:
        job = Job(id=new_capture_id(), request=CaptureRequest())
        service._execute(job)
    finally:
        service._close_hardware()
        service.pipeline.stop()
    assert job.state == "succeeded", job.error
    assert emulator.firmware.executed.count(Command.SET_LED) == 2 * RING_LEDS  # on and off, LED 1 to 7


def test_requests_and_the_schema_stop_at_the_rings_last_led(serial_config):
    service = build_service(serial_config)
    with service.leds:  # the controller now reports its own channel count
        assert service.leds.led_count == CONTROLLER_CHANNELS
        with pytest.raises(BadInput, match=f"LED 8 does not exist; the ring has LEDs 1 to {RING_LEDS}"):
            service.submit(CaptureRequest(leds=[1, 2, CONTROLLER_CHANNELS]))
        app = create_app(service, Authenticator(KeyRing(serial_config.api.keys_file), require_keys=False))
        leds = app.openapi()["components"]["schemas"]["CaptureBody"]["properties"]["leds"]["anyOf"][0]
    assert leds["items"]["maximum"] == RING_LEDS and leds["maxItems"] == RING_LEDS


def test_capture_command_refuses_a_missing_led_before_lighting_any(serial_config, emulator, tmp_path, capsys):
    config_file = tmp_path / "config.yaml"
    config_file.write_text(serial_config.model_dump_json(), encoding="utf-8")
    code = cli.main(["--config", str(config_file), "capture", "--out", str(tmp_path / "cap"), "--leds", "1,2,9"])
    assert code == 2
    assert "LED 9 does not exist; the ring has LEDs 1 to 7" in capsys.readouterr().err
    assert Command.SET_LED not in emulator.firmware.executed
    assert not (tmp_path / "cap").exists()
