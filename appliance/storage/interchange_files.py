"""A stored print in the interchange formats: what the downloads and ``appliance export`` serve.

Reads a results folder through a ``Reader`` (``result.json`` and ``fingerprint.png``), so
that the same code serves the store (decrypted on the way) and a folder on disk.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import io
import json
from typing import Any

import numpy as np

from appliance.config import InterchangeConfig
from appliance.errors import BadInput, NotFound
from appliance.interchange import an2, iso19794_4, nbis_engine
from appliance.interchange.fingers import check_subject, finger_name
from appliance.interchange.resolution import is_matching_resolution
from appliance.interchange.wsq import MEDIA_TYPE as WSQ_MEDIA_TYPE
from appliance.interchange.wsq import encode_wsq
from appliance.storage import formats
from appliance.storage.results import Reader

# Download format -> (media type, file name suffix).
INTERCHANGE_FORMATS = {
    "wsq": (WSQ_MEDIA_TYPE, ".wsq"),
    "iso19794-4": (iso19794_4.MEDIA_TYPE, ".fir"),
    "iso19794-2": ("application/octet-stream", ".fmr"),
    "an2": (an2.MEDIA_TYPE, ".an2"),
}


@dataclasses.dataclass(frozen=True)
class StoredPrint:
    """One results folder's print and what the records say about it."""

    image: np.ndarray
    finger: int
    subject: str | None
    quality: int  # the records' quality byte: NFIQ 2, 254 not computed, 255 failed
    captured_utc: dt.datetime
    source_file: str

    @property
    def file_stem(self) -> str:
        return f"{self.source_file.removesuffix('.zip')}-{finger_name(self.finger)}"


def read_print(read: Reader, *, source_file: str, captured_utc: dt.datetime) -> StoredPrint:
    """The print of a results folder; ``source_file`` names the file with its raw frames.

    A folder on disk is outside input (``appliance export``): ``BadInput`` names what in
    ``result.json`` or ``fingerprint.png`` is not what the pipeline writes."""
    try:
        summary = json.loads(read("result.json"))
    except ValueError:
        raise BadInput("result.json is not JSON") from None
    if not isinstance(summary, dict):
        raise BadInput("result.json must hold an object")
    try:
        png = read("fingerprint.png")
    except NotFound:
        raise NotFound("this result has no 500 ppi print (the capture had no pixel pitch)") from None
    quality = summary.get("quality") or {}
    if not isinstance(quality, dict):
        raise BadInput("result.json: quality must be an object")
    finger, nfiq2 = summary.get("finger", 0), quality.get("nfiq2")
    if not _is_int(finger) or not 0 <= finger <= 10:
        raise BadInput(f"result.json: finger must be a finger position 0-10, got {finger!r:.40}")
    if nfiq2 is not None and not (_is_int(nfiq2) and 0 <= nfiq2 <= 100):
        raise BadInput(f"result.json: quality.nfiq2 must be a score 0-100 or null, got {nfiq2!r:.40}")
    subject = summary.get("subject")
    try:
        image = formats.decode_png(png, what="fingerprint.png")
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    if image.dtype != np.uint8 or image.ndim != 2:
        raise BadInput(f"fingerprint.png must be 8-bit greyscale, got {image.dtype} with shape {image.shape}")
    ppi = _declared_ppi(png)
    if ppi is not None and not is_matching_resolution(ppi):  # the records would say 500
        raise BadInput(f"fingerprint.png is at {ppi:.0f} ppi; the interchange records are 500 ppi prints")
    return StoredPrint(
        image=image,
        finger=finger,
        subject=None if subject is None else check_subject(subject),
        quality=nbis_engine.record_quality(nfiq2, attempted=bool(quality.get("nfiq2_attempted"))),
        captured_utc=captured_utc,
        source_file=source_file,
    )


def _declared_ppi(png: bytes) -> float | None:
    """The resolution a PNG's pHYs declares (Pillow reads the header only), if any."""
    import PIL.Image

    try:
        with PIL.Image.open(io.BytesIO(png), formats=["PNG"]) as image:
            dpi = image.info.get("dpi")
    except (OSError, ValueError):  # OpenCV read it already; a header Pillow balks at declares nothing
        return None
    return float(dpi[0]) if dpi else None


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def fingerprint_bytes(stored: StoredPrint, fmt: str, identity: InterchangeConfig) -> bytes:
    """The print as WSQ or as an ISO/IEC 19794-4 record (PNG is the stored file itself)."""
    formats.check_format(fmt, ("wsq", "iso19794-4"))
    wsq = encode_wsq(stored.image)
    if fmt == "wsq":
        return wsq
    height, width = stored.image.shape
    return iso19794_4.finger_image_record(wsq, width=width, height=height, finger=stored.finger,
                                          quality=stored.quality, capture_device_id=identity.capture_device_id)


def template_bytes(stored: StoredPrint, identity: InterchangeConfig) -> bytes:
    """The print's ISO/IEC 19794-2:2005 minutiae template; its finger quality is NFIQ 2's
    score, 0 when there is none (the 2005 record has no code for "not computed")."""
    quality = stored.quality if stored.quality <= 100 else 0
    return nbis_engine.iso19794_2_template(stored.image, finger=stored.finger, quality=quality,
                                           capture_device_id=identity.capture_device_id)


def transaction_bytes(prints: list[StoredPrint], identity: InterchangeConfig, *, control_number: str) -> bytes:
    """One ANSI/NIST-ITL transaction with a Type-14 record for each print (one subject)."""
    subjects = {p.subject for p in prints}
    if len(subjects) > 1:
        raise BadInput("the prints of one transaction must share one subject")
    header = an2.TransactionHeader(
        control_number=control_number,
        originating_agency=identity.originating_agency,
        destination_agency=identity.destination_agency,
        transaction_type=identity.transaction_type,
        device=an2.Device(identity.device_make, identity.device_model, identity.device_serial),
        subject=subjects.pop(),
    )
    fingers = []
    for stored in prints:
        height, width = stored.image.shape
        fingers.append(an2.FingerImage(finger=stored.finger, wsq=encode_wsq(stored.image), width=width,
                                       height=height, quality=stored.quality, captured_utc=stored.captured_utc,
                                       source_file=stored.source_file))
    return an2.transaction(header, fingers)
