"""Unroll the curved finger into a flat print with true ridge spacing.

The finger's smooth shape (depth without ridges) gives arc length along every row from
the finger's central column (``u``) and along that central column (``v``); the flat
print samples the ridge map on a regular ``(u, v)`` grid, so a ridge spacing measured on
the print is a spacing on the skin, out to the finger's sides.
"""

from __future__ import annotations

import cv2
import numpy as np

from appliance.pipeline.ridges import PPI_500_MM, masked_blur


def _arc_steps(heights: np.ndarray, valid: np.ndarray, pitch: float, axis: int) -> np.ndarray:
    """Length of each step between neighbours along ``axis``; a flat step off the mask."""
    rise = np.diff(heights, axis=axis)
    both = np.logical_and(np.take(valid, range(1, valid.shape[axis]), axis=axis),
                          np.take(valid, range(0, valid.shape[axis] - 1), axis=axis))
    return np.where(both, np.sqrt(pitch**2 + rise**2), pitch)


def skin_coordinates(
    depth: np.ndarray, mask: np.ndarray, *, pixel_pitch_mm: float, smooth_mm: float = 0.5
) -> tuple[np.ndarray, np.ndarray, int]:
    """Arc-length coordinates of every pixel on the smooth finger surface.

    Returns
    -------
    u : (H, W) float64
        Arc length along the pixel's row from the central column, mm (negative to the left).
    v : (H,) float64
        Arc length down the central column from the first row, mm.
    centre_col : int
    """
    smooth = masked_blur(np.nan_to_num(depth), mask, smooth_mm / pixel_pitch_mm).astype(float)
    cols = np.flatnonzero(mask.any(axis=0))
    centre_col = int(round(np.average(np.arange(mask.shape[1]), weights=mask.sum(axis=0)))) if cols.size else 0
    row_steps = _arc_steps(smooth, mask, pixel_pitch_mm, axis=1)
    u = np.concatenate([np.zeros((mask.shape[0], 1)), np.cumsum(row_steps, axis=1)], axis=1)
    u -= u[:, centre_col : centre_col + 1]
    column = smooth[:, centre_col]
    column_steps = _arc_steps(column, mask[:, centre_col], pixel_pitch_mm, axis=0)
    v = np.concatenate([[0.0], np.cumsum(column_steps)])
    return u, v, centre_col


def unroll(
    image: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    *,
    pixel_pitch_mm: float,
    output_pitch_mm: float = PPI_500_MM,
    background: int = 255,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``image`` onto the unrolled skin at ``output_pitch_mm``.

    Parameters
    ----------
    image : (H, W) uint8
        Ridge map at camera resolution.
    depth : (H, W) float, mm, NaN off the mask
    mask : (H, W) bool

    Returns
    -------
    print_image : (h, w) uint8, ``background`` off the finger
    print_mask : (h, w) bool
    """
    u, v, _ = skin_coordinates(depth, mask, pixel_pitch_mm=pixel_pitch_mm)
    rows_on = np.flatnonzero(mask.any(axis=1))
    if rows_on.size == 0:
        return np.full((1, 1), background, np.uint8), np.zeros((1, 1), bool)
    u_on = u[mask]
    grid_u = np.arange(u_on.min(), u_on.max() + output_pitch_mm, output_pitch_mm)
    grid_v = np.arange(v[rows_on[0]], v[rows_on[-1]] + output_pitch_mm, output_pitch_mm)
    source_rows = np.interp(grid_v, v, np.arange(len(v)))
    cols = np.arange(mask.shape[1], dtype=float)
    map_cols = np.empty((len(grid_v), len(grid_u)), dtype=np.float32)
    for j, row in enumerate(np.rint(source_rows).astype(int)):  # one np.interp per output row
        map_cols[j] = np.interp(grid_u, u[row], cols, left=-1.0, right=-1.0)
    map_rows = np.repeat(source_rows[:, None], len(grid_u), axis=1).astype(np.float32)
    sampled = cv2.remap(image, map_cols, map_rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=background)
    sampled_mask = cv2.remap(mask.astype(np.uint8), map_cols, map_rows, cv2.INTER_NEAREST,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
    return np.where(sampled_mask, sampled, background).astype(np.uint8), sampled_mask
