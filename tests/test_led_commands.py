"""``appliance leds`` and ``appliance emulate-leds`` from the command line."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from led_helpers import FAST_LINK, wait_until

from firmware_protocol import Command

from appliance import cli
from appliance.hardware.emulator import FirmwareIdentity, PtyFirmwareEmulator
from appliance.hardware.protocol_leds import ProtocolLedController, SerialTransport

REPOSITORY = Path(__file__).resolve().parents[1]


@pytest.fixture
def run(capsys):
    def run(*argv: str) -> tuple[int, str, str]:
        code = cli.main(list(argv))
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run


@pytest.fixture
def emulator():
    with PtyFirmwareEmulator(FirmwareIdentity(led_count=5, serial_number="CLI-7")) as emulator:
        yield emulator


def test_info_prints_the_controller_identity(run, emulator) -> None:
    code, out, _ = run("leds", "--port", emulator.port, "info")
    assert code == 0
    assert "serial_number: CLI-7" in out and "led_count: 5" in out and "capabilities: TEMPERATURE, DIMMING" in out


def test_on_holds_the_led_then_switches_everything_off(run, emulator) -> None:
    code, out, _ = run("leds", "--port", emulator.port, "on", "2", "--level", "0.5", "--for-s", "0.05")
    assert code == 0 and "LED 2 on at level 0.5" in out and "LED 2 off" in out
    executed = emulator.firmware.executed
    last_set_led = max(index for index, command in enumerate(executed) if command is Command.SET_LED)
    assert Command.ALL_OFF in executed[last_set_led:]
    assert emulator.lit() == {}


def test_on_says_when_the_led_could_not_be_confirmed_off_and_fails(run, emulator) -> None:
    # The controller stops answering while the LED is held on (it still hears the host).
    threading.Timer(0.1, lambda: setattr(emulator.faults, "drop_all_replies", True)).start()
    code, out, err = run("leds", "--port", emulator.port, "on", "1", "--for-s", "0.8")
    assert code == 1 and "LED 1 on" in out and "LED 1 off" not in out
    assert "LED 1 may still be on" in err
    assert emulator.lit() == {}  # the link's blind ALL_OFF when it went down reached it


def test_on_sets_the_led_again_after_the_controller_rebooted(run, emulator) -> None:
    # A reboot switches every LED off; the command went on saying the LED was on.
    seen: list[dict] = []
    threading.Timer(0.3, emulator.reboot).start()
    threading.Timer(1.2, lambda: seen.append(emulator.lit())).start()
    code, out, _ = run("leds", "--port", emulator.port, "on", "3", "--for-s", "1.5")
    assert code == 0 and "restarted or reconnected, which switched LED 3 off: set on again" in out, out
    assert seen == [{3: 0xFFFF}] and emulator.lit() == {}


@pytest.mark.parametrize("hold", ["-1", "nan", "0"])
def test_a_hold_that_is_no_duration_is_refused_before_any_led_is_on(run, emulator, hold) -> None:
    code, _, err = run("leds", "--port", emulator.port, "on", "1", "--for-s", hold)
    assert code == 2 and "--for-s must be a number of seconds above 0" in err
    assert Command.SET_LED not in emulator.firmware.executed


def test_a_led_that_does_not_exist_is_bad_input(run, emulator) -> None:
    code, _, err = run("leds", "--port", emulator.port, "on", "6")
    assert code == 2 and "LED 6 does not exist: this controller has LEDs 1 to 5" in err


def test_off_and_status(run, emulator) -> None:
    assert run("leds", "--port", emulator.port, "off")[:2] == (0, "all LEDs off\n")
    code, out, _ = run("leds", "--port", emulator.port, "status")
    status = json.loads(out)
    assert code == 0 and status["link"] == "up" and status["controller"]["temperature_c"] == 31.5
    assert "crc_drops" in status["counters"]


def test_a_missing_port_fails_with_one_clear_line(run, tmp_path) -> None:
    code, _, err = run("leds", "--port", str(tmp_path / "ttyACM9"), "info")
    assert code == 1 and err.count("\n") == 1 and "No such file or directory" in err


def test_bad_hid_ids_are_bad_input(run) -> None:
    code, _, err = run("leds", "--hid", "zz:1", "info")
    assert code == 2 and "VID:PID" in err


def test_list_shows_serial_and_hid_devices(run, monkeypatch) -> None:
    from appliance.hardware.protocol_leds import discovery

    monkeypatch.setattr(discovery, "list_serial_ports", lambda: [
        {"device": "/dev/ttyACM0", "by_id": "/dev/serial/by-id/usb-LedRing_LR-0042-if00",
         "description": "LED ring", "hwid": "USB VID:PID=1209:4C44"}])
    monkeypatch.setattr(discovery, "list_hid_devices", lambda: [
        {"vid": 0x1209, "pid": 0x4C44, "serial": "LR-0042", "product": "LED ring", "manufacturer": "Acme",
         "path": "/dev/hidraw3"}])
    code, out, _ = run("leds", "list")
    assert code == 0
    assert "serial  /dev/ttyACM0  /dev/serial/by-id/usb-LedRing_LR-0042-if00" in out
    assert "hid     1209:4c44 serial LR-0042  Acme LED ring  /dev/hidraw3" in out


def test_every_documented_fault_parses() -> None:
    from appliance.commands.emulate_leds import Schedule, parse_fault
    from appliance.hardware.emulator import FaultPlan
    from firmware_protocol import ErrorCode

    faults, schedule, refusals = FaultPlan(), Schedule(), {}
    for text in ("drop-acks=2", "drop-all-acks", "delay-ms=30", "corrupt=4", "garbage=3", "refuse=set_led:fault",
                 "refuse=HEARTBEAT", "reboot-after-s=1.5", "unplug=2:0.5"):
        parse_fault(text, faults, schedule, refusals)
    assert faults == FaultPlan(drop_replies=2, drop_all_replies=True, reply_delay_s=0.03, corrupt_replies=4,
                               garbage_before_reply=b"\x01\x02\x03")
    assert refusals == {Command.SET_LED: ErrorCode.FAULT, Command.HEARTBEAT: ErrorCode.BUSY}
    assert schedule == Schedule(reboot_after_s=1.5, unplug=(2.0, 0.5))


def test_unknown_faults_are_bad_input(run) -> None:
    code, _, err = run("emulate-leds", "--leds", "3", "--fault", "explode=1")
    assert code == 2 and "unknown fault 'explode'" in err and "drop-acks=N" in err


def test_emulate_leds_serves_a_pty_until_interrupted(tmp_path) -> None:
    link = tmp_path / "leds"
    process = subprocess.Popen(
        [sys.executable, "-m", "appliance", "emulate-leds", "--leds", "4", "--link", str(link), "--fault", "drop-acks=1"],
        cwd=REPOSITORY, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        banner = process.stdout.readline()
        assert "LED controller emulator on /dev/pts/" in banner and f"(link {link})" in banner
        # The emulator is another process: on a loaded machine it may take longer than the
        # in-process emulator's 0.1 s to answer, and each such wait would count a retry too.
        controller = ProtocolLedController(SerialTransport(str(link)), dataclasses.replace(FAST_LINK, ack_timeout_s=1.0))
        with controller:
            assert controller.led_count == 4
            assert controller.status()["counters"]["retries"] == 1  # the injected fault
            controller.set_led(3, 1.0)
            lines = []
            wait_until(lambda: lines.append(process.stdout.readline()) or "lit: 3 (1.00)\n" in lines)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            out, err = process.communicate(timeout=10)
        except subprocess.TimeoutExpired:  # never leave an emulator behind
            process.kill()
            out, err = process.communicate()
    assert process.returncode == 0, err
    assert "emulator stopped" in out
    assert not link.exists()
