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


def image_shift_px(offsets_mm: np.ndarray, pixel_pitch_mm: float) -> np.ndarray:
    """Sideways offsets ``(..., 2)`` (x right, y up, mm) as image shifts ``(..., 2)``
    (column, row pixels: rows run down)."""
    offsets_mm = np.asarray(offsets_mm, dtype=float)
    return np.stack([offsets_mm[..., 0], -offsets_mm[..., 1]], axis=-1) / pixel_pitch_mm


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
    shift_col, shift_row = image_shift_px((pose.x_mm, pose.y_mm), pixel_pitch_mm)
    matrix = np.array([
        [scale, 0.0, centre_col * (1 - scale) + shift_col],
        [0.0, scale, centre_row * (1 - scale) + shift_row],
    ])
    moved = cv2.warpAffine(radiance, matrix, (cols, rows), flags=cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)
    sigma_px = abs(pose.z_mm) * defocus_px_per_mm
    if sigma_px >= MIN_DEFOCUS_PX:
        moved = cv2.GaussianBlur(moved, (0, 0), sigma_px)
    return moved


def posed_truth(normals: np.ndarray, height_mm: np.ndarray, albedo: np.ndarray, mask: np.ndarray, *,
                shift_px: tuple[float, float]) -> dict[str, np.ndarray]:
    """The finger's truth moved sideways by ``shift_px`` (column, row pixels), as
    ``apply_pose`` moves its light: ``normals`` (H, W, 3), ``depth`` (mm) and ``albedo``
    (H, W) float32, NaN off the moved ``mask`` (H, W) bool.

    Resampled from the finger's own pixels only (its background is no part of it): the
    normals bicubically (Lanczos) and renormalised, since the ridges tilt them by some 18
    degrees within a few pixels; the depth and albedo as the mean of their neighbours on
    the finger, weighted bilinearly.
    """
    inside = mask.astype(np.float32)
    if shift_px == (0.0, 0.0):
        moved_mask, moved_normals = mask, normals.astype(np.float32)
        depth, moved_albedo = height_mm.astype(np.float32), albedo.astype(np.float32)
    else:
        matrix = np.array([[1.0, 0.0, shift_px[0]], [0.0, 1.0, shift_px[1]]])

        def moved(image: np.ndarray, interpolation: int) -> np.ndarray:
            return cv2.warpAffine(np.ascontiguousarray(image, dtype=np.float32), matrix, mask.shape[::-1],
                                  flags=interpolation, borderMode=cv2.BORDER_CONSTANT)

        weight = moved(inside, cv2.INTER_LINEAR)
        moved_mask = weight >= 0.5
        moved_normals = np.stack([moved(normals[..., c] * inside, cv2.INTER_LANCZOS4) for c in range(3)], axis=-1)
        moved_normals /= np.maximum(np.linalg.norm(moved_normals, axis=-1, keepdims=True), 1e-12)
        depth, moved_albedo = (moved(values * inside, cv2.INTER_LINEAR) / np.maximum(weight, 1e-6)
                               for values in (height_mm, albedo))
    return {
        "normals": np.where(moved_mask[..., None], moved_normals, np.nan).astype(np.float32),
        "depth": np.where(moved_mask, depth, np.nan).astype(np.float32),
        "mask": moved_mask,
        "albedo": moved_albedo.astype(np.float32),
    }
