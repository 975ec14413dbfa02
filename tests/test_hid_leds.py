"""The HID backend against a fake device with hidapi's method names (no device is present)."""

from __future__ import annotations

import time

import pytest
from led_helpers import FAST_LINK, WATCHDOG_S, wait_until

from firmware_protocol import Command

from appliance.errors import ControllerTimeout, ControllerUnavailable
from appliance.hardware.emulator import FakeHidApi, FakeHidDevice, FirmwareIdentity
from appliance.hardware.protocol_leds import HidTransport, ProtocolLedController
from appliance.hardware.protocol_leds.discovery import list_hid_devices

VID, PID = 0x1209, 0x4C44


class RecordingHidApi(FakeHidApi):
    """Keeps every report the host wrote, to check their shape."""

    def __init__(self, *devices: FakeHidDevice) -> None:
        super().__init__(*devices)
        self.reports: list[bytes] = []

    def device(self):
        handle = super().device()
        write = handle.write

        def recording_write(buff) -> int:
            self.reports.append(bytes(buff))
            return write(buff)

        handle.write = recording_write
        return handle


def _controller(api, serial=None, report_id=0, report_size=64) -> ProtocolLedController:
    transport = HidTransport(VID, PID, serial, report_id=report_id, report_size=report_size, hid_api=api)
    return ProtocolLedController(transport, FAST_LINK, name="hid")


@pytest.mark.parametrize("report_id", [0, 3])
def test_commands_travel_in_fixed_size_reports(report_id: int) -> None:
    device = FakeHidDevice(VID, PID, identity=FirmwareIdentity(led_count=4), report_id=report_id,
                           watchdog_s=WATCHDOG_S)
    api = RecordingHidApi(device)
    with _controller(api, report_id=report_id) as controller:
        assert controller.info()["led_count"] == 4
        controller.set_led(4, 1.0)
        assert device.lit() == {4: 0xFFFF}
    assert device.lit() == {}
    assert api.reports and all(len(report) == 65 and report[0] == report_id for report in api.reports)


def test_small_reports_carry_a_frame_in_several_chunks() -> None:
    device = FakeHidDevice(VID, PID, report_size=8, watchdog_s=WATCHDOG_S)
    with _controller(FakeHidApi(device), report_size=8) as controller:
        assert controller.info()["serial_number"] == "EMU-0001"  # the INFO reply spans several reports
        controller.set_led(2, 0.25)
        assert device.lit() == {2: round(0.25 * 0xFFFF)}


def test_the_serial_number_selects_one_of_two_identical_controllers() -> None:
    first = FakeHidDevice(VID, PID, identity=FirmwareIdentity(serial_number="LR-1"))
    second = FakeHidDevice(VID, PID, identity=FirmwareIdentity(serial_number="LR-2"))
    with _controller(FakeHidApi(first, second), serial="LR-2") as controller:
        controller.set_led(1, 1.0)
        assert second.lit() == {1: 0xFFFF} and first.lit() == {}


def test_a_missing_device_is_reported_with_what_is_there() -> None:
    other = FakeHidDevice(0x046D, 0xC52B, identity=FirmwareIdentity(serial_number="MOUSE"))
    with pytest.raises(ControllerUnavailable, match="cannot open HID device 1209:4c44.*046d:c52b serial MOUSE"):
        _controller(FakeHidApi(other)).open()


def test_lost_acks_are_retried_once_executed_and_a_dead_device_times_out() -> None:
    device = FakeHidDevice(VID, PID, watchdog_s=WATCHDOG_S)
    with _controller(FakeHidApi(device)) as controller:
        device.faults.drop_replies = 1
        controller.set_led(3, 1.0)
        assert device.endpoint.firmware.executed.count(Command.SET_LED) == 1
        device.faults.drop_all_replies = True
        with pytest.raises(ControllerTimeout):
            controller.set_led(1, 1.0)
        assert device.lit() == {}


def test_unplug_fails_the_command_and_the_link_reconnects_on_replug() -> None:
    device = FakeHidDevice(VID, PID, watchdog_s=WATCHDOG_S)
    with _controller(FakeHidApi(device)) as controller:
        device.unplug()
        with pytest.raises(ControllerUnavailable):
            controller.set_led(1, 1.0)
        wait_until(lambda: controller.status()["link"] == "reconnecting")
        device.replug()
        wait_until(lambda: controller.status()["link"] == "up")
        controller.set_led(1, 1.0)
        assert device.lit() == {1: 0xFFFF}
        assert controller.status()["counters"]["reconnects"] == 1


def test_a_device_that_never_stops_sending_fails_to_open_in_bounded_time() -> None:
    class Chattering(FakeHidApi):
        def device(self):
            handle = super().device()
            handle.read = lambda size, timeout_ms: [1, 2, 3] + [0] * (size - 3)  # noise, every read
            return handle

    api = Chattering(FakeHidDevice(VID, PID, identity=FirmwareIdentity(led_count=4)))
    controller = _controller(api)
    started = time.monotonic()
    with pytest.raises((ControllerTimeout, ControllerUnavailable), match="GET_INFO"):
        controller.open()
    assert time.monotonic() - started < 2.0


def test_hid_devices_are_listed_with_ids_and_serials() -> None:
    devices = list_hid_devices(FakeHidApi(FakeHidDevice(VID, PID)))
    assert devices == [{"vid": VID, "pid": PID, "serial": "EMU-0001", "product": "LED ring controller",
                        "manufacturer": "Emulated", "path": "fake-hid-1209:4c44"}]
