"""The real serial backend against the firmware emulator on a pseudo-terminal, through every fault."""

from __future__ import annotations

import time

import pytest
from led_helpers import FAST_LINK, WATCHDOG_S, wait_until

from firmware_protocol import Ack, Command, ErrorCode, Frame, Info, Status, encode_frame, encode_message

from appliance.errors import ControllerProtocolError, ControllerRefused, ControllerTimeout, ControllerUnavailable
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.hardware.protocol_leds import LinkSettings, ProtocolLedController, SerialTransport


@pytest.fixture
def emulator(tmp_path):
    # Opened through a by-id style link, as production configurations should.
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=5), watchdog_s=WATCHDOG_S,
                             link_path=tmp_path / "usb-LedRing_EMU-0001-if00") as emulator:
        yield emulator


def _controller(emulator: PtyFirmwareEmulator, settings: LinkSettings = FAST_LINK, **kwargs) -> ProtocolLedController:
    return ProtocolLedController(SerialTransport(emulator.port), settings, name="serial", **kwargs)


@pytest.fixture
def controller(emulator):
    controller = _controller(emulator)
    controller.open()
    yield controller
    controller.close()


def _counters(controller: ProtocolLedController) -> dict:
    return controller.status()["counters"]


def test_handshake_identifies_the_controller(controller, emulator) -> None:
    info = controller.info()
    assert info["serial_number"] == "EMU-0001" and info["led_count"] == 5 and info["protocol"] == "1.0"
    assert controller.led_count == 5
    assert info["firmware"] == "1.0.0" and controller.status()["link"] == "up"


def test_set_led_is_acknowledged_and_numbered_from_one(controller, emulator) -> None:
    before = time.monotonic()
    acknowledged = controller.set_led(1, 1.0)
    assert before < acknowledged <= time.monotonic()
    controller.set_led(5, 0.5)
    assert emulator.lit() == {1: 0xFFFF, 5: 0x8000}
    controller.all_off()
    assert emulator.lit() == {}


def test_out_of_range_requests_are_refused_before_the_wire(controller) -> None:
    with pytest.raises(ValueError, match="LEDs 1 to 5"):
        controller.set_led(0, 1.0)
    with pytest.raises(ValueError, match="outside"):
        controller.set_led(1, 1.5)


def test_close_switches_everything_off(emulator) -> None:
    controller = _controller(emulator)
    controller.open()
    controller.set_led(2, 1.0)
    controller.close()
    assert emulator.lit() == {}
    assert controller.status()["link"] == "closed"


def test_stale_input_is_flushed_before_the_handshake(emulator) -> None:
    stale = encode_message(1, Ack(Command.GET_INFO, Info(1, 0, (0, 0, 1), 5, 0, 1, "STALE").to_bytes()))

    class ReplyLeftFromLastSession(SerialTransport):
        # A reply still in flight from a previous session lands just after the port opens.
        def open(self) -> None:
            super().open()
            emulator.inject(stale)
            wait_until(lambda: self._port.in_waiting >= len(stale))

    controller = ProtocolLedController(ReplyLeftFromLastSession(emulator.port), FAST_LINK)
    controller.open()
    try:
        assert controller.info()["serial_number"] == "EMU-0001"
    finally:
        controller.close()


def test_incompatible_major_version_is_refused_clearly(emulator) -> None:
    emulator.firmware.identity.protocol_major = 2
    controller = _controller(emulator)
    with pytest.raises(ControllerUnavailable, match=r"speaks protocol 2\.0, this appliance speaks 1\.0.*update"):
        controller.open()
    assert controller.status()["link"] == "closed"


def test_fewer_leds_than_the_rig_needs_is_refused(emulator) -> None:
    controller = _controller(emulator, expected_led_count=7)
    with pytest.raises(ControllerUnavailable, match="drives 5 LEDs; the rig configuration expects 7"):
        controller.open()


def test_a_controller_that_comes_back_with_fewer_leds_is_not_taken(emulator) -> None:
    # Checked at the first handshake only, a reboot (or another controller on the port after
    # an unplug) that came back with fewer LEDs was taken as up: the status showed an idle
    # rig, and each capture failed on "LED 4 does not exist" as an internal error.
    controller = _controller(emulator, expected_led_count=5)
    with controller:
        emulator.firmware.identity.led_count = 3
        emulator.reboot()
        wait_until(lambda: controller.link_problem() is not None)
        assert "drives 3 LEDs; the rig configuration expects 5" in controller.link_problem().detail
        assert controller.status()["link"] in ("down", "reconnecting") and emulator.lit() == {}
        emulator.firmware.identity.led_count = 5
        emulator.reboot()  # a controller with enough LEDs on the port: booted as one
        wait_until(lambda: controller.status()["link"] == "up", timeout_s=5)
        controller.set_led(5, 1.0)
        assert emulator.lit() == {5: 0xFFFF}


def test_a_status_with_leds_beyond_the_controller_s_is_malformed(controller, emulator) -> None:
    honest_handle = emulator.firmware.handle

    def handle(frame: Frame, now_s: float) -> bytes:
        if frame.command == Command.GET_STATUS:
            status = Status(0, 2500, 0xFFFF_FFFF, 5)  # LEDs 1-32 lit on a controller of 5
            return encode_frame(Frame(frame.seq, Command.ACK, bytes([Command.GET_STATUS]) + status.to_bytes()))
        return honest_handle(frame, now_s)

    emulator.firmware.handle = handle
    with pytest.raises(ControllerProtocolError, match="LEDs beyond this controller's 5 reported lit"):
        controller.read_status()
    assert _counters(controller)["malformed_replies"] == 1


def test_malformed_info_is_a_clear_error_not_a_crash(emulator) -> None:
    emulator.firmware.identity.serial_number = "EMU\x01"
    with pytest.raises(ControllerProtocolError, match="not printable ASCII"):
        _controller(emulator).open()


def test_lost_acks_are_retried_with_the_same_seq_and_executed_once(controller, emulator) -> None:
    emulator.faults.drop_replies = 2
    controller.set_led(3, 1.0)
    assert emulator.lit() == {3: 0xFFFF}
    assert emulator.firmware.executed.count(Command.SET_LED) == 1
    assert _counters(controller)["retries"] == 2


def test_an_ack_that_never_comes_times_out_and_leaves_the_leds_off(controller, emulator) -> None:
    controller.set_led(2, 1.0)
    emulator.faults.drop_all_replies = True
    started = time.monotonic()
    with pytest.raises(ControllerTimeout, match="SET_LED.*3 attempts"):
        controller.set_led(4, 1.0)
    # Bounded: the attempts of SET_LED and of the ALL_OFF that follows it, plus slack.
    assert time.monotonic() - started < 2 * 3 * FAST_LINK.ack_timeout_s + 0.5
    assert emulator.lit() == {}
    assert _counters(controller)["timeouts"] >= 2


def test_corrupted_acks_are_dropped_counted_and_retried(controller, emulator) -> None:
    emulator.faults.corrupt_replies = 1
    controller.set_led(1, 1.0)
    counters = _counters(controller)
    assert counters["crc_drops"] + counters["length_drops"] + counters["cobs_drops"] >= 1
    assert counters["retries"] == 1
    assert emulator.firmware.executed.count(Command.SET_LED) == 1


def test_line_noise_before_replies_costs_nothing(controller, emulator) -> None:
    emulator.faults.garbage_before_reply = b"\x07\xff\x13\x42"
    for led in range(1, 6):
        controller.set_led(led, 1.0)
    counters = _counters(controller)
    assert counters["retries"] == 0 and counters["cobs_drops"] + counters["length_drops"] >= 5


def test_late_acks_are_accepted_once_and_later_ignored_as_stale(controller, emulator) -> None:
    emulator.faults.reply_delay_s = 1.5 * FAST_LINK.ack_timeout_s
    controller.set_led(1, 1.0)
    emulator.faults.reply_delay_s = 0.0
    controller.set_led(2, 1.0)
    wait_until(lambda: _counters(controller)["stale_replies"] >= 1)
    assert emulator.firmware.executed.count(Command.SET_LED) == 2
    assert emulator.lit() == {1: 0xFFFF, 2: 0xFFFF}


def test_a_refused_command_fails_clearly_and_leaves_the_leds_off(controller, emulator) -> None:
    controller.set_led(1, 1.0)
    emulator.endpoint.refuse(Command.SET_LED, ErrorCode.FAULT)
    with pytest.raises(ControllerRefused, match="SET_LED refused: FAULT") as caught:
        controller.set_led(2, 1.0)
    assert caught.value.extra["code"] == ErrorCode.FAULT
    assert emulator.lit() == {}
    assert _counters(controller)["nacks"] == 1


def test_heartbeats_keep_leds_on_past_the_watchdog(controller, emulator) -> None:
    controller.set_led(3, 1.0)
    time.sleep(2 * WATCHDOG_S)
    assert emulator.lit() == {3: 0xFFFF}


def test_watchdog_switches_off_when_the_host_falls_silent(controller, emulator) -> None:
    controller.set_led(3, 1.0)
    controller.link.close()  # heartbeats stop, no ALL_OFF: a crashed host
    wait_until(lambda: emulator.lit() == {}, timeout_s=3 * WATCHDOG_S)
    assert emulator.firmware.watchdog_trips == 1


def test_reboot_is_detected_by_the_heartbeat_and_the_link_handshakes_again(controller, emulator) -> None:
    controller.set_led(1, 1.0)
    old_boot_id = controller.info()["boot_id"]
    emulator.reboot()
    wait_until(lambda: _counters(controller)["reboots"] == 1)
    wait_until(lambda: controller.info()["boot_id"] != old_boot_id)
    assert controller.status()["link"] == "up"
    controller.set_led(2, 1.0)
    assert emulator.lit() == {2: 0xFFFF}


def test_reboot_between_commands_is_detected_by_the_next_command(emulator) -> None:
    controller = _controller(emulator, LinkSettings(ack_timeout_s=0.1, retries=2, heartbeat_s=30))
    controller.open()
    try:
        emulator.reboot()
        controller.set_led(4, 1.0)
        assert emulator.lit() == {4: 0xFFFF}
        assert _counters(controller)["reboots"] == 1
    finally:
        controller.close()


def test_a_changed_boot_id_triggers_a_new_handshake(controller, emulator) -> None:
    handshakes = emulator.firmware.executed.count(Command.GET_INFO)
    emulator.firmware.boot_id ^= 0xFFFF
    wait_until(lambda: emulator.firmware.executed.count(Command.GET_INFO) == handshakes + 1)
    wait_until(lambda: controller.info()["boot_id"] == f"{emulator.firmware.boot_id:#010x}")
    assert _counters(controller)["reboots"] == 1


def test_unplug_fails_the_command_then_the_link_reconnects(controller, emulator) -> None:
    controller.set_led(1, 1.0)
    emulator.unplug()
    with pytest.raises(ControllerUnavailable):
        controller.set_led(2, 1.0)
    assert controller.status()["link"] in ("down", "reconnecting")
    wait_until(lambda: controller.status()["link"] == "reconnecting")
    assert controller.status()["last_error"]
    emulator.replug()
    wait_until(lambda: controller.status()["link"] == "up")
    assert _counters(controller)["reconnects"] == 1
    controller.set_led(2, 1.0)
    assert emulator.lit() == {2: 0xFFFF}


def test_reconnection_backs_off_while_the_device_is_away(emulator) -> None:
    opens = []

    class CountingTransport(SerialTransport):
        def open(self) -> None:
            opens.append(time.monotonic())
            super().open()

    controller = ProtocolLedController(CountingTransport(emulator.port), FAST_LINK)
    with controller:
        emulator.unplug()
        wait_until(lambda: controller.status()["link"] == "reconnecting")
        time.sleep(0.6)
        emulator.replug()
        wait_until(lambda: controller.status()["link"] == "up")
    gaps = [later - earlier for earlier, later in zip(opens[1:], opens[2:])]
    # Back-off doubles from 20 ms up to the 100 ms cap: about 8 attempts in 0.6 s, not 30.
    assert 3 <= len(gaps) <= 12
    assert max(gaps) >= FAST_LINK.reconnect_max_s * 0.9


def test_malformed_replies_are_clear_errors_and_leave_the_leds_off(controller, emulator) -> None:
    controller.set_led(1, 1.0)
    honest_handle = emulator.firmware.handle

    def handle(frame: Frame, now_s: float) -> bytes:
        reply = honest_handle(frame, now_s)
        if frame.command == Command.SET_LED:
            return encode_frame(Frame(frame.seq, Command.ACK, b""))  # an ACK must echo the command
        return reply

    emulator.firmware.handle = handle
    with pytest.raises(ControllerProtocolError, match=r"malformed reply to SET_LED \(seq \d+\): ACK payload"):
        controller.set_led(2, 1.0)
    assert emulator.lit() == {}
    assert _counters(controller)["malformed_replies"] == 1


def test_a_silent_controller_is_reopened_once_it_answers_again(controller, emulator) -> None:
    emulator.faults.drop_all_replies = True
    wait_until(lambda: controller.status()["link"] == "reconnecting")
    emulator.faults.drop_all_replies = False
    wait_until(lambda: controller.status()["link"] == "up")
    assert _counters(controller)["reconnects"] == 1


def test_a_controller_that_hears_but_stops_answering_is_told_to_switch_off(controller, emulator) -> None:
    # Its replies are lost but it still executes: the reconnection attempts' frames would
    # keep its watchdog from tripping, so the host switches the LEDs off blind when the
    # link goes down.
    controller.set_led(2, 1.0)
    emulator.faults.drop_all_replies = True
    wait_until(lambda: controller.status()["link"] in ("down", "reconnecting"))
    # The blind ALL_OFF is written before the link says down; the emulator reads it a moment later.
    wait_until(lambda: emulator.lit() == {}, timeout_s=1.0)
    time.sleep(2 * WATCHDOG_S)  # and it stays off while the host keeps trying to reconnect
    assert emulator.lit() == {}


def test_status_reads_faults_and_temperature(controller, emulator) -> None:
    controller.set_led(2, 1.0)
    described = controller.read_status()
    assert described == {"faults": [], "temperature_c": 31.5, "lit": [2], "uptime_ms": described["uptime_ms"]}
    assert controller.status()["controller"]["lit"] == [2]


def test_open_fails_cleanly_when_nothing_is_there(tmp_path) -> None:
    controller = ProtocolLedController(SerialTransport(str(tmp_path / "missing")), FAST_LINK)
    with pytest.raises(ControllerUnavailable, match="No such file or directory"):
        controller.open()


def test_status_reports_the_levels_the_controller_acknowledged(controller, emulator) -> None:
    # The daemon's status showed link and counters but never which LEDs were lit (the
    # simulated controller did); GET_STATUS was only ever read by the leds command.
    assert controller.status()["lit"] == [0.0] * 5  # open switched them off
    controller.set_led(2, 1.0)
    controller.set_led(4, 0.25)
    assert controller.status()["lit"] == pytest.approx([0.0, 1.0, 0.0, 0.25, 0.0], abs=1e-4)  # 16-bit levels
    assert {k + 1 for k, level in enumerate(controller.status()["lit"]) if level} == set(emulator.lit())
    emulator.reboot()  # the firmware starts dark, and the host does not know it yet
    wait_until(lambda: _counters(controller)["reboots"] == 1)
    assert controller.status()["lit"] is None  # unknown until the next acknowledged command
    controller.all_off()
    assert controller.status()["lit"] == [0.0] * 5
