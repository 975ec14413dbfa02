"""ISO/IEC 19794-2:2005 finger minutiae record, written and read field by field.

Layout (all integers big-endian)::

    record header, 24 bytes
      0  4  format identifier        "FMR\\0"
      4  4  version                  " 20\\0"
      8  4  record length            whole record, bytes
     12  2  capture equipment        certification (4 bits), capture device type ID (12 bits)
     14  2  image size x, 16 2 y     pixels
     18  2  x resolution, 20 2 y     pixels per centimetre (197 for 500 ppi)
     22  1  number of finger views
     23  1  reserved                 0
    each finger view
      0  1  finger position          0-10
      1  1  view number (4 bits), impression type (4 bits)
      2  1  finger quality           0-100
      3  1  number of minutiae
      4  6  each minutia: type (2 bits: 1 ridge ending, 2 bifurcation, 0 other) and x
            (14 bits); 2 reserved bits and y (14 bits); angle in 360/256 degree steps,
            counter-clockwise from the image's +x axis; quality 1-100 (0 not reported)
         2  extended data block length, then that many bytes (0: none)

Coordinates are pixels from the image's top left corner, y growing downwards.
"""

from __future__ import annotations

import dataclasses
import struct

from appliance.errors import BadInput
from appliance.interchange.fingers import FINGER_NAMES, finger_position
from appliance.interchange.resolution import is_matching_resolution

FORMAT_ID = b"FMR\x00"
VERSION = b" 20\x00"
RECORD_HEADER = struct.Struct(">4s4sIHHHHHBB")
VIEW_HEADER = struct.Struct(">BBBB")
MINUTIA = struct.Struct(">HHBB")
EXTENDED_LENGTH = struct.Struct(">H")
ANGLE_STEP_DEG = 360.0 / 256.0
# 19794-2:2005's impression codes stop at 8 (swipe): no contactless code, and readers
# refuse what they do not know. The print is laid out as a rolled print is.
IMPRESSION_LIVE_SCAN_ROLLED = 1
MINUTIA_KINDS = ("other", "ridge_ending", "bifurcation")
MAX_MINUTIAE = 255  # the count is one byte
CM_PER_INCH = 2.54


def pixels_per_cm(ppi: float) -> int:
    return round(ppi / CM_PER_INCH)


@dataclasses.dataclass(frozen=True)
class Minutia:
    """One minutia: pixel position, direction (degrees counter-clockwise from +x, 0-360),
    ``kind`` one of ``MINUTIA_KINDS``, ``quality`` 1-100 (0 not reported)."""

    x_px: int
    y_px: int
    angle_deg: float
    kind: str
    quality: int


@dataclasses.dataclass(frozen=True)
class MinutiaeRecord:
    """One finger view of a minutiae record: the image it was found in and its minutiae."""

    width_px: int
    height_px: int
    ppi: float
    finger: int
    quality: int  # 0-100
    minutiae: tuple[Minutia, ...]
    impression: int = IMPRESSION_LIVE_SCAN_ROLLED
    capture_device_id: int = 0


def packed_minutia(minutia: Minutia, quality: int) -> bytes:
    """The six bytes of one minutia, with ``quality`` as its last byte (the bindings'
    own layout keeps another scale there)."""
    if not (0 <= minutia.x_px < 1 << 14 and 0 <= minutia.y_px < 1 << 14):
        raise ValueError(f"minutia at ({minutia.x_px}, {minutia.y_px}) does not fit 14-bit coordinates")
    kind = MINUTIA_KINDS.index(minutia.kind)
    angle = round(minutia.angle_deg / ANGLE_STEP_DEG) % 256
    return MINUTIA.pack(kind << 14 | minutia.x_px, minutia.y_px, angle, quality)


def minutiae_record(record: MinutiaeRecord) -> bytes:
    """The record as ISO/IEC 19794-2:2005 bytes, one finger view, no extended data.

    Raises ``ValueError`` for a field the format cannot hold (our own values, never the
    kiosk's: they are checked where they come in), ``BadInput`` for a finger position
    that is not a code 0-10."""
    if not 0 <= record.quality <= 100:
        raise ValueError(f"finger quality must be 0-100, got {record.quality}")
    if len(record.minutiae) > MAX_MINUTIAE:
        raise ValueError(f"a finger view holds at most {MAX_MINUTIAE} minutiae, got {len(record.minutiae)}")
    if not 0 <= record.capture_device_id < 1 << 12:
        raise ValueError(f"capture device ID must be 0-4095 (12 bits), got {record.capture_device_id}")
    if not (0 < record.width_px < 1 << 16 and 0 < record.height_px < 1 << 16):
        raise ValueError(f"image size {record.width_px} x {record.height_px} does not fit the record")
    resolution = pixels_per_cm(record.ppi)
    body = [VIEW_HEADER.pack(finger_position(record.finger), record.impression & 0x0F, record.quality,
                             len(record.minutiae))]
    for minutia in record.minutiae:
        if not (0 <= minutia.x_px < record.width_px and 0 <= minutia.y_px < record.height_px):
            raise ValueError(f"minutia at ({minutia.x_px}, {minutia.y_px}) lies outside the image")
        if not 0 <= minutia.quality <= 100:
            raise ValueError(f"minutia quality must be 0-100, got {minutia.quality}")
        body.append(packed_minutia(minutia, minutia.quality))
    body.append(EXTENDED_LENGTH.pack(0))
    length = RECORD_HEADER.size + sum(map(len, body))
    header = RECORD_HEADER.pack(FORMAT_ID, VERSION, length, record.capture_device_id,
                                record.width_px, record.height_px, resolution, resolution, 1, 0)
    return header + b"".join(body)


def read_minutiae_record(data: bytes, *, what: str = "template") -> MinutiaeRecord:
    """The first finger view of an ISO/IEC 19794-2:2005 record.

    Raises ``BadInput`` naming ``what`` and the field at fault: another format or
    version, a length that is not the data's, no finger view, a resolution other than
    500 ppi (minutiae distances are in pixels, so a matcher compares like with like only
    at one resolution), a truncated view, bytes past a record's only view, a finger
    position, finger quality, minutia type, place or quality outside its range. The
    equipment's certification bits and device ID, the view number, the impression type
    and reserved bits are taken as they come (no matcher uses them); views after the
    first are skipped unread.
    """
    def refuse(reason: str) -> BadInput:
        return BadInput(f"{what} is not a valid ISO/IEC 19794-2:2005 minutiae record: {reason}", field=what)

    data = bytes(data)
    if len(data) < RECORD_HEADER.size:
        raise refuse(f"{len(data)} bytes, shorter than the {RECORD_HEADER.size}-byte record header")
    (format_id, version, length, equipment, width, height, x_resolution, y_resolution, views,
     _reserved) = RECORD_HEADER.unpack_from(data)
    if format_id != FORMAT_ID:
        raise refuse(f"format identifier {format_id!r}, not {FORMAT_ID!r}")
    if version != VERSION:
        raise refuse(f"version {version!r}, not {VERSION!r} (2005)")
    if length != len(data):
        raise refuse(f"the header gives a length of {length} bytes, the data has {len(data)}")
    if width == 0 or height == 0:
        raise refuse(f"image size {width} x {height}")
    if x_resolution == 0 or y_resolution == 0:
        raise refuse("it declares no resolution (0 pixels per centimetre); templates this appliance wrote "
                     "before it wrote the 2005 layout itself must be exported again")
    for name, resolution in (("x", x_resolution), ("y", y_resolution)):
        if not is_matching_resolution(resolution * CM_PER_INCH):
            raise refuse(f"{name} resolution {resolution} pixels/cm ({resolution * CM_PER_INCH:.0f} ppi); "
                         "it must be 500 ppi (197 pixels/cm)")
    if views == 0:
        raise refuse("it holds no finger view")
    offset = RECORD_HEADER.size
    if offset + VIEW_HEADER.size > len(data):
        raise refuse("the finger view's header is cut off")
    position, view_and_impression, quality, count = VIEW_HEADER.unpack_from(data, offset)
    if position >= len(FINGER_NAMES):
        raise refuse(f"finger position {position}, not 0-{len(FINGER_NAMES) - 1}")
    if quality > 100:
        raise refuse(f"finger quality {quality}, not 0-100")
    offset += VIEW_HEADER.size
    if offset + count * MINUTIA.size + EXTENDED_LENGTH.size > len(data):
        raise refuse(f"the view announces {count} minutiae, the data ends before them")
    minutiae = []
    for index in range(count):
        type_and_x, reserved_and_y, angle, minutia_quality = MINUTIA.unpack_from(data, offset + index * MINUTIA.size)
        kind, x, y = type_and_x >> 14, type_and_x & 0x3FFF, reserved_and_y & 0x3FFF
        if kind >= len(MINUTIA_KINDS):
            raise refuse(f"minutia {index + 1} has type {kind}, not 0-2")
        if x >= width or y >= height:
            raise refuse(f"minutia {index + 1} at ({x}, {y}) lies outside the {width} x {height} image")
        if minutia_quality > 100:
            raise refuse(f"minutia {index + 1} has quality {minutia_quality}, not 0-100")
        minutiae.append(Minutia(x, y, angle * ANGLE_STEP_DEG, MINUTIA_KINDS[kind], minutia_quality))
    offset += count * MINUTIA.size
    (extended,) = EXTENDED_LENGTH.unpack_from(data, offset)
    end = offset + EXTENDED_LENGTH.size + extended
    if end > len(data):
        raise refuse(f"the extended data block announces {extended} bytes, the data ends before them")
    if views == 1 and end != len(data):
        raise refuse(f"{len(data) - end} bytes follow the record's only finger view")
    return MinutiaeRecord(width_px=width, height_px=height, ppi=x_resolution * CM_PER_INCH, finger=position,
                          quality=quality, minutiae=tuple(minutiae), impression=view_and_impression & 0x0F,
                          capture_device_id=equipment & 0x0FFF)
