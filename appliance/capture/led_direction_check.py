"""Was each frame lit from its own LED's side of the ring?

A frame that is lit but by the wrong LED (camera and controller out of step, so frame k
shows LED k-1) passes a brightness check and silently corrupts the normals. Light from
one side brightens the finger on that side: the brightness centroid over the finger
moves, relative to the centroid of the mean of all LED frames, toward the LED's azimuth.
With a subset of the ring the mean itself leans toward the subset, so the shift points
along the LED's azimuth vector minus the mean of the subset's azimuth vectors (for the
whole ring that mean is zero). Directions are in the camera frame: x along columns,
y against rows.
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
    """How one frame's brightness shift compares with the direction its LED should move it.

    ``led_azimuth_deg`` is that expected direction: the LED's azimuth for the whole ring,
    its azimuth relative to the other used LEDs for a subset.
    """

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


# An LED whose azimuth vector is this close to the mean of the used LEDs' (unit vectors)
# sits in the middle of them: its side is not distinct enough to judge.
MIN_EXPECTED_OFFSET = 0.5


def led_direction_errors(
    ambient: np.ndarray,
    frames: np.ndarray,
    mask: np.ndarray,
    *,
    leds: Sequence[int],
    led_positions_mm: Sequence[Sequence[float]],
) -> list[LedDirectionResult]:
    """Brightness shift of every frame against the direction its LED should move it.

    ``leds`` are the 1-based LED numbers of ``frames`` in order; ``led_positions_mm`` has
    every LED of the ring, LED 1 first. LEDs in the middle of the used ones (see
    ``MIN_EXPECTED_OFFSET``) are left out.
    """
    rows, cols = np.nonzero(mask)
    # Camera frame: x to the right along columns, y up against rows.
    x, y = cols.astype(np.float64), -rows.astype(np.float64)
    lit = np.clip(frames[:, rows, cols].astype(np.float64) - ambient[rows, cols].astype(np.float64), 0, None)
    mean_centroid = _centroid_xy(lit.mean(axis=0), x, y)
    azimuths = np.array([led_positions_mm[led - 1][:2] for led in leds], dtype=np.float64)
    azimuths /= np.linalg.norm(azimuths, axis=1, keepdims=True)
    expected = azimuths - azimuths.mean(axis=0)
    results = []
    for index, led in enumerate(leds):
        if np.linalg.norm(expected[index]) < MIN_EXPECTED_OFFSET:
            continue
        shift = _centroid_xy(lit[index], x, y) - mean_centroid
        led_azimuth_deg = math.degrees(math.atan2(expected[index][1], expected[index][0]))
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
