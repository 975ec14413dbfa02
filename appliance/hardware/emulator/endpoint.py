"""Bytes in, replies out: the emulated firmware behind a stream decoder, with faults.

Both emulated transports (pseudo-terminal and fake HID device) wrap one
``FirmwareEndpoint``, so faults behave the same whichever transport a test uses.
"""

from __future__ import annotations

import dataclasses
import random
import threading

from firmware_protocol import DELIMITER, Command, ErrorCode, StreamDecoder

from appliance.hardware.emulator.firmware import EmulatedFirmware


@dataclasses.dataclass
class FaultPlan:
    """Misbehaviour to inject into replies; change the fields at any time.

    Attributes
    ----------
    drop_replies : int
        Drop the next this many replies (the commands still execute).
    drop_all_replies : bool
        Drop every reply: a controller whose acknowledgements never arrive.
    reply_delay_s : float
        Send each reply this many seconds late.
    corrupt_replies : int
        Flip one bit in each of the next this many replies.
    garbage_before_reply : bytes
        Bytes sent before every reply (line noise).
    """

    drop_replies: int = 0
    drop_all_replies: bool = False
    reply_delay_s: float = 0.0
    corrupt_replies: int = 0
    garbage_before_reply: bytes = b""


class FirmwareEndpoint:
    """Feed received bytes; collect the replies due, with their send instants.

    Thread-safe: the I/O thread feeds bytes while tests read LED state and inject faults.
    """

    def __init__(self, firmware: EmulatedFirmware, faults: FaultPlan | None = None, *, seed: int = 0) -> None:
        self.firmware = firmware
        self.faults = faults or FaultPlan()
        self.decoder = StreamDecoder()
        self.lock = threading.RLock()
        self.replies_dropped = 0
        self._random = random.Random(seed)

    def receive(self, data: bytes, now_s: float) -> list[tuple[float, bytes]]:
        """Process bytes from the host; return ``(due_s, bytes)`` to send, in order."""
        with self.lock:
            outgoing = []
            for frame in self.decoder.feed(data):
                reply = self.firmware.handle(frame, now_s)
                outgoing.extend(self._apply_faults(reply, now_s))
            return outgoing

    def tick(self, now_s: float) -> None:
        with self.lock:
            self.firmware.tick(now_s)

    def reboot(self, now_s: float) -> None:
        """Power-cycle the firmware; bytes half-received are lost, as on a real reset."""
        with self.lock:
            self.firmware.boot(now_s)
            self.decoder.reset()

    def refuse(self, command: Command, code: ErrorCode) -> None:
        """NACK every future ``command`` with ``code`` instead of executing it."""
        with self.lock:
            self.firmware.refusals[command] = code

    def lit(self) -> dict[int, int]:
        """LEDs that are on, ``{led_1based: wire_level}``."""
        with self.lock:
            return self.firmware.lit

    def _apply_faults(self, reply: bytes, now_s: float) -> list[tuple[float, bytes]]:
        faults = self.faults
        if faults.drop_all_replies or faults.drop_replies > 0:
            faults.drop_replies = max(0, faults.drop_replies - 1)
            self.replies_dropped += 1
            return []
        if faults.corrupt_replies > 0:
            faults.corrupt_replies -= 1
            corrupted = bytearray(reply)
            # Keep the delimiter intact so only this reply is lost, not the next one too.
            position = self._random.randrange(len(corrupted) - 1)
            corrupted[position] ^= 1 << self._random.randrange(8)
            reply = bytes(corrupted)
        # A leading delimiter ends any garbage the host has half-read, as PROTOCOL.md allows.
        return [(now_s + faults.reply_delay_s, faults.garbage_before_reply + DELIMITER + reply)]
