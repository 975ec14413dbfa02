"""Turn what ``VideoCapture.read()`` returns into a validated mono ``(H, W)`` image.

OpenCV hands frames over in several shapes depending on backend and settings: V4L2
with ``CAP_PROP_CONVERT_RGB`` = 0 gives the driver's raw buffer as one row of bytes,
image sequences and FFmpeg give an ``(H, W)`` array, a YUYV source may give
``(H, W, 2)``. This module accepts exactly those, keeps the sensor's values untouched
(never rescales 10/12/16-bit data) and rejects anything else with an error that says
what is wrong.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from appliance.errors import CameraFrameInvalid


@dataclasses.dataclass(frozen=True)
class PixelFormat:
    """An uncompressed V4L2 pixel format and how its mono samples are laid out."""

    fourcc: str
    bytes_per_pixel: int
    sample_dtype: np.dtype
    # Byte offset of the luma sample within each pixel's bytes (YUYV: Y0 U Y1 V).
    luma_byte_offset: int = 0

    @property
    def code(self) -> int:
        """The FOURCC as the integer OpenCV's ``CAP_PROP_FOURCC`` uses."""
        return fourcc_code(self.fourcc)


GREY = PixelFormat("GREY", bytes_per_pixel=1, sample_dtype=np.dtype(np.uint8))
Y16 = PixelFormat("Y16 ", bytes_per_pixel=2, sample_dtype=np.dtype("<u2"))
YUYV = PixelFormat("YUYV", bytes_per_pixel=2, sample_dtype=np.dtype(np.uint8))

PIXEL_FORMATS = {"GREY": GREY, "Y16": Y16, "YUYV": YUYV}


def fourcc_code(fourcc: str) -> int:
    """Integer code of a four-character code such as ``"Y16 "`` (padded with spaces)."""
    text = fourcc.ljust(4)
    if len(text) != 4:
        raise ValueError(f"a FOURCC has four characters, not {fourcc!r}")
    return sum(ord(char) << (8 * index) for index, char in enumerate(text))


def fourcc_text(code: float) -> str:
    """Readable form of an integer FOURCC as ``CAP_PROP_FOURCC`` reports it."""
    value = int(code)
    if value <= 0:
        return f"none ({value})"
    chars = [chr((value >> (8 * index)) & 0xFF) for index in range(4)]
    if all(char.isprintable() for char in chars):
        return "".join(chars).rstrip()
    return f"0x{value:08x}"


def container_format(bit_depth: int) -> PixelFormat:
    """The mono format an already decoded image of ``bit_depth`` bits arrives in."""
    return GREY if bit_depth <= 8 else Y16


@dataclasses.dataclass(frozen=True)
class FrameLayout:
    """What every frame of a camera must look like."""

    width: int
    height: int
    bit_depth: int
    pixel_format: PixelFormat

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def mono_dtype(self) -> np.dtype:
        return np.dtype(np.uint8) if self.bit_depth <= 8 else np.dtype(np.uint16)

    def describe(self) -> str:
        return f"{self.width}x{self.height} {self.pixel_format.fourcc.strip()} {self.bit_depth}-bit"


def decode_mono(image: np.ndarray | None, layout: FrameLayout) -> np.ndarray:
    """The frame as an ``(H, W)`` uint8 or uint16 array with the sensor's own values.

    Raises ``CameraFrameInvalid`` naming what is wrong: empty, colour where mono was
    expected, wrong size, wrong dtype, or values beyond ``layout.bit_depth`` bits.
    """
    if image is None or not isinstance(image, np.ndarray) or image.size == 0:
        raise CameraFrameInvalid(f"empty frame (expected {layout.describe()})")
    if _is_raw_buffer(image, layout):
        mono = _unpack_raw_buffer(image, layout)
    elif image.ndim == 3 and image.shape[2] == 2 and layout.pixel_format is YUYV:
        mono = image[:, :, layout.pixel_format.luma_byte_offset]
    elif image.ndim == 3:
        raise CameraFrameInvalid(
            f"{image.shape[2]}-channel (colour) frame of shape {image.shape} where mono "
            f"{layout.describe()} was expected; the source converts to colour "
            "(CAP_PROP_CONVERT_RGB still on?) or is a colour recording"
        )
    elif image.ndim == 2:
        mono = image
    else:
        raise CameraFrameInvalid(f"frame has {image.ndim} dimensions, shape {image.shape}; expected (H, W)")

    if mono.shape != layout.shape:
        raise CameraFrameInvalid(
            f"frame is {mono.shape[1]}x{mono.shape[0]} (W x H), expected {layout.width}x{layout.height}"
        )
    if mono.dtype != layout.mono_dtype:
        raise CameraFrameInvalid(
            f"frame dtype is {mono.dtype}, expected {layout.mono_dtype} for {layout.bit_depth}-bit data"
        )
    _check_bit_depth(mono, layout.bit_depth)
    return np.ascontiguousarray(mono)


def _is_raw_buffer(image: np.ndarray, layout: FrameLayout) -> bool:
    # OpenCV's V4L2 backend without RGB conversion returns the driver buffer as (1, bytes).
    return image.ndim == 2 and image.shape[0] == 1 and image.dtype == np.uint8 and layout.height > 1


def _unpack_raw_buffer(buffer: np.ndarray, layout: FrameLayout) -> np.ndarray:
    fmt = layout.pixel_format
    row_bytes = layout.width * fmt.bytes_per_pixel
    size = buffer.shape[1]
    # Drivers may pad each row (bytesperline > width * bytes per pixel); accept that, nothing else.
    if size < row_bytes * layout.height or size % layout.height != 0:
        raise CameraFrameInvalid(
            f"raw buffer of {size} bytes cannot hold a {layout.describe()} frame "
            f"({row_bytes * layout.height} bytes expected): wrong size or pixel format"
        )
    stride = size // layout.height
    rows = buffer.reshape(layout.height, stride)[:, :row_bytes]
    if fmt.sample_dtype.itemsize == 2:
        return np.ascontiguousarray(rows).view(fmt.sample_dtype).astype(np.uint16, copy=False)
    per_pixel = rows.reshape(layout.height, layout.width, fmt.bytes_per_pixel)
    return per_pixel[:, :, fmt.luma_byte_offset]


def _check_bit_depth(mono: np.ndarray, bit_depth: int) -> None:
    container_bits = mono.dtype.itemsize * 8
    if bit_depth >= container_bits:
        return
    peak = int(mono.max())
    if peak >= 1 << bit_depth:
        raise CameraFrameInvalid(
            f"pixel value {peak} exceeds the configured {bit_depth}-bit range; the device may "
            f"left-align its samples in {container_bits} bits (configure bit_depth {container_bits})"
        )
