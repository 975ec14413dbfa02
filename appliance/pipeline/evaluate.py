"""Accuracy figures of a reconstruction against ground truth."""

from __future__ import annotations

import numpy as np

from appliance.pipeline.quality import block_figures


def angular_error_deg(normals: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Angle between estimated and true normals on ``mask``, degrees, ``(M,)`` float64."""
    cosine = np.einsum("mc,mc->m", normals[mask].astype(float), truth[mask].astype(float))
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def slope_deg(normals: np.ndarray) -> np.ndarray:
    """Slope of the surface, the angle between each normal ``(..., 3)`` and the camera's
    axis, degrees ``(...)`` float64."""
    return np.degrees(np.arccos(np.clip(normals[..., 2], -1.0, 1.0)))


# Skin sloping less than this every finger mask holds; skin sloping from it up to the
# nail edge (80°) is where masks differ, judged on its own.
MODERATE_SLOPE_DEG = 60.0
STEEP_SLOPE_DEG = 80.0


def depth_error(depth: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Depth minus truth on ``mask`` after removing the mean offset, ``(M,)`` float64."""
    difference = depth[mask].astype(float) - truth[mask].astype(float)
    return difference - difference.mean()


def accuracy_figures(
    normals: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    truth: dict[str, np.ndarray],
    *,
    solved: np.ndarray | None = None,
) -> dict[str, float]:
    """Mean and median angular error (degrees) and RMS depth error on the common mask.

    With ``solved`` (pixels that had a normal of their own, confidence > 0) the angular
    errors are over those, and ``solved_share`` says what share of the common mask they
    cover; depth is judged everywhere, since every pixel has one.
    """
    common = mask & truth["mask"] & np.isfinite(normals).all(axis=-1)
    if not common.any():
        return {"evaluated_pixels": 0}
    judged = common if solved is None else common & solved
    angles = angular_error_deg(normals, truth["normals"], judged)
    figures = {
        "evaluated_pixels": int(judged.sum()),
        "solved_share": float(judged.sum() / common.sum()),
        "mean_angular_error_deg": float(angles.mean()),
        "median_angular_error_deg": float(np.median(angles)),
        "p95_angular_error_deg": float(np.percentile(angles, 95)),
    }
    if "depth" in truth:
        error = depth_error(depth, truth["depth"], common)
        figures["depth_rms_error"] = float(np.sqrt(np.mean(error**2)))
        figures["depth_absolute_offset"] = float(np.mean(depth[common] - truth["depth"][common]))
    return figures


def register_print(
    image: np.ndarray, mask: np.ndarray, truth_image: np.ndarray, truth_mask: np.ndarray
) -> tuple[int, int]:
    """Translation ``(rows, cols)`` that lays a print on its truth print.

    Print pixel ``(r, c)`` shows the skin of truth pixel ``(r + rows, c + cols)``. Phase
    correlation of the two grey images (each zero-mean on its mask): the ridge pattern's
    minutiae and curvature make the peak unique even though ridges repeat.
    """
    a = np.where(mask, image.astype(float) - image[mask].mean(), 0.0)
    b = np.where(truth_mask, truth_image.astype(float) - truth_image[truth_mask].mean(), 0.0)
    shape = (a.shape[0] + b.shape[0], a.shape[1] + b.shape[1])
    cross = np.conj(np.fft.rfft2(a, shape)) * np.fft.rfft2(b, shape)
    correlation = np.fft.irfft2(cross / (np.abs(cross) + 1e-9), shape)
    row, col = np.unravel_index(int(np.argmax(correlation)), shape)
    return (row if row <= b.shape[0] else row - shape[0]), (col if col <= b.shape[1] else col - shape[1])


def spacing_errors(
    image: np.ndarray,
    mask: np.ndarray,
    truth_image: np.ndarray,
    truth_mask: np.ndarray,
    *,
    pitch_mm: float,
) -> np.ndarray:
    """Relative ridge-period error ``(B,)`` of every usable block of a print against the
    same block of the truth print (after ``register_print``), both measured alike."""
    blocks = block_figures(image, mask, pitch_mm=pitch_mm)
    rows, cols = register_print(image, mask, truth_image, truth_mask)
    usable = blocks.usable
    truth = block_figures(truth_image, truth_mask, pitch_mm=pitch_mm,
                          centres_px=blocks.centres_px[usable] + np.array([rows, cols]))
    measured = dict(zip(map(tuple, blocks.centres_px[usable] + np.array([rows, cols])), blocks.period_mm[usable]))
    expected = truth.period_mm[truth.usable]
    found = np.array([measured[tuple(c)] for c in truth.centres_px[truth.usable]])
    return found / expected - 1.0 if expected.size else np.zeros(0)


def on_truth_grid(image: np.ndarray, mask: np.ndarray, truth_shape: tuple[int, int], offset: tuple[int, int]) -> np.ndarray:
    """The print's grey levels ``(h, w)`` float64 placed on the truth print's grid at
    ``offset`` (from ``register_print``), NaN where the print has nothing."""
    placed = np.full(truth_shape, np.nan)
    rows, cols = np.nonzero(mask)
    rows_t, cols_t = rows + offset[0], cols + offset[1]
    inside = (rows_t >= 0) & (rows_t < truth_shape[0]) & (cols_t >= 0) & (cols_t < truth_shape[1])
    placed[rows_t[inside], cols_t[inside]] = image[rows[inside], cols[inside]]
    return placed


def truth_coverage(
    image: np.ndarray, mask: np.ndarray, truth_image: np.ndarray, truth_mask: np.ndarray, *, pitch_mm: float
) -> float:
    """Share of the truth print's usable blocks (coherent ridges) whose skin the print,
    laid on it by ``register_print``, shows as a usable block too (measured on the same
    block). Unlike the ratio of the two usable areas it counts no skin the truth print leaves
    out (the camera may see more of the finger) and no area a stretched print gains."""
    truth = block_figures(truth_image, truth_mask, pitch_mm=pitch_mm)
    if not truth.usable.any():
        return 0.0
    rows, cols = register_print(image, mask, truth_image, truth_mask)
    probe = block_figures(image, mask, pitch_mm=pitch_mm, centres_px=truth.centres_px[truth.usable] - np.array([rows, cols]))
    return float(probe.usable.sum() / truth.usable.sum())
