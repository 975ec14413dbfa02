"""The capture sequence: ambient frame, then one frame per LED, LEDs off whatever happens.

Works with any ``LedController`` and ``Camera``; knows nothing of which backends they are.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Sequence

import numpy as np

from appliance.config import CaptureConfig
from appliance.errors import Cancelled, FrameNotLit
from appliance.hardware.interfaces import Camera, Frame, LedController, monotonic_s

log = logging.getLogger(__name__)


@dataclasses.dataclass
class FrameRecord:
    """When one LED frame was taken (``time.monotonic()`` seconds)."""

    led: int
    ack_s: float
    exposure_start_s: float | None


@dataclasses.dataclass
class CapturedFrames:
    """What one capture produced.

    ``frames`` is ``(K, H, W)`` raw values at ``bit_depth``, one per LED of ``leds``
    (1-based); ``ambient`` is ``(H, W)`` with every LED off.
    """

    ambient: np.ndarray
    frames: np.ndarray
    leds: list[int]
    bit_depth: int
    records: list[FrameRecord]
    timings_s: dict[str, float]
    ground_truth: dict[str, np.ndarray] | None = None


def check_lit(frame: np.ndarray, ambient: np.ndarray, *, led: int, bit_depth: int, min_gain: float) -> None:
    """Raise ``FrameNotLit`` unless the frame's bright region is clearly above ambient.

    The bright region is the top tenth of the frame (where the finger is under any LED);
    the floor of 2 % of full scale keeps a dark room from making noise look like light.
    """
    lit_level = float(np.percentile(frame, 90))
    ambient_level = float(np.percentile(ambient, 90))
    floor = 0.02 * (2**bit_depth - 1)
    if lit_level < max(min_gain * ambient_level, ambient_level + floor):
        raise FrameNotLit(
            f"frame for LED {led} is not lit: brightest tenth at {lit_level:.0f}, ambient at {ambient_level:.0f}",
            led=led,
        )


def _grab(camera: Camera, not_before_s: float, settings: CaptureConfig) -> Frame:
    return camera.grab(not_before_s=not_before_s, timeout_s=settings.grab_timeout_s)


def run_capture(
    leds: LedController,
    camera: Camera,
    *,
    led_numbers: Sequence[int],
    settings: CaptureConfig,
    cancel: threading.Event | None = None,
) -> CapturedFrames:
    """Take an ambient frame and one frame per LED in ``led_numbers`` (1-based).

    Every LED is off when this returns or raises. Raises ``Cancelled`` when ``cancel`` is
    set between frames, ``FrameNotLit`` for a frame its LED did not light, and whatever
    the hardware raises.
    """
    settle_s = settings.settle_ms / 1000.0
    started = monotonic_s()
    records: list[FrameRecord] = []
    frames: list[np.ndarray] = []
    try:
        off_s = leds.all_off()
        ambient = _grab(camera, off_s + settle_s, settings)
        for led in led_numbers:
            if cancel is not None and cancel.is_set():
                raise Cancelled("capture cancelled")
            ack_s = leds.set_led(led, settings.led_level)
            frame = _grab(camera, ack_s + settle_s, settings)
            leds.set_led(led, 0.0)
            check_lit(frame.pixels, ambient.pixels, led=led, bit_depth=frame.bit_depth, min_gain=settings.lit_min_gain)
            frames.append(frame.pixels)
            records.append(FrameRecord(led=led, ack_s=ack_s, exposure_start_s=frame.exposure_start_s))
    finally:
        try:
            leds.all_off()
        except Exception:  # the original error matters more; the controller's watchdog is the backstop
            log.exception("could not switch the LEDs off after a capture")
    total_s = monotonic_s() - started
    return CapturedFrames(
        ambient=ambient.pixels,
        frames=np.stack(frames),
        leds=list(led_numbers),
        bit_depth=ambient.bit_depth,
        records=records,
        timings_s={"total": total_s, "per_frame": total_s / (len(led_numbers) + 1)},
        ground_truth=camera.ground_truth(),
    )
