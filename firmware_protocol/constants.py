"""Numbers every implementation of the protocol must agree on.

Timing values are what the host expects of the firmware and what the firmware may
expect of the host; PROTOCOL.md section "Timing" explains each one.
"""

PROTOCOL_MAJOR = 1
"""Incremented for changes an older peer cannot understand; peers refuse a mismatch."""

PROTOCOL_MINOR = 0
"""Incremented for compatible additions (new commands, fields appended to replies)."""

MAX_PAYLOAD_BYTES = 48
"""Largest payload of one frame, chosen so that any frame fits one 64-byte HID report."""

HEADER_BYTES = 3
"""``length | seq | command`` in front of the payload."""

CRC_BYTES = 2

MIN_FRAME_BYTES = HEADER_BYTES + CRC_BYTES
MAX_FRAME_BYTES = HEADER_BYTES + MAX_PAYLOAD_BYTES + CRC_BYTES

MAX_ENCODED_BYTES = MAX_FRAME_BYTES + 1
"""COBS adds one byte per 254 bytes: a frame needs at most this before its delimiter."""

FIRMWARE_REPLY_DEADLINE_MS = 20
"""The firmware answers every valid frame within this time after its delimiter."""

HOST_ACK_TIMEOUT_MS = 100
"""Default time the host waits for a reply before sending the same frame again."""

HOST_RETRIES = 3
"""Default number of re-sends (same bytes, same seq) before the host gives up."""

HEARTBEAT_PERIOD_MS = 200
"""The host sends ``HEARTBEAT`` at least this often while a session is open."""

WATCHDOG_TIMEOUT_MS = 1000
"""LED-off deadline: with no valid frame for this long the firmware switches all LEDs off."""
