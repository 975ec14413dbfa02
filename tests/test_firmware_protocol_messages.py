"""Messages: payload layouts, and malformed payloads from an untrusted peer."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import (
    Ack,
    Alive,
    AllOff,
    Command,
    ErrorCode,
    Frame,
    GetInfo,
    GetStatus,
    Heartbeat,
    Info,
    MalformedMessage,
    Nack,
    SetLed,
    Status,
    TEMPERATURE_ABSENT,
    decode_frame,
    decode_reply,
    decode_request,
    encode_message,
)
from firmware_protocol.examples import EXAMPLE_INFO


def _round_trip(message):
    frame = decode_frame(encode_message(9, message)[:-1])
    assert frame.seq == 9
    return frame


@pytest.mark.parametrize("message", [GetInfo(), SetLed(6, 0x8000), AllOff(), GetStatus(), Heartbeat()])
def test_requests_round_trip(message) -> None:
    assert decode_request(_round_trip(message)) == message


@pytest.mark.parametrize("message", [Ack(Command.SET_LED), Ack(Command.GET_INFO, b"xyz"), Nack(Command.SET_LED, 3)])
def test_replies_round_trip(message) -> None:
    assert decode_reply(_round_trip(message)) == message


def test_set_led_layout_is_index_then_little_endian_level() -> None:
    assert SetLed(index=2, level=0x1234).to_payload() == b"\x02\x34\x12"


def test_info_round_trips_and_names_its_firmware() -> None:
    decoded = Info.from_bytes(EXAMPLE_INFO.to_bytes())
    assert decoded == EXAMPLE_INFO
    assert decoded.firmware == "1.2.3"


def test_replies_ignore_fields_appended_by_a_later_minor() -> None:
    assert Info.from_bytes(EXAMPLE_INFO.to_bytes() + b"\x01\x02") == EXAMPLE_INFO
    status = Status(0x0008, TEMPERATURE_ABSENT, 0b101, 5)
    assert Status.from_bytes(status.to_bytes() + b"\x00") == status
    assert status.temperature_c is None
    assert status.faults() == ["WATCHDOG_TRIPPED"]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (EXAMPLE_INFO.to_bytes()[:10], "at least 13"),
        (EXAMPLE_INFO.to_bytes()[:-2], "cut short"),
        (EXAMPLE_INFO.to_bytes()[:12] + b"\x40" + b"A" * 64, "exceeds 32"),
        (EXAMPLE_INFO.to_bytes()[:12] + b"\x02\x00\xff", "printable"),
        (EXAMPLE_INFO.to_bytes()[:5] + b"\x00" + EXAMPLE_INFO.to_bytes()[6:], "reports 0 LEDs"),
        # STATUS' lit_mask has 32 bits: a 255-LED controller was taken, its LEDs 33 on untold.
        (EXAMPLE_INFO.to_bytes()[:5] + b"\x21" + EXAMPLE_INFO.to_bytes()[6:], "reports 33 LEDs; .* 1 to 32"),
    ],
)
def test_malformed_info_says_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(MalformedMessage, match=message):
        Info.from_bytes(data)


def test_a_status_below_absolute_zero_is_malformed() -> None:
    with pytest.raises(MalformedMessage, match="-327.67 °C is below absolute zero"):
        Status.from_bytes(Status(0, -32767, 0, 5).to_bytes())
    assert Status.from_bytes(Status(0, -27315, 0, 5).to_bytes()).temperature_c == -273.15


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (Frame(1, Command.SET_LED, b"\x01"), "SET_LED payload must be 3 bytes"),
        (Frame(1, Command.ALL_OFF, b"\x01"), "ALL_OFF payload must be 0 bytes"),
        (Frame(1, 0x42, b""), "unknown command 0x42"),
    ],
)
def test_malformed_requests_say_what_is_wrong(frame: Frame, message: str) -> None:
    with pytest.raises(MalformedMessage, match=message):
        decode_request(frame)


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        (Frame(1, Command.ACK, b""), "at least 1"),
        (Frame(1, Command.NACK, b"\x02"), "NACK payload must be 2 bytes"),
        (Frame(1, Command.SET_LED, b"\x00\x00\x00"), "only ACK or NACK, got SET_LED"),
    ],
)
def test_malformed_replies_say_what_is_wrong(frame: Frame, message: str) -> None:
    with pytest.raises(MalformedMessage, match=message):
        decode_reply(frame)


def test_nack_describes_its_error_code() -> None:
    assert Nack(Command.SET_LED, ErrorCode.BAD_INDEX).describe() == "SET_LED refused: BAD_INDEX"
    assert "unknown error code 0x77" in Nack(Command.SET_LED, 0x77).describe()


def test_set_led_refuses_values_that_do_not_fit_the_wire() -> None:
    with pytest.raises(ValueError):
        SetLed(index=256, level=0)
    with pytest.raises(ValueError):
        SetLed(index=0, level=0x10000)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=48))
def test_any_payload_decodes_or_fails_cleanly(seq: int, command: int, payload: bytes) -> None:
    frame = Frame(seq, command, payload)
    for decode in (decode_request, decode_reply):
        try:
            decode(frame)
        except MalformedMessage:
            pass
    for data_type in (Info, Status, Alive):
        try:
            data_type.from_bytes(payload)
        except MalformedMessage:
            pass
