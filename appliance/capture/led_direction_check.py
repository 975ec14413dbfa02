"""Was each frame lit from its own LED's side of the ring?

A frame that is lit but by the wrong LED (camera and controller out of step, so frame k
shows LED k-1) passes a brightness check and silently corrupts the normals. Light from
one side brightens the finger on that side: the brightness centroid over the finger
moves, relative to the centroid of the mean of all LED frames, toward the LED's azimuth.
The check compares that shift's direction with the LED's azimuth in the camera frame
(x along columns, y against rows).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from appliance.config import CaptureChecksConfig
from appliance.errors import FrameFromWrongLed


@dataclasses.dataclass(frozen=True)
class LedDirectionResult:
    """How one frame's brightness shift compares with its LED's azimuth."""

    led: int
    shift_px: tuple[float, float]
    shift_azimuth_deg: float
    led_azimuth_deg: float
    error_deg: float


def _centroid_xy(weights: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    total = float(weights.sum())
    if total <= 0:
        return np.zeros(2)
    return np.array([float((weights * x).sum()) / total, float((weights * y).sum()) / total])


def _angle_between_deg(a_deg: float, b_deg: float) -> float:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def led_direction_errors(
    ambient: np.ndarray,
    frames: np.ndarray,
    mask: np.ndarray,
    *,
    leds: Sequence[int],
    led_positions_mm: Sequence[Sequence[float]],
) -> list[LedDirectionResult]:
    """Brightness shift of every frame against its LED's azimuth.

    ``leds`` are the 1-based LED numbers of ``frames`` in order; ``led_positions_mm`` has
    every LED of the ring, LED 1 first.
    """
    rows, cols = np.nonzero(mask)
    # Camera frame: x to the right along columns, y up against rows.
    x, y = cols.astype(np.float64), -rows.astype(np.float64)
    lit = np.clip(frames[:, rows, cols].astype(np.float64) - ambient[rows, cols].astype(np.float64), 0, None)
    mean_centroid = _centroid_xy(lit.mean(axis=0), x, y)
    results = []
    for index, led in enumerate(leds):
        shift = _centroid_xy(lit[index], x, y) - mean_centroid
        position = led_positions_mm[led - 1]
        led_azimuth_deg = math.degrees(math.atan2(position[1], position[0]))
        shift_azimuth_deg = math.degrees(math.atan2(shift[1], shift[0]))
        results.append(
            LedDirectionResult(
                led=led,
                shift_px=(float(shift[0]), float(shift[1])),
                shift_azimuth_deg=shift_azimuth_deg,
                led_azimuth_deg=led_azimuth_deg,
                error_deg=_angle_between_deg(shift_azimuth_deg, led_azimuth_deg),
            )
        )
    return results


def check_lit_by_expected_led(
    ambient: np.ndarray,
    frames: np.ndarray,
    mask: np.ndarray,
    *,
    leds: Sequence[int],
    led_positions_mm: Sequence[Sequence[float]],
    checks: CaptureChecksConfig,
) -> list[LedDirectionResult]:
    """The per-frame results, or ``FrameFromWrongLed`` for the first frame lit from elsewhere.

    Shifts shorter than ``checks.led_min_shift_px`` are not judged: the finger's shape
    then does not tell the LEDs apart (too few LEDs, or a flat target).
    """
    results = led_direction_errors(ambient, frames, mask, leds=leds, led_positions_mm=led_positions_mm)
    for result in results:
        if math.hypot(*result.shift_px) < checks.led_min_shift_px:
            continue
        if result.error_deg > checks.led_direction_tolerance_deg:
            raise FrameFromWrongLed(
                f"frame for LED {result.led} is lit from azimuth {result.shift_azimuth_deg:.0f}°, but LED "
                f"{result.led} is at {result.led_azimuth_deg:.0f}° ({result.error_deg:.0f}° off, at most "
                f"{checks.led_direction_tolerance_deg:.0f}°): camera and LEDs out of step?",
                led=result.led,
                error_deg=result.error_deg,
            )
    return results
