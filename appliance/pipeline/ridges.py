"""Ridge images: a band-pass of depth, and the unrolled print at 500 ppi."""

from __future__ import annotations

import cv2
import numpy as np

PPI_500_MM = 25.4 / 500.0


# Past this sigma a blur runs on a decimated image: the result is smooth at the scale of
# the decimation, and the cost falls by the square of the factor.
DIRECT_BLUR_MAX_SIGMA_PX = 6.0


def gaussian_blur(image: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur ``(H, W)`` float32; wide kernels are applied at a coarser scale."""
    image = image.astype(np.float32)
    if sigma_px <= DIRECT_BLUR_MAX_SIGMA_PX:
        return cv2.GaussianBlur(image, (0, 0), sigma_px)
    factor = int(sigma_px // 3)
    rows, cols = image.shape
    small = cv2.resize(image, (max(1, cols // factor), max(1, rows // factor)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / factor)
    return cv2.resize(small, (cols, rows), interpolation=cv2.INTER_LINEAR)


def masked_blur(image: np.ndarray, mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of ``image`` using only pixels in ``mask`` (normalised convolution)."""
    values = np.where(mask, image, 0.0)
    blurred = gaussian_blur(values, sigma_px)
    norm = gaussian_blur(mask.astype(np.float32), sigma_px)
    return np.where(norm > 1e-6, blurred / np.maximum(norm, 1e-6), 0.0)


def ridge_height(depth: np.ndarray, mask: np.ndarray, *, pixel_pitch_mm: float, sigma_mm: float = 0.5) -> np.ndarray:
    """Ridge-scale relief ``(H, W)`` float32 (depth units), 0 off the mask.

    Depth minus its masked Gaussian blur at ``sigma_mm``: the finger's shape goes, the
    ridges (0.4-0.5 mm apart) stay.
    """
    filled = np.where(mask, depth, 0.0)
    detail = filled - masked_blur(filled, mask, sigma_mm / pixel_pitch_mm)
    return np.where(mask, detail, 0.0).astype(np.float32)


def ridge_image(relief: np.ndarray, mask: np.ndarray, *, pixel_pitch_mm: float, window_mm: float = 1.0) -> np.ndarray:
    """8-bit ridge map ``(H, W)`` uint8, ridges dark, background white.

    The relief is normalised by its local RMS over ``window_mm`` so contrast is even across
    the finger.
    """
    sigma = window_mm / pixel_pitch_mm
    local_rms = np.sqrt(masked_blur(relief.astype(np.float32) ** 2, mask, sigma))
    normalised = relief / np.maximum(local_rms, 1e-9)
    grey = 128.0 - 50.0 * normalised
    return np.where(mask, np.clip(grey, 0, 255), 255).astype(np.uint8)
