"""Messages: what the payload of each command and reply holds, and how it is packed.

Multi-byte fields are little-endian. LED indices count from 0 on the wire (LED 1 as
people see it is index 0). Request payloads must have exactly their documented size;
reply data may carry trailing bytes appended by a later protocol minor, which a
receiver that does not know them ignores.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from typing import ClassVar, Union

from firmware_protocol.constants import PROTOCOL_MAJOR, PROTOCOL_MINOR
from firmware_protocol.framing import Frame, encode_frame


class MalformedMessage(ValueError):
    """A frame passed its CRC but its command or payload makes no sense."""


class Command(enum.IntEnum):
    GET_INFO = 0x01
    SET_LED = 0x02
    ALL_OFF = 0x03
    GET_STATUS = 0x04
    HEARTBEAT = 0x05
    ACK = 0x80
    NACK = 0x81


class ErrorCode(enum.IntEnum):
    """Why the firmware refused a command (the ``code`` of a ``NACK``)."""

    UNKNOWN_COMMAND = 0x01
    BAD_PAYLOAD = 0x02
    BAD_INDEX = 0x03
    NO_SESSION = 0x04
    FAULT = 0x05
    BUSY = 0x06


class Capability(enum.IntFlag):
    TEMPERATURE = 0x0001
    DIMMING = 0x0002
    FAULT_DETECTION = 0x0004


class FaultFlag(enum.IntFlag):
    OVER_TEMPERATURE = 0x0001
    LED_OPEN = 0x0002
    LED_SHORT = 0x0004
    WATCHDOG_TRIPPED = 0x0008
    BROWNOUT = 0x0010


LEVEL_FULL = 0xFFFF
"""Wire level of an LED at full drive; 0 is off."""

TEMPERATURE_ABSENT = -0x8000
"""Wire temperature when the controller has no sensor."""

MAX_SERIAL_CHARS = 32
# ``Status.lit_mask`` has a bit for each LED: a controller drives at most this many.
MAX_LEDS = 32
# Hundredths of a degree: below absolute zero no sensor reads.
MIN_TEMPERATURE_CENTI_C = -27315


def _name(code: int) -> str:
    try:
        return Command(code).name
    except ValueError:
        return f"0x{code:02x}"


def _exact(payload: bytes, size: int, what: str) -> None:
    if len(payload) != size:
        raise MalformedMessage(f"{what} payload must be {size} bytes, got {len(payload)}")


def _at_least(data: bytes, size: int, what: str) -> None:
    if len(data) < size:
        raise MalformedMessage(f"{what} must be at least {size} bytes, got {len(data)}")


# Requests (host to firmware) ------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GetInfo:
    """Ask who the controller is; also tells it which protocol the host speaks."""

    COMMAND: ClassVar[Command] = Command.GET_INFO
    host_major: int = PROTOCOL_MAJOR
    host_minor: int = PROTOCOL_MINOR

    def to_payload(self) -> bytes:
        return struct.pack("<BB", self.host_major, self.host_minor)

    @classmethod
    def from_payload(cls, payload: bytes) -> "GetInfo":
        _exact(payload, 2, "GET_INFO")
        return cls(*struct.unpack("<BB", payload))


@dataclasses.dataclass(frozen=True)
class SetLed:
    """Drive LED ``index`` (0-based) at ``level`` (0 off, 65535 full)."""

    COMMAND: ClassVar[Command] = Command.SET_LED
    index: int
    level: int

    def __post_init__(self) -> None:
        if not 0 <= self.index <= 0xFF:
            raise ValueError(f"LED index {self.index} does not fit a byte")
        if not 0 <= self.level <= LEVEL_FULL:
            raise ValueError(f"level {self.level} outside 0..{LEVEL_FULL}")

    def to_payload(self) -> bytes:
        return struct.pack("<BH", self.index, self.level)

    @classmethod
    def from_payload(cls, payload: bytes) -> "SetLed":
        _exact(payload, 3, "SET_LED")
        return cls(*struct.unpack("<BH", payload))


@dataclasses.dataclass(frozen=True)
class _Empty:
    def to_payload(self) -> bytes:
        return b""

    @classmethod
    def from_payload(cls, payload: bytes):
        _exact(payload, 0, cls.COMMAND.name)
        return cls()


@dataclasses.dataclass(frozen=True)
class AllOff(_Empty):
    COMMAND: ClassVar[Command] = Command.ALL_OFF


@dataclasses.dataclass(frozen=True)
class GetStatus(_Empty):
    COMMAND: ClassVar[Command] = Command.GET_STATUS


@dataclasses.dataclass(frozen=True)
class Heartbeat(_Empty):
    COMMAND: ClassVar[Command] = Command.HEARTBEAT


Request = Union[GetInfo, SetLed, AllOff, GetStatus, Heartbeat]
REQUESTS: dict[int, type] = {cls.COMMAND: cls for cls in (GetInfo, SetLed, AllOff, GetStatus, Heartbeat)}


# Replies (firmware to host) -------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Ack:
    """The command with this frame's seq was executed; ``data`` is its result, if any."""

    COMMAND: ClassVar[Command] = Command.ACK
    command: int
    data: bytes = b""

    def to_payload(self) -> bytes:
        return bytes((self.command,)) + self.data

    @classmethod
    def from_payload(cls, payload: bytes) -> "Ack":
        _at_least(payload, 1, "ACK payload")
        return cls(command=payload[0], data=bytes(payload[1:]))


@dataclasses.dataclass(frozen=True)
class Nack:
    """The command with this frame's seq was refused, for ``code`` (an ``ErrorCode``)."""

    COMMAND: ClassVar[Command] = Command.NACK
    command: int
    code: int

    def to_payload(self) -> bytes:
        return bytes((self.command, self.code))

    @classmethod
    def from_payload(cls, payload: bytes) -> "Nack":
        _exact(payload, 2, "NACK")
        return cls(command=payload[0], code=payload[1])

    def describe(self) -> str:
        try:
            reason = ErrorCode(self.code).name
        except ValueError:
            reason = f"unknown error code 0x{self.code:02x}"
        return f"{_name(self.command)} refused: {reason}"


Reply = Union[Ack, Nack]
REPLIES: dict[int, type] = {Command.ACK: Ack, Command.NACK: Nack}


# Data carried by ACKs -------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Info:
    """``ACK`` data of ``GET_INFO``: identity, versions and what the controller can do.

    Its layout is frozen across every protocol major, so that peers of different majors
    can still tell each other apart.
    """

    protocol_major: int
    protocol_minor: int
    firmware_version: tuple[int, int, int]
    led_count: int
    capabilities: int
    boot_id: int
    serial_number: str

    _FIXED: ClassVar[struct.Struct] = struct.Struct("<BBBBBBHI")

    def to_bytes(self) -> bytes:
        serial = self.serial_number.encode("ascii")
        if len(serial) > MAX_SERIAL_CHARS:
            raise ValueError(f"serial number longer than {MAX_SERIAL_CHARS} characters")
        fixed = self._FIXED.pack(
            self.protocol_major, self.protocol_minor, *self.firmware_version,
            self.led_count, self.capabilities, self.boot_id,
        )
        return fixed + bytes((len(serial),)) + serial

    @classmethod
    def from_bytes(cls, data: bytes) -> "Info":
        size = cls._FIXED.size + 1
        _at_least(data, size, "INFO data")
        major, minor, fw_major, fw_minor, fw_patch, led_count, capabilities, boot_id = cls._FIXED.unpack_from(data)
        serial_length = data[cls._FIXED.size]
        if serial_length > MAX_SERIAL_CHARS:
            raise MalformedMessage(f"INFO serial number length {serial_length} exceeds {MAX_SERIAL_CHARS}")
        serial = data[size : size + serial_length]
        if len(serial) != serial_length:
            raise MalformedMessage(f"INFO serial number cut short: {len(serial)} of {serial_length} bytes")
        if not all(0x20 <= byte <= 0x7E for byte in serial):
            raise MalformedMessage(f"INFO serial number is not printable ASCII: {serial!r}")
        if not 1 <= led_count <= MAX_LEDS:
            raise MalformedMessage(f"INFO reports {led_count} LEDs; the protocol has room for 1 to {MAX_LEDS} "
                                   "(a bit each in STATUS' lit_mask)")
        return cls(major, minor, (fw_major, fw_minor, fw_patch), led_count, capabilities, boot_id, serial.decode("ascii"))

    @property
    def firmware(self) -> str:
        return ".".join(str(part) for part in self.firmware_version)


@dataclasses.dataclass(frozen=True)
class Status:
    """``ACK`` data of ``GET_STATUS``.

    ``temperature_centi_c`` is hundredths of a degree Celsius, ``TEMPERATURE_ABSENT``
    without a sensor; ``lit_mask`` has bit ``i`` set while LED index ``i`` is on.
    """

    fault_flags: int
    temperature_centi_c: int
    lit_mask: int
    uptime_ms: int

    _LAYOUT: ClassVar[struct.Struct] = struct.Struct("<HhII")

    def to_bytes(self) -> bytes:
        return self._LAYOUT.pack(self.fault_flags, self.temperature_centi_c, self.lit_mask, self.uptime_ms)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Status":
        _at_least(data, cls._LAYOUT.size, "STATUS data")
        status = cls(*cls._LAYOUT.unpack_from(data))
        if status.temperature_centi_c != TEMPERATURE_ABSENT and status.temperature_centi_c < MIN_TEMPERATURE_CENTI_C:
            raise MalformedMessage(f"STATUS temperature {status.temperature_centi_c / 100} °C is below absolute zero")
        return status

    @property
    def temperature_c(self) -> float | None:
        if self.temperature_centi_c == TEMPERATURE_ABSENT:
            return None
        return self.temperature_centi_c / 100

    def faults(self) -> list[str]:
        """Names of the fault flags set (unknown bits as hex)."""
        names = [flag.name for flag in FaultFlag if self.fault_flags & flag]
        unknown = self.fault_flags & ~sum(FaultFlag)
        return names + ([f"0x{unknown:04x}"] if unknown else [])


@dataclasses.dataclass(frozen=True)
class Alive:
    """``ACK`` data of ``HEARTBEAT``: the boot id, so a reboot shows at the next beat."""

    boot_id: int

    def to_bytes(self) -> bytes:
        return struct.pack("<I", self.boot_id)

    @classmethod
    def from_bytes(cls, data: bytes) -> "Alive":
        _at_least(data, 4, "HEARTBEAT data")
        return cls(*struct.unpack_from("<I", data))


# Frames <-> messages ---------------------------------------------------------------------

Message = Union[Request, Reply]


def encode_message(seq: int, message: Message) -> bytes:
    """The wire bytes of ``message`` sent with sequence number ``seq``."""
    return encode_frame(Frame(seq=seq, command=message.COMMAND, payload=message.to_payload()))


def decode_request(frame: Frame) -> Request:
    """The request a frame carries; raises ``MalformedMessage`` (unknown command, bad size)."""
    cls = REQUESTS.get(frame.command)
    if cls is None:
        raise MalformedMessage(f"unknown command {_name(frame.command)}")
    return cls.from_payload(frame.payload)


def decode_reply(frame: Frame) -> Reply:
    """The reply a frame carries; raises ``MalformedMessage`` for anything but ACK/NACK."""
    cls = REPLIES.get(frame.command)
    if cls is None:
        raise MalformedMessage(f"a controller sends only ACK or NACK, got {_name(frame.command)}")
    return cls.from_payload(frame.payload)
