"""The OpenCV camera: controls, freshness, deadlines, validation, loss and recovery.

Property logic runs against a scripted fake ``VideoCapture``; the decoding and the
count-based path also run against real ``cv2.VideoCapture`` on image sequences and
video files written to ``tmp_path``. One test needs a real camera and is skipped
without one.
"""

from __future__ import annotations

import glob
import os
import threading
import time

import cv2
import numpy as np
import pytest

from appliance.config import ImageSequenceCameraConfig, V4l2CameraConfig
from appliance.errors import CameraFrameInvalid, CameraTimeout, CameraUnavailable, ExposureUnsupported
from appliance.hardware.image_sequence_camera import build_image_sequence_camera
from appliance.hardware.interfaces import monotonic_s
from appliance.hardware.opencv_camera import OpenCvCamera, exposure_start_from_stamp
from appliance.hardware.pixel_formats import GREY, FrameLayout, decode_mono, fourcc_code
from appliance.hardware.v4l2_camera import RANGE_NORMALIZED_ENV, SELECT_TIMEOUT_ENV, build_v4l2_camera
from tests.fake_video_capture import Block, FakeDevice, FakeVideoCapture, Raise, Shot, Unplug, stamped_at

WIDTH, HEIGHT = 32, 24
EXPOSURE_US = 5000.0


# -- helpers --------------------------------------------------------------------------


def raw_grey(value: int) -> np.ndarray:
    """A GREY frame as OpenCV's V4L2 backend returns it without RGB conversion."""
    return np.full((1, WIDTH * HEIGHT), value, np.uint8)


def fresh(value: int, after_s: float = 0.001) -> Shot:
    """A frame stamped ``after_s`` plus one exposure time after the moment it is read."""
    return Shot(raw_grey(value), lambda now: stamped_at(now + EXPOSURE_US * 1e-6 + after_s))


def v4l2_config(**overrides) -> V4l2CameraConfig:
    values = dict(
        backend="v4l2", device="0", width=WIDTH, height=HEIGHT, fourcc="GREY", exposure_us=EXPOSURE_US,
        gain=8, frame_rate_hz=30, buffer_count=2, stale_frame_count=3,
    )
    values.update(overrides)
    return V4l2CameraConfig(**values)


@pytest.fixture(autouse=True)
def _restore_opencv_environment(monkeypatch):
    # The V4L2 factory sets process-wide OpenCV variables; give them back after each test.
    monkeypatch.delenv(SELECT_TIMEOUT_ENV, raising=False)
    monkeypatch.delenv(RANGE_NORMALIZED_ENV, raising=False)


@pytest.fixture
def device_node(tmp_path):
    """A file standing in for /dev/video0, so that the existence check passes."""
    node = tmp_path / "video0"
    node.touch()
    return node


def v4l2_camera(device_node, device: FakeDevice, **overrides) -> OpenCvCamera:
    return build_v4l2_camera(v4l2_config(device=str(device_node), **overrides), video_capture=device)


# -- controls -------------------------------------------------------------------------


def test_open_sets_every_control_in_driver_order_and_environment(device_node):
    capture = FakeVideoCapture()
    camera = v4l2_camera(device_node, FakeDevice(capture), white_balance_k=5000)
    camera.open()
    assert capture.set_calls == [
        (cv2.CAP_PROP_FOURCC, fourcc_code("GREY")),
        (cv2.CAP_PROP_FRAME_WIDTH, WIDTH),
        (cv2.CAP_PROP_FRAME_HEIGHT, HEIGHT),
        (cv2.CAP_PROP_FPS, 30),
        (cv2.CAP_PROP_BUFFERSIZE, 2),
        (cv2.CAP_PROP_CONVERT_RGB, 0),
        (cv2.CAP_PROP_AUTO_EXPOSURE, 1),
        (cv2.CAP_PROP_EXPOSURE, 50),  # 5000 µs in 100 µs units
        (cv2.CAP_PROP_GAIN, 8),
        (cv2.CAP_PROP_AUTO_WB, 0),
        (cv2.CAP_PROP_WB_TEMPERATURE, 5000),
    ]
    assert camera.info()["controls"]["exposure_us"] == EXPOSURE_US
    assert os.environ[SELECT_TIMEOUT_ENV] == "1"
    assert os.environ[RANGE_NORMALIZED_ENV] == "0"
    camera.close()


def test_mono_sensor_without_gain_gets_no_white_balance_or_gain_controls(device_node):
    capture = FakeVideoCapture()
    camera = v4l2_camera(device_node, FakeDevice(capture), gain=None)
    camera.open()
    touched = {prop for prop, _ in capture.set_calls}
    assert not touched & {cv2.CAP_PROP_GAIN, cv2.CAP_PROP_AUTO_WB, cv2.CAP_PROP_WB_TEMPERATURE}
    camera.close()


def test_every_refused_control_is_listed_in_one_error(device_node):
    capture = FakeVideoCapture(
        refuse=[cv2.CAP_PROP_EXPOSURE],
        reports={cv2.CAP_PROP_GAIN: 3, cv2.CAP_PROP_FOURCC: fourcc_code("YUYV"), cv2.CAP_PROP_EXPOSURE: 312},
    )
    camera = v4l2_camera(device_node, FakeDevice(capture))
    with pytest.raises(CameraUnavailable) as caught:
        camera.open()
    detail = caught.value.detail
    assert "refused 3 of 9 controls" in detail
    assert "exposure_us=5000: set() refused (device reports 31200)" in detail
    assert "gain=8: device reports 3" in detail
    assert "fourcc=GREY: device reports YUYV" in detail
    assert capture.released


def test_read_back_within_tolerance_is_accepted(device_node):
    capture = FakeVideoCapture(reports={cv2.CAP_PROP_EXPOSURE: 51, cv2.CAP_PROP_FPS: 29.97, cv2.CAP_PROP_BUFFERSIZE: 3})
    camera = v4l2_camera(device_node, FakeDevice(capture))
    camera.open()
    assert camera.info()["controls"]["exposure_us"] == 5100
    camera.close()


def test_set_exposure_reports_what_the_device_uses_and_is_kept_for_a_reopen(device_node):
    first, second = FakeVideoCapture(reports={}), FakeVideoCapture()
    camera = v4l2_camera(device_node, FakeDevice(first, second))
    assert camera.supports_exposure
    camera.open()
    first.reports[cv2.CAP_PROP_EXPOSURE] = 120
    assert camera.set_exposure_us(12_040) == 12_000
    camera.open()
    assert (cv2.CAP_PROP_EXPOSURE, 120) in second.set_calls
    camera.close()


def test_image_sequence_has_no_exposure_control(tmp_path):
    camera = build_image_sequence_camera(ImageSequenceCameraConfig(
        backend="image_sequence", source=str(tmp_path / "f%03d.png"), width=WIDTH, height=HEIGHT))
    assert not camera.supports_exposure
    with pytest.raises(ExposureUnsupported):
        camera.set_exposure_us(1000)


# -- opening, loss and recovery -------------------------------------------------------


def test_missing_device_is_unavailable_and_names_the_command_that_lists_devices(tmp_path):
    camera = build_v4l2_camera(v4l2_config(device=str(tmp_path / "video7")), video_capture=FakeDevice())
    with pytest.raises(CameraUnavailable, match="does not exist.*appliance cameras"):
        camera.open()


def test_busy_device_is_unavailable(device_node):
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture(opened=False)))
    with pytest.raises(CameraUnavailable, match="busy"):
        camera.open()


def test_by_id_link_is_opened_through_its_target_with_the_v4l2_backend(tmp_path, device_node):
    link = tmp_path / "usb-Vendor_Cam_123-video-index0"
    link.symlink_to(device_node)
    device = FakeDevice(FakeVideoCapture())
    camera = build_v4l2_camera(v4l2_config(device=str(link)), video_capture=device)
    camera.open()
    assert device.opened_with == [(str(device_node), cv2.CAP_V4L2)]
    assert camera.name == str(link)
    camera.close()


def test_grab_before_open_is_unavailable(device_node):
    camera = v4l2_camera(device_node, FakeDevice())
    with pytest.raises(CameraUnavailable, match="not open"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=0.1)


def test_unplug_then_recovery_after_reopen(device_node):
    before = FakeVideoCapture([fresh(1), Unplug()])
    after = FakeVideoCapture([fresh(2)])
    device = FakeDevice(before, after)
    camera = v4l2_camera(device_node, device)
    camera.open()
    assert camera.grab(not_before_s=monotonic_s(), timeout_s=1).pixels[0, 0] == 1
    with pytest.raises(CameraUnavailable, match="unplugged"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    assert before.released
    device_node.unlink()  # still unplugged: the re-open explains why
    with pytest.raises(CameraUnavailable, match="does not exist"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    device_node.touch()  # plugged back in
    frame = camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    assert frame.pixels[0, 0] == 2
    assert (cv2.CAP_PROP_EXPOSURE, 50) in after.set_calls  # controls applied again
    camera.close()


def test_read_that_raises_is_a_lost_camera(device_node):
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture([Raise(cv2.error("VIDIOC_DQBUF: No such device"))])))
    camera.open()
    with pytest.raises(CameraUnavailable, match="No such device"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)


# -- freshness ------------------------------------------------------------------------


def test_stale_frames_are_rejected_by_their_buffer_timestamp(device_node):
    not_before_s = monotonic_s()
    script = [
        Shot(raw_grey(1), stamped_at(not_before_s - 0.200)),
        Shot(raw_grey(2), stamped_at(not_before_s - 0.050)),
        Shot(raw_grey(3), stamped_at(not_before_s + EXPOSURE_US * 1e-6 + 0.001)),
    ]
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture(script)))
    camera.open()
    frame = camera.grab(not_before_s=not_before_s, timeout_s=1)
    assert frame.pixels[0, 0] == 3
    assert frame.exposure_start_s == pytest.approx(not_before_s + 0.001)
    assert frame.sequence == 3
    camera.close()


def test_a_frame_stamped_after_the_instant_but_exposed_before_it_is_stale(device_node):
    not_before_s = monotonic_s()
    script = [
        # Stamped after not_before_s, but its exposure began half an exposure earlier.
        Shot(raw_grey(1), stamped_at(not_before_s + 0.5 * EXPOSURE_US * 1e-6)),
        Shot(raw_grey(2), stamped_at(not_before_s + 1.1 * EXPOSURE_US * 1e-6)),
    ]
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture(script)))
    camera.open()
    assert camera.grab(not_before_s=not_before_s, timeout_s=1).pixels[0, 0] == 2
    camera.close()


@pytest.mark.parametrize(
    "stamp",
    [0.0, -1.0, 123_456.0, lambda now: (time.time() + 1) * 1000],
    ids=["zero", "minus-one", "not-advancing", "wall-clock"],
)
def test_without_usable_timestamps_a_fixed_count_of_frames_is_dropped(device_node, stamp):
    script = [Shot(raw_grey(value), stamp) for value in range(1, 7)]
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture(script)), stale_frame_count=3)
    camera.open()
    first = camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    # A constant stamp is usable once (the first frame has nothing to compare with).
    assert first.pixels[0, 0] == (5 if stamp == 123_456.0 else 4)
    assert first.exposure_start_s is None
    camera.close()


def test_exposure_start_from_stamp_rules():
    now_s = 1000.0
    assert exposure_start_from_stamp(999_990.0, None, now_s=now_s, stamp_after_start_s=0.005) == pytest.approx(999.985)
    assert exposure_start_from_stamp(0.0, None, now_s=now_s, stamp_after_start_s=0) is None
    assert exposure_start_from_stamp(999_990.0, 999_990.0, now_s=now_s, stamp_after_start_s=0) is None
    assert exposure_start_from_stamp(1_000_600.0, None, now_s=now_s, stamp_after_start_s=0) is None


def test_grab_waits_for_not_before_instant_before_reading(device_node):
    capture = FakeVideoCapture([Shot(raw_grey(1), 0.0)] * 4)
    camera = v4l2_camera(device_node, FakeDevice(capture))
    camera.open()
    not_before_s = monotonic_s() + 0.05
    camera.grab(not_before_s=not_before_s, timeout_s=1)
    assert monotonic_s() >= not_before_s
    camera.close()


# -- deadlines ------------------------------------------------------------------------


def test_blocking_read_times_out_long_before_opencvs_ten_seconds(device_node):
    release = threading.Event()
    capture = FakeVideoCapture([Block(release, then=fresh(7))])
    camera = v4l2_camera(device_node, FakeDevice(capture))
    camera.open()
    try:
        started_s = monotonic_s()
        with pytest.raises(CameraTimeout):
            camera.grab(not_before_s=started_s, timeout_s=0.2)
        assert monotonic_s() - started_s < 1.0
    finally:
        release.set()
    # The read that outlived the deadline delivers its (fresh) frame to the next grab.
    assert camera.grab(not_before_s=started_s, timeout_s=1).pixels[0, 0] == 7
    camera.close()


def test_a_read_left_over_from_a_timed_out_grab_is_not_counted_as_fresh(device_node):
    release = threading.Event()
    script = [Block(release, then=Shot(raw_grey(9), 0.0))] + [Shot(raw_grey(v), 0.0) for v in range(1, 6)]
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture(script)), stale_frame_count=3)
    camera.open()
    with pytest.raises(CameraTimeout):
        camera.grab(not_before_s=monotonic_s(), timeout_s=0.05)
    release.set()
    assert camera.grab(not_before_s=monotonic_s(), timeout_s=1).pixels[0, 0] == 4
    camera.close()


def test_close_does_not_hang_on_a_blocked_read():
    release = threading.Event()
    capture = FakeVideoCapture([Block(release, then=Unplug())])
    camera = OpenCvCamera(
        name="stalled", open_capture=lambda: capture, controls=[], stale_frame_count=0, buffer_timestamps=False,
        layout=FrameLayout(WIDTH, HEIGHT, 8, GREY), release_timeout_s=0.1,
    )
    camera.open()
    try:
        with pytest.raises(CameraTimeout):
            camera.grab(not_before_s=monotonic_s(), timeout_s=0.05)
        started_s = monotonic_s()
        camera.close()
        assert monotonic_s() - started_s < 0.5
        assert not capture.released  # the worker releases it once the read gives up
    finally:
        release.set()
    deadline_s = monotonic_s() + 2
    while not capture.released and monotonic_s() < deadline_s:
        time.sleep(0.01)
    assert capture.released


# -- frame validation -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("image", "complaint"),
    [
        (None, "empty frame"),
        (np.zeros((0, 0), np.uint8), "empty frame"),
        (np.zeros((1, WIDTH * HEIGHT - 7), np.uint8), "raw buffer of 761 bytes"),
        (np.zeros((HEIGHT * 2, WIDTH * 2), np.uint8), "frame is 64x48 (W x H), expected 32x24"),
        (np.zeros((HEIGHT, WIDTH), np.float32), "dtype is float32, expected uint8"),
        (np.zeros((HEIGHT, WIDTH, 3), np.uint8), "3-channel (colour) frame"),
        (np.zeros((2, HEIGHT, WIDTH, 1), np.uint8), "4 dimensions"),
    ],
    ids=["none", "empty", "short-buffer", "wrong-size", "wrong-dtype", "colour", "4d"],
)
def test_invalid_frames_are_refused_naming_what_is_wrong(device_node, image, complaint):
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture([Shot(image, 0.0)])), stale_frame_count=3)
    camera.open()
    with pytest.raises(CameraFrameInvalid) as caught:
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    assert complaint in caught.value.detail
    camera.close()


def test_y16_raw_buffer_keeps_its_12_bit_values(device_node):
    values = (np.arange(WIDTH * HEIGHT, dtype=np.uint16) * 5) % 4096
    raw = values.astype("<u2").view(np.uint8).reshape(1, -1)
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture([Shot(raw, lambda n: stamped_at(n))])),
                         fourcc="Y16", bit_depth=12)
    camera.open()
    frame = camera.grab(not_before_s=monotonic_s() - 1, timeout_s=1)
    assert frame.pixels.dtype == np.uint16 and frame.bit_depth == 12
    np.testing.assert_array_equal(frame.pixels, values.reshape(HEIGHT, WIDTH))
    camera.close()


def test_left_aligned_samples_beyond_the_configured_bit_depth_are_refused(device_node):
    raw = np.full(WIDTH * HEIGHT, 0xFFF0, "<u2").view(np.uint8).reshape(1, -1)
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture([Shot(raw, 0.0)])), fourcc="Y16", bit_depth=12)
    camera.open()
    with pytest.raises(CameraFrameInvalid, match="65520 exceeds the configured 12-bit range"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    camera.close()


def test_yuyv_keeps_only_the_luma_channel(device_node):
    luma = np.arange(WIDTH * HEIGHT, dtype=np.uint8).reshape(HEIGHT, WIDTH)
    packed = np.stack([luma, np.full_like(luma, 128)], axis=-1)  # Y0 U Y1 V ...
    camera = v4l2_camera(device_node, FakeDevice(FakeVideoCapture([
        Shot(packed.reshape(1, -1), lambda n: stamped_at(n)), Shot(packed, lambda n: stamped_at(n + 0.001)),
    ])), fourcc="YUYV")
    camera.open()
    for _ in range(2):  # the raw buffer, then OpenCV's (H, W, 2) form
        np.testing.assert_array_equal(camera.grab(not_before_s=monotonic_s() - 1, timeout_s=1).pixels, luma)
    camera.close()


def test_padded_rows_are_cropped():
    padded = np.zeros((HEIGHT, WIDTH + 8), np.uint8)
    padded[:, :WIDTH] = 5
    mono = decode_mono(padded.reshape(1, -1), FrameLayout(WIDTH, HEIGHT, 8, GREY))
    assert mono.shape == (HEIGHT, WIDTH) and (mono == 5).all()


# -- real cv2.VideoCapture on recordings ----------------------------------------------


def write_png_sequence(folder, frames) -> str:
    for index, frame in enumerate(frames):
        assert cv2.imwrite(str(folder / f"frame{index:03d}.png"), frame)
    return str(folder / "frame%03d.png")


def recording_camera(source: str, **overrides) -> OpenCvCamera:
    values = dict(backend="image_sequence", source=source, width=WIDTH, height=HEIGHT, bit_depth=8)
    values.update(overrides)
    return build_image_sequence_camera(ImageSequenceCameraConfig(**values))


def twelve_bit_frames(count: int) -> list[np.ndarray]:
    ramp = np.arange(WIDTH * HEIGHT, dtype=np.uint16).reshape(HEIGHT, WIDTH)
    return [((ramp * 7 + 300 * index) % 4096).astype(np.uint16) for index in range(count)]


def test_16_bit_png_sequence_is_replayed_in_order_without_rescaling(tmp_path):
    frames = twelve_bit_frames(4)
    camera = recording_camera(write_png_sequence(tmp_path, frames), bit_depth=12)
    camera.open()
    for expected in frames:
        frame = camera.grab(not_before_s=monotonic_s(), timeout_s=1)
        assert frame.pixels.dtype == np.uint16 and frame.exposure_start_s is None
        np.testing.assert_array_equal(frame.pixels, expected)
    with pytest.raises(CameraUnavailable, match="end of a recording"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    # Re-opened on the next grab: the recording starts again.
    np.testing.assert_array_equal(camera.grab(not_before_s=monotonic_s(), timeout_s=1).pixels, frames[0])
    camera.close()


def test_png_sequence_count_based_path_drops_the_configured_frames(tmp_path):
    frames = twelve_bit_frames(5)
    camera = recording_camera(write_png_sequence(tmp_path, frames), bit_depth=12, stale_frame_count=2)
    camera.open()
    np.testing.assert_array_equal(camera.grab(not_before_s=monotonic_s(), timeout_s=1).pixels, frames[2])
    camera.close()


def test_colour_recording_is_refused(tmp_path):
    camera = recording_camera(write_png_sequence(tmp_path, [np.zeros((HEIGHT, WIDTH, 3), np.uint8)]))
    camera.open()
    with pytest.raises(CameraFrameInvalid, match="3-channel .colour. frame"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    camera.close()


def test_recording_of_another_size_is_refused(tmp_path):
    camera = recording_camera(write_png_sequence(tmp_path, [np.zeros((HEIGHT, WIDTH), np.uint8)]), width=WIDTH + 1)
    camera.open()
    with pytest.raises(CameraFrameInvalid, match="frame is 32x24 .W x H., expected 33x24"):
        camera.grab(not_before_s=monotonic_s(), timeout_s=1)
    camera.close()


def test_missing_recording_is_unavailable(tmp_path):
    with pytest.raises(CameraUnavailable, match="no image matches"):
        recording_camera(str(tmp_path / "none%03d.png")).open()
    with pytest.raises(CameraUnavailable, match="not a readable video file"):
        recording_camera(str(tmp_path / "none.mkv")).open()


def write_ffv1(path, frames, *, bits: int) -> str:
    params = [cv2.VIDEOWRITER_PROP_IS_COLOR, 0, cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U if bits > 8 else cv2.CV_8U]
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (WIDTH, HEIGHT), params)
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()
    return str(path)


@pytest.mark.parametrize("bits", [8, 16])
def test_lossless_ffv1_video_is_replayed_exactly(tmp_path, bits):
    rng = np.random.default_rng(bits)
    dtype = np.uint8 if bits == 8 else np.uint16
    frames = [rng.integers(0, 1 << bits, (HEIGHT, WIDTH)).astype(dtype) for _ in range(3)]
    camera = recording_camera(write_ffv1(tmp_path / "capture.mkv", frames, bits=bits), bit_depth=bits)
    camera.open()
    for expected in frames:
        frame = camera.grab(not_before_s=monotonic_s(), timeout_s=2)
        assert frame.exposure_start_s is None  # media time is not our clock
        np.testing.assert_array_equal(frame.pixels, expected)
    camera.close()


def test_mjpeg_video_is_readable_but_lossy(tmp_path):
    path = tmp_path / "preview.avi"
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (WIDTH, HEIGHT), False)
    writer.write(np.full((HEIGHT, WIDTH), 100, np.uint8))
    writer.release()
    camera = recording_camera(str(path))
    camera.open()
    pixels = camera.grab(not_before_s=monotonic_s(), timeout_s=2).pixels
    assert pixels.shape == (HEIGHT, WIDTH) and abs(int(pixels.mean()) - 100) <= 3
    camera.close()


# -- a real camera ----------------------------------------------------------------------

VIDEO_DEVICES = sorted(glob.glob("/dev/video*"))


@pytest.mark.hardware
@pytest.mark.skipif(not VIDEO_DEVICES, reason="no /dev/video* device on this machine")
def test_real_camera_delivers_fresh_frames():
    by_id = sorted(glob.glob("/dev/v4l/by-id/*"))
    config = V4l2CameraConfig(
        backend="v4l2", device=(by_id or VIDEO_DEVICES)[0], width=640, height=480, fourcc="YUYV",
        exposure_us=10_000, gain=None, frame_rate_hz=30,
    )
    with build_v4l2_camera(config) as camera:
        for _ in range(3):
            not_before_s = monotonic_s()
            frame = camera.grab(not_before_s=not_before_s, timeout_s=2)
            assert frame.pixels.shape == (480, 640) and frame.pixels.dtype == np.uint8
            if frame.exposure_start_s is not None:
                assert frame.exposure_start_s >= not_before_s

