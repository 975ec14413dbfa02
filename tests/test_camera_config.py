"""Camera configuration: the V4L2 and replay backends validate what a measurement needs."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from appliance.config import AppConfig, ImageSequenceCameraConfig, V4l2CameraConfig, load_config
from appliance.hardware.opencv_camera import OpenCvCamera
from appliance.hardware.registry import CAMERA_BACKENDS, RigContext

MINIMAL_V4L2 = dict(backend="v4l2", device="/dev/v4l/by-id/usb-Cam-video-index0", width=1280, height=800,
                    exposure_us=4000, gain=16)


def test_v4l2_camera_is_selected_by_its_backend_name():
    config = AppConfig(camera=MINIMAL_V4L2)
    assert isinstance(config.camera, V4l2CameraConfig)
    assert (config.camera.fourcc, config.camera.bit_depth, config.camera.buffer_count) == ("GREY", 8, 2)


def test_gain_must_be_decided_explicitly():
    values = {key: value for key, value in MINIMAL_V4L2.items() if key != "gain"}
    with pytest.raises(ValidationError, match="gain"):
        V4l2CameraConfig(**values)


@pytest.mark.parametrize("fourcc", ["MJPG", "mjpeg", "H264"])
def test_compressed_formats_are_refused_for_measurements(fourcc):
    with pytest.raises(ValidationError, match="lossy compression and cannot be used for measurements"):
        V4l2CameraConfig(**MINIMAL_V4L2, fourcc=fourcc)


def test_bit_depth_must_fit_the_pixel_format():
    assert V4l2CameraConfig(**MINIMAL_V4L2, fourcc="Y16", bit_depth=12).bit_depth == 12
    with pytest.raises(ValidationError, match="bit_depth 12 does not fit fourcc GREY"):
        V4l2CameraConfig(**MINIMAL_V4L2, fourcc="GREY", bit_depth=12)


def test_count_fallback_must_flush_every_queued_buffer():
    with pytest.raises(ValidationError, match="at least buffer_count . 1 = 5"):
        V4l2CameraConfig(**MINIMAL_V4L2, buffer_count=4, stale_frame_count=3)


def test_unknown_keys_are_typos():
    with pytest.raises(ValidationError, match="exposure_ms"):
        V4l2CameraConfig(**MINIMAL_V4L2, exposure_ms=4)


@pytest.mark.parametrize(
    "camera",
    [MINIMAL_V4L2, dict(backend="image_sequence", source="recording/frame%03d.png", width=640, height=480)],
    ids=["v4l2", "image_sequence"],
)
def test_registry_builds_an_unopened_opencv_camera(camera):
    config = AppConfig(camera=camera)
    built = CAMERA_BACKENDS[config.camera.backend](config, RigContext(config))
    assert isinstance(built, OpenCvCamera)
    assert built.shape == (config.camera.height, config.camera.width)
    assert built.info()["state"] == "closed"


def test_image_sequence_defaults_replay_every_frame():
    config = ImageSequenceCameraConfig(backend="image_sequence", source="capture.mkv", width=64, height=48)
    assert (config.stale_frame_count, config.bit_depth) == (0, 8)


def test_packaged_default_still_loads(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("APPLIANCE_CONFIG", raising=False)
    config, _ = load_config()
    assert config.camera.backend == "simulated"


def test_yuyv_needs_an_even_width():
    with pytest.raises(ValidationError, match="width 1281 must be even"):
        V4l2CameraConfig(**{**MINIMAL_V4L2, "width": 1281}, fourcc="YUYV")
