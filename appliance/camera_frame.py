"""Where a pixel lies in the camera frame: the design's convention in one place.

x runs right along columns, y up against rows, and the image centre maps to x = y = 0;
``pixel_pitch_mm`` is the size of one pixel on the reference plane z = 0.
"""

from __future__ import annotations

import numpy as np


def pixel_to_mm(col, row, shape: tuple[int, int], pixel_pitch_mm: float) -> tuple:
    """Camera-frame ``(x, y)`` in mm of image positions (scalars or arrays, sub-pixel allowed)."""
    rows, cols = shape
    return (np.asarray(col) - (cols - 1) / 2.0) * pixel_pitch_mm, ((rows - 1) / 2.0 - np.asarray(row)) * pixel_pitch_mm


def pixel_grid_mm(shape: tuple[int, int], pixel_pitch_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``x`` and ``y`` (mm) of every pixel centre, each ``(H, W)`` float64."""
    rows, cols = shape
    return pixel_to_mm(*np.meshgrid(np.arange(cols), np.arange(rows)), shape, pixel_pitch_mm)
