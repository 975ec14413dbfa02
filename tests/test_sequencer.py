"""The capture sequence leaves every LED off, whatever fails."""

import threading

import numpy as np
import pytest

from appliance.capture.sequencer import run_capture
from appliance.config import CaptureConfig
from appliance.errors import Cancelled, CameraTimeout, FrameNotLit
from appliance.hardware.registry import build_rig


def ring(config):
    return config.rig.leds.positions_mm()


class FailingCamera:
    """Wraps a camera and fails its n-th grab."""

    def __init__(self, inner, fail_at: int, error: Exception) -> None:
        self.inner, self.fail_at, self.error, self.grabs = inner, fail_at, error, 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def grab(self, **kwargs):
        self.grabs += 1
        if self.grabs == self.fail_at:
            raise self.error
        return self.inner.grab(**kwargs)


class DarkLeds:
    """Acknowledges LED commands but never lights anything (a dead LED string)."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def set_led(self, led, level):
        return self.inner.all_off()


def test_frames_timings_and_leds_off(small_config):
    leds, camera = build_rig(small_config)
    with leds, camera:
        captured = run_capture(
            leds, camera, led_numbers=[1, 2, 3, 4, 5, 6, 7], led_positions_mm=ring(small_config),
            settings=small_config.capture,
        )
    assert captured.frames.shape == (7, 240, 320) and captured.frames.dtype == np.uint16
    assert captured.ambient.shape == (240, 320)
    assert [r.led for r in captured.records] == [None, 1, 2, 3, 4, 5, 6, 7, None]  # ambient first and last
    # Each frame's exposure began after its LED was acknowledged plus the settle time.
    for record in captured.records:
        assert record.exposure_start_s >= record.ack_s + small_config.capture.settle_ms / 1000
    assert not leds.world.levels.any()
    assert captured.ground_truth is not None


@pytest.mark.parametrize("fail_at", [1, 4])
def test_camera_fault_leaves_leds_off(small_config, fail_at):
    leds, camera = build_rig(small_config)
    failing = FailingCamera(camera, fail_at, CameraTimeout("no frame"))
    with leds:
        with pytest.raises(CameraTimeout):
            run_capture(
                leds, failing, led_numbers=[1, 2, 3, 4], led_positions_mm=ring(small_config),
                settings=small_config.capture,
            )
    assert not leds.world.levels.any()


def test_unlit_frame_is_rejected_and_leds_off(small_config):
    leds, camera = build_rig(small_config)
    with pytest.raises(FrameNotLit, match="LED 1"):
        run_capture(
            DarkLeds(leds), camera, led_numbers=[1, 2, 3], led_positions_mm=ring(small_config),
            settings=small_config.capture,
        )
    assert not leds.world.levels.any()


def test_cancel_between_frames(small_config):
    leds, camera = build_rig(small_config)
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(Cancelled):
        run_capture(
            leds, camera, led_numbers=[1, 2, 3], led_positions_mm=ring(small_config),
            settings=small_config.capture, cancel=cancel,
        )
    assert not leds.world.levels.any()


def test_settle_time_with_frame_clock(small_config):
    config = small_config.model_copy(update={"camera": small_config.camera.model_copy(update={"frame_rate_hz": 200.0})})
    leds, camera = build_rig(config)
    settings = CaptureConfig(settle_ms=3.0)
    captured = run_capture(leds, camera, led_numbers=[1, 2, 3], led_positions_mm=ring(config), settings=settings)
    for record in captured.records:
        assert record.exposure_start_s >= record.ack_s + 0.003


def test_frames_saturated_even_unlit_are_said_to_be_overexposed():
    # A 1 s exposure: every frame at full scale, the LEDs' too; "brightest tenth at 1023,
    # ambient at 1023" read as if the LED had not lit.
    from appliance.capture.sequencer import check_lit

    full = np.full((8, 8), 1023.0)
    with pytest.raises(FrameNotLit, match="at full scale .1023 of 1023.*exposure is too long or the room too bright"):
        check_lit(full, full, led=3, bit_depth=10, min_gain=1.5)
    with pytest.raises(FrameNotLit, match="brightest tenth at 100, ambient at 100$"):
        check_lit(full / 10.23, full / 10.23, led=3, bit_depth=10, min_gain=1.5)
