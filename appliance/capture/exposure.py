"""Exposure calibration: the exposure at which the brightest LED frame fills ~80 % of the
sensor's range on the finger without clipping.

Pixel values are proportional to exposure (ambient included), so each round predicts the
exposure that brings the finger's brightest level to the target, takes the LED frames
again at it, and stops once the level is within tolerance. A clipped round can say only
"too bright", so it halves the exposure instead.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from appliance.config import CaptureConfig
from appliance.errors import CaptureRejected, ExposureUnsupported
from appliance.hardware.interfaces import Camera, LedController

# The finger's brightest level is this percentile over the pixels that the LEDs light: a
# single glint does not set the exposure, and a clipped tenth of a percent is tolerated.
BRIGHTEST_PERCENTILE = 99.5


@dataclasses.dataclass(frozen=True)
class ExposureResult:
    exposure_us: float
    brightest_fraction: float  # of full scale, at ``exposure_us``
    clipped_fraction: float  # share of lit finger pixels at full scale
    rounds: list[dict]


def brightest_level(ambient: np.ndarray, frames: np.ndarray, full_scale: int) -> tuple[float, float]:
    """The lit finger's brightest level and clipped share, both as fractions.

    Lit pixels are those some LED brightens by a tenth of the brightest gain in the image.
    """
    brightest = frames.max(axis=0).astype(np.float64)
    gain = brightest - ambient
    lit = gain > 0.1 * gain.max()
    if not lit.any():
        raise CaptureRejected("no LED brightens the image: nothing to set the exposure on")
    return (float(np.percentile(brightest[lit], BRIGHTEST_PERCENTILE)) / full_scale,
            float(np.mean(brightest[lit] >= full_scale)))


def take_led_frames(leds: LedController, camera: Camera, led_numbers: Sequence[int],
                    settings: CaptureConfig) -> tuple[np.ndarray, np.ndarray]:
    """Ambient and one frame per LED, LEDs off afterwards, without the capture checks."""
    settle_s = settings.settle_ms / 1000.0
    try:
        ambient = camera.grab(not_before_s=leds.all_off() + settle_s, timeout_s=settings.grab_timeout_s).pixels
        frames = []
        for led in led_numbers:
            acknowledged = leds.set_led(led, settings.led_level)
            frames.append(camera.grab(not_before_s=acknowledged + settle_s, timeout_s=settings.grab_timeout_s).pixels)
            leds.set_led(led, 0.0)
    finally:
        leds.all_off()
    return ambient, np.stack(frames)


def calibrate_exposure(
    leds: LedController,
    camera: Camera,
    *,
    led_numbers: Sequence[int],
    settings: CaptureConfig,
    start_us: float,
    target_fraction: float = 0.8,
    tolerance: float = 0.05,
    max_rounds: int = 8,
    limits_us: tuple[float, float] = (50.0, 1_000_000.0),
) -> ExposureResult:
    """Find the exposure that puts the finger's brightest level at ``target_fraction``.

    The camera is left at the exposure found. Raises ``ExposureUnsupported`` for a camera
    without exposure control and ``CaptureRejected`` when no LED lights anything.
    """
    if not camera.supports_exposure:
        raise ExposureUnsupported(f"camera {camera.name} has no exposure control to calibrate")
    full_scale = 2**camera.bit_depth - 1
    exposure_us = camera.set_exposure_us(start_us)
    rounds = []
    for _ in range(max_rounds):
        ambient, frames = take_led_frames(leds, camera, led_numbers, settings)
        level, clipped = brightest_level(ambient, frames, full_scale)
        rounds.append({"exposure_us": exposure_us, "brightest_fraction": level, "clipped_fraction": clipped})
        if clipped < 0.001 and abs(level - target_fraction) <= tolerance:
            return ExposureResult(exposure_us, level, clipped, rounds)
        wanted = exposure_us / 2 if level >= 0.999 else exposure_us * target_fraction / level
        exposure_us = camera.set_exposure_us(float(np.clip(wanted, *limits_us)))
    raise CaptureRejected(
        f"the exposure did not settle within {max_rounds} rounds; the last gave {level:.0%} of full scale "
        f"at {exposure_us:.0f} us"
    )
