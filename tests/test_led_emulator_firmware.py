"""The emulated firmware does what PROTOCOL.md asks of a real controller."""

from __future__ import annotations

from firmware_protocol import (
    Ack,
    Alive,
    AllOff,
    Command,
    ErrorCode,
    FaultFlag,
    Frame,
    GetInfo,
    GetStatus,
    Heartbeat,
    Info,
    Nack,
    SetLed,
    Status,
    decode_frame,
    decode_reply,
    encode_message,
)

from appliance.hardware.emulator import EmulatedFirmware, FaultPlan, FirmwareEndpoint, FirmwareIdentity


def _frame(seq, message) -> Frame:
    return decode_frame(encode_message(seq, message)[:-1])


def _ask(firmware: EmulatedFirmware, seq, message, now_s=0.0):
    reply = decode_frame(firmware.handle(_frame(seq, message), now_s)[:-1])
    assert reply.seq == seq
    return decode_reply(reply)


def _session(**kwargs) -> EmulatedFirmware:
    firmware = EmulatedFirmware(FirmwareIdentity(led_count=5), **kwargs)
    assert isinstance(_ask(firmware, 1, GetInfo()), Ack)
    return firmware


def test_commands_are_refused_until_the_handshake() -> None:
    firmware = EmulatedFirmware()
    assert _ask(firmware, 1, SetLed(0, 1)) == Nack(Command.SET_LED, ErrorCode.NO_SESSION)
    info = Info.from_bytes(_ask(firmware, 2, GetInfo()).data)
    assert info.led_count == 7 and info.boot_id == firmware.boot_id
    assert _ask(firmware, 3, SetLed(0, 1)) == Ack(Command.SET_LED)


def test_set_led_uses_wire_index_from_zero_and_all_off_clears() -> None:
    firmware = _session()
    _ask(firmware, 2, SetLed(0, 0xFFFF))
    _ask(firmware, 3, SetLed(4, 0x100))
    assert firmware.lit == {1: 0xFFFF, 5: 0x100}
    assert _ask(firmware, 4, SetLed(5, 1)) == Nack(Command.SET_LED, ErrorCode.BAD_INDEX)
    _ask(firmware, 5, AllOff())
    assert firmware.lit == {}


def test_a_repeated_request_is_answered_again_without_executing_again() -> None:
    firmware = _session()
    frame = _frame(7, SetLed(1, 0xFFFF))
    first = firmware.handle(frame, 0.0)
    assert firmware.handle(frame, 0.0) == first
    assert firmware.executed.count(Command.SET_LED) == 1
    # The same seq with different content is a new request, not a retry.
    firmware.handle(_frame(7, SetLed(2, 0xFFFF)), 0.0)
    assert firmware.executed.count(Command.SET_LED) == 2


def test_malformed_and_unknown_requests_get_nacks() -> None:
    firmware = _session()
    assert decode_reply(decode_frame(firmware.handle(Frame(3, Command.SET_LED, b"\x00"), 0)[:-1])) == Nack(
        Command.SET_LED, ErrorCode.BAD_PAYLOAD)
    assert decode_reply(decode_frame(firmware.handle(Frame(4, 0x55, b""), 0)[:-1])) == Nack(
        0x55, ErrorCode.UNKNOWN_COMMAND)


def test_watchdog_switches_leds_off_and_status_reports_it_once() -> None:
    firmware = _session(watchdog_s=1.0)
    _ask(firmware, 2, SetLed(0, 0xFFFF), now_s=0.0)
    firmware.tick(0.9)
    assert firmware.lit == {1: 0xFFFF}
    firmware.tick(1.0)
    assert firmware.lit == {}
    status = Status.from_bytes(_ask(firmware, 3, GetStatus(), now_s=1.1).data)
    assert status.fault_flags & FaultFlag.WATCHDOG_TRIPPED
    assert Status.from_bytes(_ask(firmware, 4, GetStatus(), now_s=1.2).data).fault_flags == 0


def test_heartbeats_keep_leds_on_and_carry_the_boot_id() -> None:
    firmware = _session(watchdog_s=1.0)
    _ask(firmware, 2, SetLed(0, 0xFFFF), now_s=0.0)
    for step in range(1, 30):
        alive = Alive.from_bytes(_ask(firmware, 2 + step, Heartbeat(), now_s=step * 0.2).data)
    assert alive.boot_id == firmware.boot_id
    assert firmware.lit == {1: 0xFFFF}


def test_reboot_forgets_leds_session_and_boot_id() -> None:
    firmware = _session()
    _ask(firmware, 2, SetLed(0, 0xFFFF))
    old_boot_id = firmware.boot_id
    firmware.boot(5.0)
    assert firmware.lit == {}
    assert firmware.boot_id != old_boot_id
    assert _ask(firmware, 3, Heartbeat()) == Nack(Command.HEARTBEAT, ErrorCode.NO_SESSION)


def test_endpoint_faults_drop_delay_and_corrupt_replies() -> None:
    endpoint = FirmwareEndpoint(EmulatedFirmware(), FaultPlan(drop_replies=1, reply_delay_s=0.5, corrupt_replies=0))
    assert endpoint.receive(encode_message(1, GetInfo()), 0.0) == []
    (due, reply), = endpoint.receive(encode_message(2, GetInfo()), 0.0)
    assert due == 0.5 and reply.startswith(b"\x00")
    endpoint.faults.corrupt_replies = 1
    endpoint.faults.reply_delay_s = 0
    (_, corrupted), = endpoint.receive(encode_message(3, Heartbeat()), 0.0)
    from firmware_protocol import StreamDecoder

    decoder = StreamDecoder()
    assert decoder.feed(corrupted) == [] and decoder.dropped >= 1
    endpoint.refuse(Command.SET_LED, ErrorCode.FAULT)
    (_, refused), = endpoint.receive(encode_message(4, SetLed(0, 1)), 0.0)
    assert decode_reply(decode_frame(refused[1:-1])) == Nack(Command.SET_LED, ErrorCode.FAULT)
    assert endpoint.lit() == {}
