"""The serial controller in the service: retried opens leave no heartbeat threads behind,
and the status reports the controller once."""

from __future__ import annotations

import threading

import pytest
from led_helpers import FAST_LINK, serial_rig_config

from appliance.config import AppConfig
from appliance.errors import CameraUnavailable
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.hardware.interfaces import Camera
from appliance.hardware.protocol_leds import ProtocolLedController, SerialTransport
from tests.inprocess_server import build_service


def keeper_threads() -> int:
    return sum(thread.name == "led-link" for thread in threading.enumerate())


class AbsentCamera(Camera):
    """A camera whose every open fails, as when it is unplugged."""

    name = "absent"
    bit_depth = 8
    shape = (4, 4)

    def open(self) -> None:
        raise CameraUnavailable("no camera on /dev/video0")

    def close(self) -> None:
        pass

    def grab(self, *, not_before_s: float, timeout_s: float):
        raise AssertionError("never opened")


@pytest.fixture
def emulator():
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=7)) as emulator:
        yield emulator


@pytest.fixture
def serial_config(emulator, tmp_path) -> AppConfig:
    return serial_rig_config(emulator.port, tmp_path)


def test_opening_an_open_link_keeps_one_keeper_thread(emulator):
    controller = ProtocolLedController(SerialTransport(emulator.port), FAST_LINK)
    before = keeper_threads()
    try:
        for _ in range(3):
            controller.open()
        assert keeper_threads() == before + 1
        assert controller.status()["link"] == "up"
    finally:
        controller.close()
    assert keeper_threads() == before


def test_a_failing_camera_open_closes_the_leds_before_the_retry(serial_config):
    service = build_service(serial_config, camera=AbsentCamera())
    before = keeper_threads()
    for _ in range(3):
        assert not service._open_hardware()
        assert service.fault["type"] == "camera_unavailable"
        assert service.leds.status()["link"] == "closed"
    assert keeper_threads() == before


def test_the_status_reports_the_controllers_identity_and_link_once(serial_config):
    service = build_service(serial_config)
    with service.leds:
        controller = service.status()["controller"]
    assert controller["serial_number"] == "EMU-0001" and controller["link"] == "up"
    assert "info" not in controller  # identity is merged in, not repeated inside


class FlickeringAbsentCamera(AbsentCamera):
    """An unplugged camera whose open fails in words that change from retry to retry, as the
    OS words a vanished device node."""

    def __init__(self) -> None:
        self.opens = 0

    def open(self) -> None:
        self.opens += 1
        words = ("No such file or directory", "Resource temporarily unavailable")[self.opens % 2]
        raise CameraUnavailable(f"/dev/video0: {words}")


def test_one_fault_in_changing_words_is_logged_once(serial_config, caplog):
    service = build_service(serial_config, camera=FlickeringAbsentCamera())
    with caplog.at_level("DEBUG", logger="appliance"):
        for _ in range(4):
            assert not service._open_hardware()
    errors = [r for r in caplog.records if r.getMessage().startswith("rig fault") and r.levelname == "ERROR"]
    assert len(errors) == 1
    assert service.fault["detail"] == "/dev/video0: No such file or directory"  # the status has the latest words
