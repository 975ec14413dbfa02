"""Replay recorded frames as a camera: a numbered image pattern or a video file.

An image pattern (``frame%03d.png``) is read with ``CAP_IMAGES``, which keeps 16-bit
PNG and TIFF values as they are. A video file is read with FFmpeg with RGB conversion
off, so a grey FFV1 recording comes back as grey 8 or 16-bit frames; record with a
lossless codec (FFV1), never MJPEG, if the frames are to be measured. Neither source has
exposure timestamps (a video's ``CAP_PROP_POS_MSEC`` is media time, not our clock), so
freshness is by frame count; with ``stale_frame_count`` 0 every recorded frame is
delivered in order. At the end of the recording the camera reports itself unavailable
and starts again from the first frame on the next grab.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import cv2

from appliance.config import ImageSequenceCameraConfig
from appliance.errors import CameraUnavailable
from appliance.hardware.capture_controls import CaptureLike, Control
from appliance.hardware.opencv_camera import OpenCvCamera
from appliance.hardware.pixel_formats import FrameLayout, container_format

VideoCaptureFactory = Callable[[str, int], CaptureLike]


def is_image_pattern(source: str) -> bool:
    """Whether ``source`` is a printf-style pattern of numbered images."""
    return "%" in os.path.basename(source)


def _source_controls(source: str) -> list[Control]:
    if is_image_pattern(source):
        return []  # CAP_IMAGES already reads images unchanged and refuses every property
    return [Control("convert_rgb", cv2.CAP_PROP_CONVERT_RGB, 0)]


def open_recording(config: ImageSequenceCameraConfig, video_capture: VideoCaptureFactory) -> CaptureLike:
    backend = cv2.CAP_IMAGES if is_image_pattern(config.source) else cv2.CAP_FFMPEG
    capture = video_capture(config.source, backend)
    if not capture.isOpened():
        capture.release()
        what = "no image matches the pattern" if is_image_pattern(config.source) else "not a readable video file"
        raise CameraUnavailable(f"recording {config.source} could not be opened: {what}")
    return capture


def build_image_sequence_camera(
    config: ImageSequenceCameraConfig, video_capture: VideoCaptureFactory = cv2.VideoCapture
) -> OpenCvCamera:
    """An ``OpenCvCamera`` replaying the configured recording (not yet opened)."""
    return OpenCvCamera(
        name=config.source,
        open_capture=lambda: open_recording(config, video_capture),
        controls=_source_controls(config.source),
        layout=FrameLayout(config.width, config.height, config.bit_depth, container_format(config.bit_depth)),
        stale_frame_count=config.stale_frame_count,
        buffer_timestamps=False,
    )
