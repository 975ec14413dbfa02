"""Accept or reject a finished capture, with a named reason when it cannot be used.

Runs the checks in the order a person at the kiosk should fix things: the scene changed
(room light, motion), then the finger itself (absent, overexposed, dark, small, off
centre), then the frames' LED order (a frame lit from the wrong side of the ring).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from appliance.capture.finger_checks import check_finger
from appliance.capture.led_direction_check import check_lit_by_expected_led
from appliance.capture.scene_change_check import check_scene_unchanged
from appliance.config import CaptureChecksConfig


def accept_capture(
    ambient: np.ndarray,
    frames: np.ndarray,
    ambient_after: np.ndarray,
    *,
    leds: Sequence[int],
    led_positions_mm: Sequence[Sequence[float]],
    bit_depth: int,
    checks: CaptureChecksConfig,
) -> dict[str, Any]:
    """The figures the checks measured, for the capture record; raises ``CaptureRejected``."""
    change = check_scene_unchanged(ambient, ambient_after, bit_depth=bit_depth, checks=checks)
    finger = check_finger(ambient, frames, bit_depth=bit_depth, checks=checks)
    directions = check_lit_by_expected_led(
        ambient, frames, finger.mask, leds=leds, led_positions_mm=led_positions_mm, checks=checks
    )
    return {
        "ambient_mean_before": round(change.mean_before, 3),
        "ambient_mean_after": round(change.mean_after, 3),
        "changed_fraction": round(change.changed_fraction, 5),
        "finger_area_fraction": round(finger.area_fraction, 4),
        "finger_centroid_rc": [round(value, 1) for value in finger.centroid_rc],
        "finger_signal_fraction": round(finger.signal_fraction, 4),
        "led_direction_error_deg": {str(result.led): round(result.error_deg, 1) for result in directions},
    }
