"""Accuracy figures of a reconstruction against ground truth."""

from __future__ import annotations

import numpy as np


def angular_error_deg(normals: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Angle between estimated and true normals on ``mask``, degrees, ``(M,)`` float64."""
    cosine = np.einsum("mc,mc->m", normals[mask].astype(float), truth[mask].astype(float))
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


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
