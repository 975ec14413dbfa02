"""The capture sequence: ambient, one frame per LED, ambient again; LEDs off whatever happens.

Works with any ``LedController`` and ``Camera``; knows nothing of which backends they are.
Every frame is recorded with the acknowledgement instant of the LED change before it
and the start of its exposure, so that a capture record shows how fresh each frame was.
A finished capture is checked before it is returned (``acceptance``): the scene did not
change, there is a usable finger, and every frame was lit from its own LED's side.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from appliance.capture.acceptance import accept_capture
from appliance.config import CaptureConfig
from appliance.errors import ApplianceError, Cancelled, FrameNotLit
from appliance.hardware.interfaces import Camera, Frame, LedController, monotonic_s

log = logging.getLogger(__name__)


@dataclasses.dataclass
class FrameRecord:
    """When one frame was taken (``time.monotonic()`` seconds).

    ``frame`` names it as the capture folder does (``ambient``, ``led3``,
    ``ambient_after``); ``led`` is None for the ambient frames; ``ack_s`` is when the
    controller acknowledged the LED change the frame waited for.
    """

    frame: str
    led: int | None
    ack_s: float
    exposure_start_s: float | None
    sequence: int


@dataclasses.dataclass
class CapturedFrames:
    """What one capture produced.

    ``frames`` is ``(K, H, W)`` raw values at ``bit_depth``, one per LED of ``leds``
    (1-based); ``ambient`` and ``ambient_after`` are ``(H, W)`` with every LED off,
    before and after the LED frames. ``records`` has every frame in the order taken;
    ``acceptance`` the figures the checks measured.
    """

    ambient: np.ndarray
    frames: np.ndarray
    ambient_after: np.ndarray
    leds: list[int]
    bit_depth: int
    records: list[FrameRecord]
    timings_s: dict[str, float]
    acceptance: dict[str, Any] = dataclasses.field(default_factory=dict)
    ground_truth: dict[str, np.ndarray] | None = None

    def frame_timestamps(self) -> dict[str, Any]:
        """Every frame's timing for the capture record, in ms from the first acknowledgement."""
        origin_s = self.records[0].ack_s

        def ms(instant_s: float | None) -> float | None:
            return None if instant_s is None else round((instant_s - origin_s) * 1000.0, 3)

        return {
            "clock": "monotonic, ms from the first all-LEDs-off acknowledgement",
            "frames": [
                {
                    "frame": record.frame,
                    "led": record.led,
                    "ack_ms": ms(record.ack_s),
                    "exposure_start_ms": ms(record.exposure_start_s),
                    "sequence": record.sequence,
                }
                for record in self.records
            ],
        }


def check_lit(frame: np.ndarray, ambient: np.ndarray, *, led: int, bit_depth: int, min_gain: float) -> None:
    """Raise ``FrameNotLit`` unless the frame's bright region is clearly above ambient.

    The bright region is the top tenth of the frame (where the finger is under any LED);
    the floor of 2 % of full scale keeps a dark room from making noise look like light.
    """
    lit_level = float(np.percentile(frame, 90))
    ambient_level = float(np.percentile(ambient, 90))
    full_scale = 2**bit_depth - 1
    floor = 0.02 * full_scale
    if lit_level < max(min_gain * ambient_level, ambient_level + floor):
        why = (f"the frame with every LED off is at full scale ({ambient_level:.0f} of {full_scale}) in its brightest "
               "tenth: the exposure is too long or the room too bright for any LED to show"
               if ambient_level >= full_scale - floor else f"ambient at {ambient_level:.0f}")
        raise FrameNotLit(f"frame for LED {led} is not lit: brightest tenth at {lit_level:.0f}, {why}", led=led)


def _grab(camera: Camera, not_before_s: float, settings: CaptureConfig) -> Frame:
    # The timeout is for a camera that stalls: a frame cannot come before its exposure ends.
    exposure_s = (camera.exposure_us or 0.0) / 1e6
    return camera.grab(not_before_s=not_before_s, timeout_s=settings.grab_timeout_s + exposure_s)


def run_capture(
    leds: LedController,
    camera: Camera,
    *,
    led_numbers: Sequence[int],
    led_positions_mm: Sequence[Sequence[float]],
    settings: CaptureConfig,
    cancel: threading.Event | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> CapturedFrames:
    """Take an ambient frame, one frame per LED in ``led_numbers`` (1-based), an ambient frame.

    ``led_positions_mm`` has every LED of the ring, LED 1 first, in the camera frame.
    Every LED is off when this returns or raises. Raises ``Cancelled`` when ``cancel`` is
    set between frames, ``FrameNotLit`` for a frame its LED did not light, another
    ``CaptureRejected`` when the checks find the capture unusable, and whatever the
    hardware raises. ``on_frame(k, total)`` is called after the k-th of ``total`` frames.
    """
    settle_s = settings.settle_ms / 1000.0
    started = monotonic_s()
    records: list[FrameRecord] = []

    def take(name: str, led: int | None, ack_s: float) -> Frame:
        frame = _grab(camera, ack_s + settle_s, settings)
        records.append(FrameRecord(name, led, ack_s, frame.exposure_start_s, frame.sequence))
        if on_frame is not None:
            on_frame(len(records), len(led_numbers) + 2)
        return frame

    frames: list[np.ndarray] = []
    try:
        ambient = take("ambient", None, leds.all_off())
        for led in led_numbers:
            if cancel is not None and cancel.is_set():
                raise Cancelled("capture cancelled")
            frame = take(f"led{led}", led, leds.set_led(led, settings.led_level))
            leds.set_led(led, 0.0)
            check_lit(frame.pixels, ambient.pixels, led=led, bit_depth=frame.bit_depth, min_gain=settings.lit_min_gain)
            frames.append(frame.pixels)
        ambient_after = take("ambient_after", None, leds.all_off())
    finally:
        try:
            leds.all_off()
        except ApplianceError as exc:  # expected with a controller gone; its watchdog is the backstop
            log.warning("could not switch the LEDs off after a capture: %s", exc.detail)
        except Exception:  # the original error matters more
            log.exception("could not switch the LEDs off after a capture")
    frames_s = monotonic_s() - started
    stack = np.stack(frames)
    acceptance = accept_capture(
        ambient.pixels,
        stack,
        ambient_after.pixels,
        leds=list(led_numbers),
        led_positions_mm=led_positions_mm,
        bit_depth=ambient.bit_depth,
        checks=settings.checks,
    )
    total_s = monotonic_s() - started
    return CapturedFrames(
        ambient=ambient.pixels,
        frames=stack,
        ambient_after=ambient_after.pixels,
        leds=list(led_numbers),
        bit_depth=ambient.bit_depth,
        records=records,
        timings_s={
            "total": total_s,
            "frames": frames_s,
            "per_frame": frames_s / len(records),
            "checks": total_s - frames_s,
        },
        acceptance=acceptance,
        ground_truth=camera.ground_truth(),
    )
