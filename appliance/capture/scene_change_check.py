"""Did the room light change, or the finger move, while the LED frames were taken?

Two frames with every LED off bracket the LED frames: ``ambient`` before and
``ambient_after`` after. Room light shows as a change of their mean level; motion shows
as a local change beyond sensor noise once any global change is divided out. The noise
is estimated from the difference itself (median absolute deviation), which is robust
while less than half of the image changes. In a dark room the ambient frames carry too
little signal to show motion; the check then passes and says nothing.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from appliance.capture.robust_noise import robust_sigma
from appliance.config import CaptureChecksConfig
from appliance.errors import FingerMoved, RoomLightChanged

# Smoothing before differencing: averages noise down without hiding a finger's edge.
BLUR_KERNEL_PX = 5


@dataclasses.dataclass(frozen=True)
class SceneChange:
    """How the two ambient frames differ."""

    mean_before: float
    mean_after: float
    changed_fraction: float


def measure_scene_change(
    ambient: np.ndarray, ambient_after: np.ndarray, *, noise_sigmas: float
) -> SceneChange:
    before = ambient.astype(np.float32)
    after = ambient_after.astype(np.float32)
    mean_before, mean_after = float(before.mean()), float(after.mean())
    if mean_after > 0:
        after *= mean_before / mean_after  # a uniform change of room light is not motion
    kernel = (BLUR_KERNEL_PX, BLUR_KERNEL_PX)
    difference = cv2.blur(after, kernel) - cv2.blur(before, kernel)
    sigma = robust_sigma(difference)
    # Quantisation leaves a floor of noise even where the MAD of integer data is 0.
    sigma = max(sigma, 0.5 / BLUR_KERNEL_PX)
    changed = float((np.abs(difference) > noise_sigmas * sigma).mean())
    return SceneChange(mean_before=mean_before, mean_after=mean_after, changed_fraction=changed)


def check_scene_unchanged(
    ambient: np.ndarray, ambient_after: np.ndarray, *, bit_depth: int, checks: CaptureChecksConfig
) -> SceneChange:
    """The measured change, or ``RoomLightChanged`` / ``FingerMoved``."""
    if ambient.shape != ambient_after.shape:
        raise ValueError(f"ambient frames differ in shape: {ambient.shape} and {ambient_after.shape}")
    change = measure_scene_change(ambient, ambient_after, noise_sigmas=checks.motion_noise_sigmas)
    full_scale = float(2**bit_depth - 1)
    level_change = abs(change.mean_after - change.mean_before)
    allowed = max(
        checks.room_light_max_change * max(change.mean_before, change.mean_after),
        checks.room_light_floor_fraction * full_scale,
    )
    if level_change > allowed:
        raise RoomLightChanged(
            f"the room light changed during the capture: ambient level {change.mean_before:.1f} before, "
            f"{change.mean_after:.1f} after (at most {allowed:.1f} apart); shade the window",
            mean_before=change.mean_before,
            mean_after=change.mean_after,
        )
    if change.changed_fraction > checks.motion_max_fraction:
        raise FingerMoved(
            f"{change.changed_fraction:.1%} of the image changed between the ambient frames before and "
            f"after the LED frames (at most {checks.motion_max_fraction:.1%}): hold the finger still",
            changed_fraction=change.changed_fraction,
        )
    return change
