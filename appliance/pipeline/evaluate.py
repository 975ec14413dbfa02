"""Accuracy figures of a reconstruction against ground truth."""

from __future__ import annotations

import numpy as np

from appliance.pipeline import fft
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
    cover; ``mask_mean_angular_error_deg`` is the mean over the whole common mask, the
    unsolved pixels' filled normals too, so a capture that solved little cannot look good.
    Depth is judged everywhere, since every pixel has one.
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
        "mask_mean_angular_error_deg": float(angular_error_deg(normals, truth["normals"], common).mean()),
    }
    if "depth" in truth:
        error = depth_error(depth, truth["depth"], common)
        figures["depth_rms_error"] = float(np.sqrt(np.mean(error**2)))
        figures["depth_absolute_offset"] = float(np.mean(depth[common] - truth["depth"][common]))
    return figures


# A registration must overlap at least this share of the smaller of the two prints, and
# this many pixels (a few pixels correlate perfectly at many offsets by chance).
MIN_REGISTERED_OVERLAP = 0.5
MIN_REGISTERED_PIXELS = 64


def masked_correlation(
    image: np.ndarray, mask: np.ndarray, truth_image: np.ndarray, truth_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised cross-correlation of two masked grey images at every offset, and the
    overlap it is taken over (masked correlation in the Fourier domain, after Padfield,
    IEEE TIP 2012).

    Parameters
    ----------
    image, truth_image : (h, w) and (H, W), any real dtype
    mask, truth_mask : (h, w) and (H, W) bool

    Returns
    -------
    score : (R, C) float64
        At index ``(d_r, d_c)`` (negative offsets wrapped round, ``R >= h + H``,
        ``C >= w + W``), the Pearson correlation of ``image[r, c]`` with
        ``truth_image[r + d_r, c + d_c]`` over the pixels on both masks; NaN where either
        side is constant there (or nothing overlaps).
    overlap : (R, C) float64
        The number of those pixels (whole numbers).
    """
    # Each image less its mean on its mask: the correlation is the same, the sums smaller.
    a, b = (np.where(inside, values - values[inside].mean(), 0.0) if inside.any() else np.zeros(values.shape)
            for values, inside in ((image.astype(float), mask), (truth_image.astype(float), truth_mask)))
    # Long enough that no offset wraps round onto another.
    shape = (fft.next_fast_len(a.shape[0] + b.shape[0], real=True),
             fft.next_fast_len(a.shape[1] + b.shape[1], real=True))

    def spectrum(values: np.ndarray) -> np.ndarray:
        return fft.rfft2(values, shape)

    def correlate(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """``sum_r first(r) second(r + d)`` for every offset d, from their spectra."""
        return fft.irfft2(np.conj(first) * second, shape)

    in_a, in_b = spectrum(mask.astype(float)), spectrum(truth_mask.astype(float))
    values_a, values_b = spectrum(a), spectrum(b)
    overlap = np.rint(correlate(in_a, in_b))  # counts: the transforms' rounding taken off
    sum_a, sum_b = correlate(values_a, in_b), correlate(in_a, values_b)
    with np.errstate(divide="ignore", invalid="ignore"):
        covariance = correlate(values_a, values_b) - sum_a * sum_b / overlap
        variance_a = correlate(spectrum(a * a), in_b) - sum_a**2 / overlap
        variance_b = correlate(in_a, spectrum(b * b)) - sum_b**2 / overlap
        # A variance within the transforms' rounding of zero is a constant side.
        constant = ((variance_a <= 1e-9 * overlap * float(np.abs(a).max()) ** 2)
                    | (variance_b <= 1e-9 * overlap * float(np.abs(b).max()) ** 2))
        score = np.where(constant, np.nan, covariance / np.sqrt(np.abs(variance_a * variance_b)))
    return score, overlap


def register_print(
    image: np.ndarray, mask: np.ndarray, truth_image: np.ndarray, truth_mask: np.ndarray
) -> tuple[int, int]:
    """Translation ``(rows, cols)`` that lays a print ``image`` (h, w) on its truth print
    ``truth_image`` (H, W), grey levels on ``mask`` and ``truth_mask``.

    Print pixel ``(r, c)`` shows the skin of truth pixel ``(r + rows, c + cols)``: the
    offset of highest ``masked_correlation`` among those whose overlap is at least
    ``MIN_REGISTERED_OVERLAP`` of the smaller mask. Ridges repeat, so offsets a ridge
    period apart correlate almost as well; the minutiae and curvature of the whole overlap
    tell them apart once each offset's figure is normalised by its own overlap. Phase
    correlation cannot be trusted with this: it weighs every frequency alike, the
    outline's and the fade's too, and a print that shows more skin than its truth print
    differs from it most there.

    Raises ``ValueError`` when no offset overlaps enough of the two masks (at least
    ``MIN_REGISTERED_PIXELS``) with grey levels that vary on both.
    """
    score, overlap = masked_correlation(image, mask, truth_image, truth_mask)
    smaller = min(int(np.count_nonzero(mask)), int(np.count_nonzero(truth_mask)))
    score[~(overlap >= max(MIN_REGISTERED_OVERLAP * smaller, MIN_REGISTERED_PIXELS))] = np.nan
    if np.isnan(score).all():
        raise ValueError("no offset lays the print on its truth print: a mask is empty, or its grey levels "
                         "are constant wherever enough of the two overlap")
    row, col = np.unravel_index(int(np.nanargmax(score)), score.shape)
    return (int(row if row < truth_image.shape[0] else row - score.shape[0]),
            int(col if col < truth_image.shape[1] else col - score.shape[1]))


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
    return block_spacing_errors(image, mask, truth_image, truth_mask, pitch_mm=pitch_mm)[0]


def block_spacing_errors(
    image: np.ndarray,
    mask: np.ndarray,
    truth_image: np.ndarray,
    truth_mask: np.ndarray,
    *,
    pitch_mm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``spacing_errors`` ``(B,)`` and the centre ``(B, 2)`` (row, column; print pixels) of
    the block each was measured on: where on the finger a print's spacing goes wrong."""
    blocks = block_figures(image, mask, pitch_mm=pitch_mm)
    offset = np.array(register_print(image, mask, truth_image, truth_mask))
    usable = blocks.usable
    truth = block_figures(truth_image, truth_mask, pitch_mm=pitch_mm, centres_px=blocks.centres_px[usable] + offset)
    measured = dict(zip(map(tuple, blocks.centres_px[usable] + offset), blocks.period_mm[usable]))
    expected = truth.period_mm[truth.usable]
    centres = truth.centres_px[truth.usable]
    if not expected.size:
        return np.zeros(0), np.zeros((0, 2), int)
    found = np.array([measured[tuple(c)] for c in centres])
    return found / expected - 1.0, centres - offset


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
