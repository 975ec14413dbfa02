"""The live preview: frames the hardware thread grabs between captures while someone watches.

Only the hardware thread calls ``PreviewLoop.step`` (it alone touches the camera and the
LEDs); the API only reads the latest frame and placement, and says it is watching. A frame
is encoded once, whatever the number of clients, so a client can never slow the camera:
each takes the latest frame when it is ready for one.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any

import cv2
import numpy as np

from appliance.capture.placement import GUIDANCE_TEXT, PlacementFigures, analyse_preview, guidance
from appliance.config import AppConfig
from appliance.errors import BadInput
from appliance.hardware.interfaces import Camera, LedController
from appliance.service.events import EventBus

# Placement events go out when the code changes, and at least this often while it does not.
PLACEMENT_EVENT_INTERVAL_S = 0.5
# A previous frame older than this (a capture came between) says nothing about motion.
STALE_PLACEMENT_S = 1.0
# The preview's 8-bit picture maps this percentile of the frame to this value (display only).
DISPLAY_PERCENTILE, DISPLAY_LEVEL = 99.5, 235.0


@dataclasses.dataclass(frozen=True)
class PreviewFrame:
    jpeg: bytes
    sequence: int
    taken_s: float  # time.monotonic()
    width: int
    height: int


@dataclasses.dataclass(frozen=True)
class Placement:
    code: str
    figures: PlacementFigures
    ready_for_s: float
    sequence: int
    taken_s: float
    frame_mm: tuple[float, float]  # the preview's field of view, width and height

    def to_record(self) -> dict[str, Any]:
        offset = self.figures.offset_mm
        return {
            "code": self.code,
            "text": GUIDANCE_TEXT[self.code],
            "ready_for_s": round(self.ready_for_s, 3),
            "frame": self.sequence,
            "age_s": round(time.monotonic() - self.taken_s, 3),
            **dataclasses.asdict(self.figures),
            "offset_mm": None if offset is None else {"x": offset[0], "y": offset[1]},
            "frame_mm": {"width": self.frame_mm[0], "height": self.frame_mm[1]},
        }


def display_image(pixels: np.ndarray, *, bit_depth: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The frame downscaled to ``width``: as fractions of full scale (float32, for analysis)
    and as an 8-bit picture brightened for a screen (uint8, for the JPEG)."""
    rows, cols = pixels.shape
    height = max(1, round(rows * width / cols))
    small = cv2.resize(pixels, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32)
    small /= float(2**bit_depth - 1)
    top = max(float(np.percentile(small[::4, ::4], DISPLAY_PERCENTILE)), 1e-3)
    picture = np.clip(small * (DISPLAY_LEVEL / top), 0, 255).astype(np.uint8)
    return small, picture


class PreviewLoop:
    def __init__(self, config: AppConfig, events: EventBus) -> None:
        self.config = config
        self.events = events
        self._watched_until_s = 0.0
        self._lock = threading.Lock()
        self.frame: PreviewFrame | None = None
        self.placement: Placement | None = None
        self.lit = False  # the LEDs are at the preview level
        self._lit_generation = 0  # the controller's generation when they were lit
        self._lit_ack_s = 0.0
        self._next_frame_s = 0.0
        self._sequence = 0
        self._ready_since_s: float | None = None
        self._last_event: tuple[str, float] = ("", 0.0)
        self.auto_armed = True  # an auto-capture waits for the finger to leave before the next

    # -- called by the API ------------------------------------------------------
    def watch(self) -> None:
        """A client wants frames: keep the preview running for ``preview.idle_s`` more."""
        with self._lock:
            self._watched_until_s = time.monotonic() + self.config.preview.idle_s

    @property
    def wanted(self) -> bool:
        return time.monotonic() < self._watched_until_s

    # -- called by the hardware thread ----------------------------------------
    def wait_s(self) -> float:
        """How long the hardware thread may wait for a job before the next preview frame is due."""
        return max(0.0, self._next_frame_s - time.monotonic())

    def step(self, leds: LedController, camera: Camera) -> Placement:
        """Grab, analyse and encode one preview frame; the LEDs stay at the preview level."""
        preview, capture = self.config.preview, self.config.capture
        started = time.monotonic()
        self._next_frame_s = started + 1.0 / preview.frame_rate_hz
        # A controller that reconnected or rebooted since has its LEDs off.
        if not self.lit or leds.generation() != self._lit_generation:
            self._lit_generation = leds.generation()
            for led in range(1, leds.led_count + 1):
                self._lit_ack_s = leds.set_led(led, preview.led_level)
            self.lit = True
        frame = camera.grab(not_before_s=self._lit_ack_s + capture.settle_ms / 1000.0,
                            timeout_s=capture.grab_timeout_s)
        image, picture = display_image(frame.pixels, bit_depth=frame.bit_depth, width=preview.width)
        ok, jpeg = cv2.imencode(".jpg", picture, [cv2.IMWRITE_JPEG_QUALITY, preview.jpeg_quality])
        if not ok:
            raise BadInput("the preview frame could not be encoded as JPEG")
        taken_s = time.monotonic()
        previous = self.placement
        if previous is not None and taken_s - previous.taken_s > STALE_PLACEMENT_S:
            previous = None  # a capture or a pause came between: no speed from that
        pitch_mm = self.config.rig.pixel_pitch_mm * frame.pixels.shape[1] / image.shape[1]
        figures = analyse_preview(
            image, pixel_pitch_mm=pitch_mm, min_contrast=self.config.placement.min_contrast,
            min_coverage=self.config.placement.min_coverage,
            previous=previous.figures if previous else None,
            interval_s=taken_s - previous.taken_s if previous else 0.0,
        )
        code = guidance(figures, self.config.placement)
        if code != "ready":
            self._ready_since_s = None
        elif self._ready_since_s is None:
            self._ready_since_s = taken_s
        if code == "no_finger":
            self.auto_armed = True
        self._sequence += 1
        placement = Placement(code, figures, 0.0 if self._ready_since_s is None else taken_s - self._ready_since_s,
                              self._sequence, taken_s,
                              (round(image.shape[1] * pitch_mm, 3), round(image.shape[0] * pitch_mm, 3)))
        self.frame = PreviewFrame(jpeg.tobytes(), self._sequence, taken_s, picture.shape[1], picture.shape[0])
        self.placement = placement
        last_code, last_s = self._last_event
        if code != last_code or taken_s - last_s >= PLACEMENT_EVENT_INTERVAL_S:
            self._last_event = (code, taken_s)
            self.events.publish("placement", placement.to_record())
        return placement

    def darken(self, leds: LedController) -> None:
        """LEDs off after the preview (a capture switches them off itself)."""
        if self.lit:
            leds.all_off()
        self.released()

    def released(self) -> None:
        """The preview no longer holds the LEDs (a capture took over, or the devices closed)."""
        self.lit = False
        self._ready_since_s = None

    def auto_capture_due(self, placement: Placement) -> bool:
        hold_s = self.config.placement.auto_capture_hold_s
        return hold_s is not None and self.auto_armed and placement.code == "ready" and placement.ready_for_s >= hold_s
