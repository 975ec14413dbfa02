"""The V4L2 camera: OpenCV's V4L2 backend with every control fixed and verified.

Measurements need the camera to behave the same for every frame: manual exposure, fixed
gain, fixed white balance where the sensor has one, an uncompressed pixel format, the
sensor's own bit depth (``CAP_PROP_CONVERT_RGB`` = 0, so OpenCV hands over the raw
buffer instead of an 8-bit BGR copy) and few buffers, so that few stale frames queue up.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import cv2

from appliance.config import V4l2CameraConfig
from appliance.errors import CameraUnavailable
from appliance.hardware.capture_controls import CaptureLike, Control
from appliance.hardware.opencv_camera import OpenCvCamera
from appliance.hardware.pixel_formats import PIXEL_FORMATS, FrameLayout, fourcc_text

# V4L2_CID_EXPOSURE_ABSOLUTE counts in units of 100 µs.
EXPOSURE_UNIT_US = 100.0
# V4L2_EXPOSURE_MANUAL in the V4L2_CID_EXPOSURE_AUTO menu.
V4L2_EXPOSURE_MANUAL = 1
# OpenCV reads this once per process, at the first V4L2 frame wait (whole seconds).
SELECT_TIMEOUT_ENV = "OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT"
# Raw driver units for gain and exposure, not OpenCV 3's [0, 1) normalisation.
RANGE_NORMALIZED_ENV = "OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED"

VideoCaptureFactory = Callable[[str, int], CaptureLike]


def device_path(device: str) -> str:
    """The configured device as a path: a bare number N means ``/dev/videoN``."""
    return f"/dev/video{device}" if device.isdigit() else device


def exposure_control(exposure_us: float) -> Control:
    """The exposure control for ``exposure_us``, read back to within one driver step."""
    units = round(exposure_us / EXPOSURE_UNIT_US)
    return Control(
        "exposure_us", cv2.CAP_PROP_EXPOSURE, units, tolerance=max(1.0, 0.02 * units), scale=EXPOSURE_UNIT_US
    )


def v4l2_controls(config: V4l2CameraConfig) -> list[Control]:
    """Every control the configuration fixes, in the order the driver needs them.

    The format and size come first because changing them restarts the stream; exposure
    mode before exposure time, because a driver in auto mode refuses a manual time.
    """
    fmt = PIXEL_FORMATS[config.fourcc]
    controls = [
        Control("fourcc", cv2.CAP_PROP_FOURCC, fmt.code, show=fourcc_text),
        Control("width", cv2.CAP_PROP_FRAME_WIDTH, config.width),
        Control("height", cv2.CAP_PROP_FRAME_HEIGHT, config.height),
        Control(
            "frame_rate_hz", cv2.CAP_PROP_FPS, config.frame_rate_hz,
            tolerance=max(0.5, 0.01 * config.frame_rate_hz),
        ),
        # Drivers may insist on a minimum of two or three buffers; more than that is refused.
        Control("buffer_count", cv2.CAP_PROP_BUFFERSIZE, config.buffer_count, tolerance=1),
        Control("convert_rgb", cv2.CAP_PROP_CONVERT_RGB, 0),
        Control("auto_exposure", cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_EXPOSURE_MANUAL),
        exposure_control(config.exposure_us),
    ]
    if config.gain is not None:
        controls.append(Control("gain", cv2.CAP_PROP_GAIN, config.gain, tolerance=max(0.5, 0.01 * abs(config.gain))))
    if config.white_balance_k is not None:
        controls += [
            Control("auto_white_balance", cv2.CAP_PROP_AUTO_WB, 0),
            Control("white_balance_k", cv2.CAP_PROP_WB_TEMPERATURE, config.white_balance_k,
                    tolerance=max(10.0, 0.01 * config.white_balance_k)),
        ]
    return controls


def open_v4l2_capture(config: V4l2CameraConfig, video_capture: VideoCaptureFactory) -> CaptureLike:
    """Open the device with the V4L2 backend, explaining a missing or busy device."""
    configured = device_path(config.device)
    if not os.path.exists(configured):
        raise CameraUnavailable(
            f"camera {configured} does not exist (unplugged, or another name?); "
            "`appliance cameras` lists the devices present"
        )
    resolved = os.path.realpath(configured)
    # Both are read by OpenCV at open or first read: set them before opening.
    os.environ[SELECT_TIMEOUT_ENV] = str(config.select_timeout_s)
    os.environ[RANGE_NORMALIZED_ENV] = "0"
    capture = video_capture(resolved, cv2.CAP_V4L2)
    if not capture.isOpened():
        capture.release()
        if not os.access(resolved, os.R_OK | os.W_OK):
            reason = "permission denied (is the service user in the video group?)"
        else:
            reason = "busy (another process streams from it) or not a capture device"
        raise CameraUnavailable(f"camera {configured} ({resolved}) could not be opened: {reason}")
    return capture


def build_v4l2_camera(config: V4l2CameraConfig, video_capture: VideoCaptureFactory = cv2.VideoCapture) -> OpenCvCamera:
    """An ``OpenCvCamera`` for the configured V4L2 device (not yet opened)."""
    layout = FrameLayout(config.width, config.height, config.bit_depth, PIXEL_FORMATS[config.fourcc])
    return OpenCvCamera(
        name=device_path(config.device),
        open_capture=lambda: open_v4l2_capture(config, video_capture),
        controls=v4l2_controls(config),
        layout=layout,
        stale_frame_count=config.stale_frame_count,
        buffer_timestamps=True,
        exposure_us=round(config.exposure_us / EXPOSURE_UNIT_US) * EXPOSURE_UNIT_US,
        timestamp_latency_us=config.timestamp_latency_us,
        # A blocked read gives up after OpenCV's select timeout; wait that long to release.
        release_timeout_s=config.select_timeout_s + 1.0,
        exposure_control=exposure_control,
    )
