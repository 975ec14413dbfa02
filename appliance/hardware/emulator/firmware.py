"""The firmware side of the LED protocol as a state machine, with no I/O of its own.

It does what PROTOCOL.md asks of a real controller: session after ``GET_INFO``,
idempotent retries, NACKs with error codes, and a watchdog that switches every LED off
when the host falls silent. Time is passed in, so tests need no sleeping.
"""

from __future__ import annotations

import dataclasses
import random

from firmware_protocol import (
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    Ack,
    Alive,
    AllOff,
    Capability,
    Command,
    ErrorCode,
    FaultFlag,
    Frame,
    GetInfo,
    GetStatus,
    Heartbeat,
    Info,
    MalformedMessage,
    Nack,
    SetLed,
    Status,
    decode_request,
    encode_message,
)
from firmware_protocol.constants import WATCHDOG_TIMEOUT_MS
from firmware_protocol.messages import REQUESTS


@dataclasses.dataclass
class FirmwareIdentity:
    """What the emulated controller says about itself in INFO."""

    led_count: int = 7
    serial_number: str = "EMU-0001"
    firmware_version: tuple[int, int, int] = (1, 0, 0)
    protocol_major: int = PROTOCOL_MAJOR
    protocol_minor: int = PROTOCOL_MINOR
    capabilities: int = Capability.TEMPERATURE | Capability.DIMMING
    temperature_centi_c: int = 3150


class EmulatedFirmware:
    """Executes request frames and produces reply bytes.

    Parameters
    ----------
    identity : FirmwareIdentity
        INFO contents.
    watchdog_s : float
        LED-off deadline after the last valid frame, seconds.
    now_s : float
        Boot instant, on the clock later calls pass in.

    Attributes
    ----------
    levels : list of int
        Wire level of each LED, index 0 first.
    executed : list of Command
        Every command actually executed (retries answered from the stored reply are not),
        for tests that check idempotency.
    refusals : dict
        ``Command -> ErrorCode`` to NACK instead of executing (fault injection).
    """

    def __init__(self, identity: FirmwareIdentity | None = None, *, watchdog_s: float = WATCHDOG_TIMEOUT_MS / 1000,
                 now_s: float = 0.0) -> None:
        self.identity = identity or FirmwareIdentity()
        self.watchdog_s = watchdog_s
        self.refusals: dict[Command, ErrorCode] = {}
        self.executed: list[Command] = []
        self.boots = 0
        self.watchdog_trips = 0
        self.boot(now_s)

    def boot(self, now_s: float) -> None:
        """Power-on state: LEDs off, no session, nothing remembered, a new boot id."""
        self.levels = [0] * self.identity.led_count
        self.boot_id = random.getrandbits(32)
        self.boots += 1
        self._booted_at_s = now_s
        self._last_frame_s = now_s
        self._session = False
        self._watchdog_flag = False
        self._last_request: Frame | None = None
        self._last_reply = b""

    @property
    def lit(self) -> dict[int, int]:
        """LEDs that are on, as ``{led_1based: wire_level}``."""
        return {index + 1: level for index, level in enumerate(self.levels) if level}

    def info(self) -> Info:
        ident = self.identity
        return Info(ident.protocol_major, ident.protocol_minor, ident.firmware_version, ident.led_count,
                    ident.capabilities, self.boot_id, ident.serial_number)

    def tick(self, now_s: float) -> None:
        """Run the watchdog: LEDs off once the host has been silent too long."""
        if any(self.levels) and now_s - self._last_frame_s >= self.watchdog_s:
            self.levels = [0] * self.identity.led_count
            self._watchdog_flag = True
            self.watchdog_trips += 1

    def handle(self, frame: Frame, now_s: float) -> bytes:
        """The reply bytes (one encoded frame) for a valid request frame."""
        self.tick(now_s)
        self._last_frame_s = now_s
        if frame == self._last_request:
            return self._last_reply
        message = self._execute(frame, now_s)
        if isinstance(message, Ack):
            self.executed.append(Command(message.command))
        reply = encode_message(frame.seq, message)
        self._last_request, self._last_reply = frame, reply
        return reply

    def _execute(self, frame: Frame, now_s: float) -> Ack | Nack:
        try:
            request = decode_request(frame)
        except MalformedMessage:
            known = frame.command in REQUESTS
            return Nack(frame.command, ErrorCode.BAD_PAYLOAD if known else ErrorCode.UNKNOWN_COMMAND)
        command = request.COMMAND
        if command in self.refusals:
            return Nack(command, self.refusals[command])
        if not self._session and not isinstance(request, GetInfo):
            return Nack(command, ErrorCode.NO_SESSION)
        if isinstance(request, GetInfo):
            self._session = True
            return Ack(command, self.info().to_bytes())
        if isinstance(request, SetLed):
            if request.index >= self.identity.led_count:
                return Nack(command, ErrorCode.BAD_INDEX)
            self.levels[request.index] = request.level
            return Ack(command)
        if isinstance(request, AllOff):
            self.levels = [0] * self.identity.led_count
            return Ack(command)
        if isinstance(request, GetStatus):
            return Ack(command, self._status(now_s).to_bytes())
        assert isinstance(request, Heartbeat)
        return Ack(command, Alive(self.boot_id).to_bytes())

    def _status(self, now_s: float) -> Status:
        flags = FaultFlag.WATCHDOG_TRIPPED if self._watchdog_flag else 0
        self._watchdog_flag = False
        lit_mask = sum(1 << index for index, level in enumerate(self.levels) if level)
        uptime_ms = int((now_s - self._booted_at_s) * 1000) & 0xFFFFFFFF
        return Status(int(flags), self.identity.temperature_centi_c, lit_mask, uptime_ms)
