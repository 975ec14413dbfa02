"""WS-BD capture ids: UUIDs that name a capture of our store and the format to return.

WS-BD capture ids are UUIDs; ours are ``20261216T064000Z-0123abcd``. The UUID is written
from the store's id, so nothing needs remembering: REST and WS-BD see the same capture,
and retention or a deletion over REST removes it for WS-BD too. Layout (RFC 9562 version
8, variant 10)::

    YYYYMMDD-HHMM-8SSf-8000-0000rrrrrrrr

with the capture's UTC date and time in decimal digits, ``f`` the format's code (one hex
digit) and ``rrrrrrrr`` the store id's last 8 hex digits (its millisecond and random bits).
"""

from __future__ import annotations

import re

from appliance.storage.store import CAPTURE_ID

_UUID = re.compile(r"([0-9]{8})-([0-9]{4})-8([0-9]{2})([0-9a-f])-8000-0000([0-9a-f]{8})")


def to_uuid(capture_id: str, format_code: int) -> str:
    """The WS-BD capture id of store capture ``capture_id`` returned in format ``format_code``."""
    if not CAPTURE_ID.fullmatch(capture_id) or not 0 <= format_code < 16:
        raise ValueError(f"cannot name capture {capture_id!r} in format {format_code}")
    date, time, random = capture_id[:8], capture_id[9:15], capture_id[17:]
    return f"{date}-{time[:4]}-8{time[4:]}{format_code:x}-8000-0000{random}"


def from_uuid(text: str) -> tuple[str, int] | None:
    """``(store capture id, format code)`` named by a WS-BD capture id, None if it names none."""
    match = _UUID.fullmatch(text.lower())
    if match is None:
        return None
    date, hours_minutes, seconds, code, random = match.groups()
    return f"{date}T{hours_minutes}{seconds}Z-{random}", int(code, 16)
