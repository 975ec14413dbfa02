"""Ridge images: a band-pass of depth, and the unrolled print at 500 ppi."""

from __future__ import annotations

import cv2
import numpy as np

PPI_500_MM = 25.4 / 500.0


def masked_blur(image: np.ndarray, mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of ``image`` using only pixels in ``mask`` (normalised convolution)."""
    weights = mask.astype(np.float32)
    values = np.where(mask, image, 0.0).astype(np.float32)
    blurred = cv2.GaussianBlur(values, (0, 0), sigma_px)
    norm = cv2.GaussianBlur(weights, (0, 0), sigma_px)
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
