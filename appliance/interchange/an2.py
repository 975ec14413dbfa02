"""ANSI/NIST-ITL 1-2011 transactions (traditional binary encoding), written with IDEMIA's ``nistitl``.

One Type-1 transaction record, a Type-2 record carrying the subject reference when there
is one, and one Type-14 record per finger:

| field | content |
|---|---|
| 14.003 IMP | 25, rolled-equivalent contactless (NIST SP 500-334: never a contact code) |
| 14.004 SRC | originating agency |
| 14.005 FCD | capture date |
| 14.006/007 HLL, VLL | width and height, pixels |
| 14.008-010 SLC, THPS, TVPS | 1 (ppi), 500, 500 |
| 14.011 CGA, 14.012 BPX | WSQ20, 8 |
| 14.013 FGP | finger position 0-10 |
| 14.020 COM | contactless capture, and where its original sensor data are |
| 14.024 FQM | NFIQ 2 score (254 not computed, 255 failed), algorithm NIST (0101) NFIQ 2.3 (57) |
| 14.904 MMS | device make, model, serial |
| 14.994 EFR | the file with the raw frames and capture.json (SP 500-334: keep the sensor data) |
| 14.999 DATA | the WSQ image |
"""

from __future__ import annotations

import dataclasses
import datetime as dt

import nistitl

from appliance.errors import BadInput
from appliance.interchange.fingers import finger_position
from appliance.validation import has_control_characters

MEDIA_TYPE = "application/octet-stream"
VERSION = "0500"  # ANSI/NIST-ITL 1-2011
NATIVE_RESOLUTION_PPMM = "19.69"  # 500 ppi in pixels per millimetre, as 1.011 and 1.012 write it
IMPRESSION_CONTACTLESS_ROLLED = 25
# The CBEFF identifiers NFIQ 2 reports for itself: vendor NIST 0x0101, NFIQ 2.3 0x39.
NFIQ2_VENDOR = "0101"
NFIQ2_PRODUCT = 0x39


@dataclasses.dataclass(frozen=True)
class FingerImage:
    """One finger of a transaction: a WSQ print at 500 ppi and what is known about it.

    quality: NFIQ 2 0-100, or 254 (not computed) / 255 (computation failed).
    source_file: name of the file holding the capture's raw frames and capture.json.
    """

    finger: int
    wsq: bytes
    width: int
    height: int
    quality: int
    captured_utc: dt.datetime
    source_file: str


@dataclasses.dataclass(frozen=True)
class Device:
    make: str
    model: str
    serial: str


@dataclasses.dataclass(frozen=True)
class TransactionHeader:
    control_number: str
    originating_agency: str
    destination_agency: str
    transaction_type: str
    device: Device
    subject: str | None = None
    created_utc: dt.datetime = dataclasses.field(default_factory=lambda: dt.datetime.now(dt.timezone.utc))


def _type14(index: int, finger: FingerImage, header: TransactionHeader) -> nistitl.AsciiRecord:
    record = nistitl.AsciiRecord(14)
    record.IDC = index
    record.IMP = str(IMPRESSION_CONTACTLESS_ROLLED)
    record.SRC = header.originating_agency
    record.FCD = finger.captured_utc.strftime("%Y%m%d")
    record.HLL = str(finger.width)
    record.VLL = str(finger.height)
    record.SLC = "1"
    record.THPS = "500"
    record.TVPS = "500"
    record.CGA = "WSQ20"
    record.BPX = "8"
    record.FGP = str(finger_position(finger.finger))
    record.COM = f"contactless photometric stereo, rolled equivalent; original sensor data in {finger.source_file}"
    record += nistitl.Field(14, 24, [[str(finger.finger), str(finger.quality), NFIQ2_VENDOR, str(NFIQ2_PRODUCT)]])
    record += nistitl.Field(14, 904, [[header.device.make, header.device.model, header.device.serial]])
    record += nistitl.Field(14, 994, finger.source_file)
    record.DATA = finger.wsq
    return record


def _check_text(name: str, value: str) -> None:
    """``BadInput`` if ``value`` holds a control character: the four separators (0x1C-0x1F)
    end fields and records, so one inside a value would forge the fields after it."""
    if has_control_characters(value):
        raise BadInput(f"{name} may not hold control characters (ANSI/NIST-ITL separators among them)", field=name)


def transaction(header: TransactionHeader, fingers: list[FingerImage]) -> bytes:
    """The transaction's bytes: Type-1, Type-2 (with a subject), one Type-14 per finger.

    Raises ``BadInput`` naming a text that holds a control character."""
    if not fingers:
        raise ValueError("a transaction needs at least one finger")
    texts = {"control number": header.control_number, "originating agency": header.originating_agency,
             "destination agency": header.destination_agency, "transaction type": header.transaction_type,
             "device make": header.device.make, "device model": header.device.model,
             "device serial": header.device.serial, "subject": header.subject or ""}
    texts.update({f"source file of finger {finger.finger}": finger.source_file for finger in fingers})
    for name, value in texts.items():
        _check_text(name, value)
    message = nistitl.Message()
    type1 = message[0]
    type1.VER = VERSION
    type1.TOT = header.transaction_type
    type1.DAT = header.created_utc.strftime("%Y%m%d")
    type1.DAI = header.destination_agency
    type1.ORI = header.originating_agency
    type1.TCN = header.control_number
    type1.NSR = NATIVE_RESOLUTION_PPMM
    type1.NTR = NATIVE_RESOLUTION_PPMM
    type1.GMT = header.created_utc.astimezone(dt.timezone.utc).strftime("%Y%m%d%H%M%SZ")
    if header.subject is not None:
        type2 = nistitl.AsciiRecord(2)
        type2.IDC = 0
        type2 += nistitl.Field(2, 3, header.subject)  # 2.003: the kiosk's subject reference
        message += type2
    for index, finger in enumerate(fingers, start=1):
        message += _type14(index, finger, header)
    return message.NIST
