"""Encoding of result arrays into the file formats of the design (npy, PNG, TIFF)."""

from __future__ import annotations

import io

import cv2
import numpy as np
import tifffile

from appliance.errors import BadInput

MEDIA_TYPES = {"npy": "application/octet-stream", "png": "image/png", "tiff": "image/tiff"}


def npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def tiff_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, array, photometric="minisblack" if array.ndim == 2 else "rgb")
    return buffer.getvalue()


def png_bytes(image: np.ndarray, *, dpi: float | None = None) -> bytes:
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("PNG encoding failed")
    data = encoded.tobytes()
    return data if dpi is None else with_png_dpi(data, dpi)


def with_png_dpi(png: bytes, dpi: float) -> bytes:
    """Insert a ``pHYs`` chunk (pixels per metre) after IHDR so viewers know the scale."""
    import struct
    import zlib

    per_metre = int(round(dpi / 0.0254))
    body = b"pHYs" + struct.pack(">IIB", per_metre, per_metre, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    ihdr_end = 8 + 4 + 4 + 13 + 4
    return png[:ihdr_end] + chunk + png[ihdr_end:]


def depth_png(depth: np.ndarray) -> tuple[bytes, float, float]:
    """16-bit PNG of depth with ``depth = offset + value * scale``, 0 off the mask.

    Returns the PNG and ``(offset, scale)`` in the depth's unit.
    """
    finite = np.isfinite(depth)
    if not finite.any():
        return png_bytes(np.zeros(depth.shape, np.uint16)), 0.0, 1.0
    low, high = float(depth[finite].min()), float(depth[finite].max())
    scale = max(high - low, 1e-9) / 65534.0
    offset = low - scale  # value 0 is reserved for "off the mask"
    values = np.zeros(depth.shape, dtype=np.uint16)
    values[finite] = np.clip(np.rint((depth[finite] - offset) / scale), 1, 65535).astype(np.uint16)
    return png_bytes(values), offset, scale


def normals_preview(normals: np.ndarray) -> np.ndarray:
    """8-bit RGB preview ``(H, W, 3)`` as ``(n + 1) / 2``, black off the mask (BGR for OpenCV)."""
    rgb = np.nan_to_num((normals + 1.0) / 2.0 * 255.0, nan=0.0)
    return np.clip(rgb, 0, 255).astype(np.uint8)[..., ::-1]


def grey_preview(values: np.ndarray) -> np.ndarray:
    """8-bit preview of a float map scaled to its 1st-99th percentile, black off the mask."""
    finite = np.isfinite(values)
    out = np.zeros(values.shape, dtype=np.uint8)
    if finite.any():
        low, high = np.percentile(values[finite], [1, 99])
        out[finite] = np.clip((values[finite] - low) / max(high - low, 1e-12) * 255, 0, 255).astype(np.uint8)
    return out


def check_format(name: str, allowed: tuple[str, ...]) -> str:
    if name not in allowed:
        raise BadInput(f"format {name!r} is not available here; choose one of {', '.join(allowed)}")
    return name
