"""The data and metadata a WS-BD download returns for a stored capture, in each output format."""

from __future__ import annotations

import datetime as dt
import io
from typing import Any

import cv2

from appliance.api.downloads import write_zip
from appliance.api.wsbd.documents import Resolution
from appliance.api.wsbd.parameters import FINGER_POSITIONS, MODALITY, OutputFormat
from appliance.config import InterchangeConfig
from appliance.pipeline.ridges import PPI_500_MM
from appliance.storage import formats
from appliance.storage.interchange_files import fingerprint_bytes, read_print
from appliance.storage.results import artifact_bytes
from appliance.storage.store import CaptureStore, capture_time

MM_PER_INCH = 25.4
DEPTH_UNITS = {"mm": "Millimetres", "px": "Pixels"}
SUBMODALITIES = {code: name for name, code in FINGER_POSITIONS.items()}


def _ppi(pitch_mm: float) -> Resolution:
    ppi = MM_PER_INCH / pitch_mm
    return Resolution(ppi, ppi, "ppi")


def metadata(record: dict[str, Any], fmt: OutputFormat, *, pixel_pitch_mm: float) -> dict[str, Any]:
    """What a download says of a capture before its data: format, finger, date, resolution, quality."""
    values: dict[str, Any] = {"contentType": fmt.content_type, "outputFormat": fmt.name, "modality": MODALITY}
    finger = record.get("finger", 0)
    if finger in SUBMODALITIES:
        values["submodality"] = SUBMODALITIES[finger]
    values["fingerPosition"] = finger
    values["captureDate"] = dt.datetime.fromisoformat(record["created"])
    values["resolution"] = _ppi(PPI_500_MM if fmt.name.startswith("print") else pixel_pitch_mm)
    values["applianceCaptureId"] = record["id"]
    quality = record.get("quality") or {}
    if quality.get("nfiq2") is not None:
        values["nfiq2"] = int(quality["nfiq2"])
    if quality.get("verdict") is not None:
        values["verdict"] = quality["verdict"]
    return values


def data(store: CaptureStore, capture_id: str, fmt: OutputFormat,
         identity: InterchangeConfig) -> tuple[bytes, dict[str, Any]]:
    """The bytes of ``capture_id`` in ``fmt`` and metadata that only the data itself gives."""
    if fmt.name == "rawFrames":
        archive = io.BytesIO()
        write_zip(archive, store, capture_id, folder="capture/")
        return archive.getvalue(), {}
    if fmt.name == "printWsq":
        stored = read_print(lambda name: store.read_bytes(capture_id, f"results/{name}"),
                            source_file=f"{capture_id}.zip", captured_utc=capture_time(capture_id))
        height, width = stored.image.shape
        return fingerprint_bytes(stored, "wsq", identity), {"width": width, "height": height}
    body, extra = image(store, capture_id, fmt)
    return body, {**extra, **size_of(body)}


def description(store: CaptureStore, capture_id: str, fmt: OutputFormat) -> dict[str, Any]:
    """The metadata ``data`` gives beside the bytes (an image's size, a depth map's scale),
    for ``download/{id}/info``: the print's size is its PNG's, whatever it is encoded in."""
    if fmt.name == "rawFrames":
        return {}
    if fmt.name == "printWsq":
        return size_of(store.read_bytes(capture_id, "results/fingerprint.png"))
    body, extra = image(store, capture_id, fmt)
    return {**extra, **size_of(body)}


def image(store: CaptureStore, capture_id: str, fmt: OutputFormat) -> tuple[bytes, dict[str, Any]]:
    """The PNG image behind an image format (the print, or the 16-bit depth map) and its metadata."""

    def read(name: str) -> bytes:
        return store.read_bytes(capture_id, f"results/{name}")

    if fmt.name == "depthMap":
        body, _, headers = artifact_bytes(read, "depth", "png")
        scale = {}
        for name, value in headers.items():  # X-Depth-Offset-mm, X-Depth-Scale-mm (px without a pitch)
            _, _, quantity, unit = name.split("-")
            scale[f"depth{quantity}{DEPTH_UNITS[unit]}"] = float(value)
        return body, scale
    return read("fingerprint.png"), {}


def size_of(png: bytes) -> dict[str, int]:
    height, width = formats.decode_png(png, what="image").shape[:2]
    return {"width": width, "height": height}


def thumbnail(image_png: bytes, max_size: int) -> tuple[bytes, float]:
    """``image_png`` scaled down (never up) so that neither side exceeds ``max_size`` pixels,
    and the scale applied."""
    image = formats.decode_png(image_png, what="image")
    height, width = image.shape[:2]
    scale = min(1.0, max_size / max(height, width))
    if scale < 1.0:
        size = (max(1, round(width * scale)), max(1, round(height * scale)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        scale = size[0] / width
    return formats.png_bytes(image), scale
