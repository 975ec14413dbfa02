"""Frames on the wire: ``COBS(length | seq | command | payload | CRC-16) 0x00``.

Pure functions and a streaming decoder, no I/O. The CRC is CRC-16/CCITT-FALSE
(polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR) over
``length | seq | command | payload``, sent little-endian. The length byte counts the
payload only; it exists so that a frame cut in two by a corrupted byte that became 0x00
cannot pass as a shorter frame.
"""

from __future__ import annotations

import binascii
import collections
import dataclasses

from cobs import cobs

from firmware_protocol.constants import (
    CRC_BYTES,
    HEADER_BYTES,
    MAX_ENCODED_BYTES,
    MAX_PAYLOAD_BYTES,
    MIN_FRAME_BYTES,
)

DELIMITER = b"\x00"

DROP_REASONS = ("cobs", "length", "crc", "overflow")


class FrameError(ValueError):
    """A run of bytes between delimiters is not a valid frame.

    Attributes
    ----------
    reason : str
        One of ``DROP_REASONS``: ``"cobs"`` (not valid COBS), ``"length"`` (size disagrees with the
        length byte, or too short to hold a header and CRC), ``"crc"`` (checksum
        mismatch) or ``"overflow"`` (no delimiter within the longest possible frame).
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded frame: sequence number, command code and raw payload."""

    seq: int
    command: int
    payload: bytes = b""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value 0x29B1 for ``b"123456789"``)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(frame: Frame) -> bytes:
    """The bytes to send for ``frame``, delimiter included."""
    if not 0 <= frame.seq <= 0xFF or not 0 <= frame.command <= 0xFF:
        raise ValueError(f"seq and command must be bytes, got {frame.seq}, {frame.command}")
    if len(frame.payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(frame.payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    body = bytes((len(frame.payload), frame.seq, frame.command)) + frame.payload
    body += crc16(body).to_bytes(CRC_BYTES, "little")
    return cobs.encode(body) + DELIMITER


def decode_frame(encoded: bytes) -> Frame:
    """Decode the bytes between two delimiters; raises ``FrameError`` saying why not."""
    if len(encoded) > MAX_ENCODED_BYTES:
        raise FrameError("overflow", f"{len(encoded)} bytes without a delimiter")
    try:
        body = cobs.decode(encoded)
    except cobs.DecodeError as exc:
        raise FrameError("cobs", str(exc)) from None
    if len(body) < MIN_FRAME_BYTES:
        raise FrameError("length", f"{len(body)} bytes is shorter than header and CRC")
    declared = body[0]
    actual = len(body) - HEADER_BYTES - CRC_BYTES
    if declared != actual:
        raise FrameError("length", f"length byte says {declared} payload bytes, frame holds {actual}")
    expected = int.from_bytes(body[-CRC_BYTES:], "little")
    if crc16(body[:-CRC_BYTES]) != expected:
        raise FrameError("crc", f"CRC {crc16(body[:-CRC_BYTES]):#06x} != {expected:#06x}")
    return Frame(seq=body[1], command=body[2], payload=bytes(body[HEADER_BYTES:-CRC_BYTES]))


class StreamDecoder:
    """Cut a byte stream into frames, resynchronising on every delimiter.

    Whatever lies between two delimiters is tried as one frame; a run that fails is
    dropped and counted by reason, so garbage costs at most the frame it touches. Empty
    runs (consecutive delimiters, e.g. the zero padding of a HID report) are not frames
    and are not counted. Bytes beyond the longest possible frame are discarded up to the
    next delimiter so that noise cannot grow the buffer.

    Attributes
    ----------
    drops : collections.Counter
        Dropped runs by ``FrameError.reason``.
    last_error : FrameError or None
        Why the most recent run was dropped.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._discarding = False
        self.drops: collections.Counter[str] = collections.Counter()
        self.last_error: FrameError | None = None

    @property
    def dropped(self) -> int:
        """Total runs dropped so far."""
        return sum(self.drops.values())

    def reset(self) -> None:
        """Forget buffered bytes (after flushing the port or a reconnect); keep counters."""
        self._buffer.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the frames they completed, oldest first."""
        self._buffer += data
        frames = []
        while (end := self._buffer.find(0)) >= 0:
            run = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            if self._discarding:
                self._discarding = False
                continue
            if not run:
                continue
            try:
                frames.append(decode_frame(run))
            except FrameError as exc:
                self._drop(exc)
        if len(self._buffer) > MAX_ENCODED_BYTES:
            if not self._discarding:
                self._drop(FrameError("overflow", f"{len(self._buffer)} bytes without a delimiter"))
            self._buffer.clear()
            self._discarding = True
        return frames

    def _drop(self, error: FrameError) -> None:
        self.drops[error.reason] += 1
        self.last_error = error
