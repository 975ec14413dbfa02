"""A simulated finger that moves: a time-scripted pose offset applied to rendered light.

Re-rendering the finger at every pose would cost far more than a preview frame may, so a
pose is applied to the rest pose's radiance as the optics would show it: shifted by its
x and y offsets, magnified toward the camera and blurred away from the focal plane.
That is what placement guidance sees; the ground truth stays that of the rest pose, so a
capture is true to it once the script has settled at offset zero.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from appliance.config import FingerMotionConfig

# Below this blur (pixels) the image is taken as in focus and left sharp.
MIN_DEFOCUS_PX = 0.3


@dataclasses.dataclass(frozen=True)
class PoseOffset:
    """Offset of the finger from its rest pose, mm, in the camera frame (x right, y up, z to the camera)."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0


def pose_at(motion: FingerMotionConfig, elapsed_s: float) -> PoseOffset:
    """The scripted offset ``elapsed_s`` seconds into the script: linear between keyframes,
    the first pose before the first keyframe and the last after the last."""
    times = np.array([k.at_s for k in motion.keyframes])
    offsets = np.array([[k.x_mm, k.y_mm, k.z_mm] for k in motion.keyframes])
    x, y, z = (float(np.interp(elapsed_s, times, offsets[:, axis])) for axis in range(3))
    return PoseOffset(x, y, z)


def apply_pose(
    radiance: np.ndarray, pose: PoseOffset, *, pixel_pitch_mm: float, magnification_per_mm: float = 0.0,
    defocus_px_per_mm: float = 0.0,
) -> np.ndarray:
    """``radiance`` ``(H, W)`` float32 as seen with the finger at ``pose``, ``(H, W)`` float32.

    Magnification ``1 + z * magnification_per_mm`` about the image centre, then a shift of
    ``(x, y) / pixel_pitch_mm`` pixels (y up, against rows), then a Gaussian blur of sigma
    ``|z| * defocus_px_per_mm``. Edges repeat the border (background, away from the finger).
    """
    if pose == PoseOffset():
        return radiance
    rows, cols = radiance.shape
    scale = 1.0 + pose.z_mm * magnification_per_mm
    centre_col, centre_row = (cols - 1) / 2.0, (rows - 1) / 2.0
    shift_col, shift_row = pose.x_mm / pixel_pitch_mm, -pose.y_mm / pixel_pitch_mm
    matrix = np.array([
        [scale, 0.0, centre_col * (1 - scale) + shift_col],
        [0.0, scale, centre_row * (1 - scale) + shift_row],
    ])
    moved = cv2.warpAffine(radiance, matrix, (cols, rows), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    sigma_px = abs(pose.z_mm) * defocus_px_per_mm
    if sigma_px >= MIN_DEFOCUS_PX:
        moved = cv2.GaussianBlur(moved, (0, 0), sigma_px)
    return moved
