"""Raw V4L2 buffers decode to the sensor's own values, whatever the size and row padding."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from appliance.hardware.pixel_formats import (
    GREY,
    PIXEL_FORMATS,
    Y16,
    YUYV,
    FrameLayout,
    decode_mono,
    fourcc_code,
    fourcc_text,
)


def raw_buffer(mono: np.ndarray, fmt, padding_bytes: int) -> np.ndarray:
    """Pack ``mono`` as a driver would, each row padded, as OpenCV's (1, bytes) buffer."""
    height, width = mono.shape
    if fmt is Y16:
        rows = mono.astype("<u2").view(np.uint8).reshape(height, width * 2)
    elif fmt is YUYV:
        rows = np.stack([mono, np.full_like(mono, 128)], axis=-1).reshape(height, width * 2)
    else:
        rows = mono
    padded = np.zeros((height, rows.shape[1] + padding_bytes), np.uint8)
    padded[:, : rows.shape[1]] = rows
    return padded.reshape(1, -1)


@settings(max_examples=60, deadline=None)
@given(
    fourcc=st.sampled_from(sorted(PIXEL_FORMATS)),
    height=st.integers(2, 12),
    half_width=st.integers(1, 10),
    padding_bytes=st.integers(0, 16),
    seed=st.integers(0, 2**16),
)
def test_raw_buffers_decode_to_the_values_packed(fourcc, height, half_width, padding_bytes, seed):
    fmt = PIXEL_FORMATS[fourcc]
    width = 2 * half_width
    bit_depth = 12 if fmt is Y16 else 8
    rng = np.random.default_rng(seed)
    dtype = np.uint16 if fmt is Y16 else np.uint8
    mono = rng.integers(0, 2**bit_depth, (height, width)).astype(dtype)
    decoded = decode_mono(raw_buffer(mono, fmt, padding_bytes), FrameLayout(width, height, bit_depth, fmt))
    assert decoded.dtype == dtype and decoded.flags.c_contiguous
    np.testing.assert_array_equal(decoded, mono)


def test_fourcc_codes_round_trip():
    assert fourcc_text(fourcc_code("Y16")) == "Y16"
    assert fourcc_text(GREY.code) == "GREY"
    assert fourcc_text(-1) == "none (-1)"
