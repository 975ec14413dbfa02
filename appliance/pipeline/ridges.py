"""Friction ridges recovered in the surface's own geometry, as a contact print shows them.

Ridges are tens of micrometres of relief on the skin, about half a millimetre apart along
it. On the finger's steep sides the camera sees them compressed by the slope, so a fixed
band-pass in the image plane loses them there. Here the measured normals are first
resampled onto the skin laid flat (``unroll.PrintGeometry``), where ridges have their
true spacing everywhere; each normal's tilt against the smoothed normal, in the skin's
own tangent directions, is the slope of the relief; integrating those slopes in the
Fourier domain through a band-pass at the ridges' spatial frequencies gives the relief,
which is normalised locally and drawn dark on white. Skin the camera cannot resolve (a
projected ridge period below ``MIN_PROJECTED_PERIOD_PX``) is left out of the print.
"""

from __future__ import annotations

import cv2
import numpy as np

from appliance.pipeline import fft, parallel

PPI_500_MM = 25.4 / 500.0

# Ridge periods on the skin: nominal (for what the camera must resolve) and the band kept.
NOMINAL_RIDGE_PERIOD_MM = 0.45
RIDGE_BAND_MM = (0.33, 0.85)
# Below this many pixels a ridge period cannot be recovered (Nyquist is 2).
MIN_PROJECTED_PERIOD_PX = 2.5
# Slopes are detrended over this scale, about a ridge period.
SLOPE_DETREND_MM = 0.5
# Friction ridges tilt the skin by some 15-20 degrees; a measured tilt past 45 degrees is
# the shape (or a bad normal) and would swamp the ridges around it.
MAX_RELIEF_SLOPE = 1.0
# Contrast is normalised over this window, as a contact print's ridges are all alike dark.
CONTRAST_WINDOW_MM = 1.0
# Relief over its local RMS is squashed by tanh(gain * x): near-sinusoidal ridges, dark to their ends.
CONTRAST_GAIN = 0.7
# Where the usable skin ends the print fades to white over this much skin, as a rolled
# contact print does where the skin leaves the platen: a hard cut along the steep sides'
# ragged edge is read by a minutiae extractor as a row of ridge endings.
EDGE_FADE_MM = 1.0


# Past this sigma a blur runs on a decimated image: the result is smooth at the scale of
# the decimation, and the cost falls by the square of the factor.
DIRECT_BLUR_MAX_SIGMA_PX = 6.0


def gaussian_blur(image: np.ndarray, sigma_px: float, sigma_rows_px: float | None = None, *,
                  border: int = cv2.BORDER_REFLECT_101) -> np.ndarray:
    """Gaussian blur ``(H, W)`` float32, ``sigma_px`` along rows and ``sigma_rows_px``
    (default the same) down the columns, beyond the image as ``border`` says; wide kernels
    are applied at a coarser scale."""
    image = image.astype(np.float32)
    sigma_rows_px = sigma_px if sigma_rows_px is None else sigma_rows_px
    if max(sigma_px, sigma_rows_px) <= DIRECT_BLUR_MAX_SIGMA_PX:
        return cv2.GaussianBlur(image, (0, 0), sigma_px, sigmaY=sigma_rows_px, borderType=border)
    across, down = max(1, int(sigma_px // 3)), max(1, int(sigma_rows_px // 3))
    rows, cols = image.shape
    small = cv2.resize(image, (max(1, cols // across), max(1, rows // down)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma_px / across, sigmaY=sigma_rows_px / down, borderType=border)
    return cv2.resize(small, (cols, rows), interpolation=cv2.INTER_LINEAR)


def masked_blur(image: np.ndarray, mask: np.ndarray, sigma_px: float, sigma_rows_px: float | None = None, *,
                border: int = cv2.BORDER_REFLECT_101) -> np.ndarray:
    """Gaussian blur of ``image`` using only pixels in ``mask`` (normalised convolution);
    sigmas and ``border`` as ``gaussian_blur``'s (``cv2.BORDER_CONSTANT``: nothing beyond
    the image counts, for an image cut out of a larger one)."""
    values = np.where(mask, image, 0.0)
    blurred = gaussian_blur(values, sigma_px, sigma_rows_px, border=border)
    norm = gaussian_blur(mask.astype(np.float32), sigma_px, sigma_rows_px, border=border)
    return np.where(norm > 1e-6, blurred / np.maximum(norm, 1e-6), 0.0)


def relief_slopes(
    normals: np.ndarray, positions_mm: np.ndarray, mask: np.ndarray, *, pitch_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """Slopes of the ridge relief along the skin grid's columns and rows.

    Parameters
    ----------
    normals : (h, w, 3) float32
        Measured unit normals resampled onto a flat skin grid.
    positions_mm : (h, w, 3) float32
        The smooth (ridge-free) surface's point at each grid pixel: its tangents follow the
        grid, and their cross product is the normal the ridges tilt away from.
    mask : (h, w) bool
    pitch_mm : float
        Grid spacing on the skin.

    Returns
    -------
    along_cols, along_rows : (h, w) float32
        d(relief)/d(distance along the skin), dimensionless, in the direction of increasing
        column and of increasing row, less their local mean over ``SLOPE_DETREND_MM`` (ridge
        slopes average out over a ridge; what does not is the smooth shape's mismatch, worst
        at the finger's edges); 0 off the mask.
    """
    # Component by component, as (h, w) float32 planes.
    normal = [normals[..., k].astype(np.float32) for k in range(3)]
    point = [positions_mm[..., k].astype(np.float32) for k in range(3)]
    along_cols = [np.gradient(c, axis=1) for c in point]
    along_rows = [np.gradient(c, axis=0) for c in point]
    # The smooth surface's normal, towards the camera: perpendicular to both tangents, so
    # they need no projection onto its tangent plane.
    smooth = [along_rows[1] * along_cols[2] - along_rows[2] * along_cols[1],
              along_rows[2] * along_cols[0] - along_rows[0] * along_cols[2],
              along_rows[0] * along_cols[1] - along_rows[1] * along_cols[0]]
    length = np.maximum(vector_length(smooth), np.float32(1e-12))
    length *= np.where(smooth[2] < 0, np.float32(-1), np.float32(1))
    height = np.maximum(_dot(normal, smooth) / length, np.float32(1e-3))

    def slope_along(tangent: list[np.ndarray]) -> np.ndarray:
        slope = -_dot(normal, tangent) / (np.maximum(vector_length(tangent), np.float32(1e-12)) * height)
        slope = np.where(mask, np.clip(slope, -MAX_RELIEF_SLOPE, MAX_RELIEF_SLOPE), np.float32(0.0))
        slope -= masked_blur(slope, mask, SLOPE_DETREND_MM / pitch_mm)
        return np.where(mask, slope, np.float32(0.0)).astype(np.float32)

    # The two directions' slopes are independent: on the pipeline's threads.
    slopes = parallel.map_pieces(slope_along, [along_cols, along_rows])
    return slopes[0], slopes[1]


def _dot(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def vector_length(a: list[np.ndarray]) -> np.ndarray:
    """Length of vectors given as their three components (arrays of one shape)."""
    return np.sqrt(_dot(a, a))


def integrate_band(
    along_cols: np.ndarray, along_rows: np.ndarray, *, pitch_mm: float, band_mm: tuple[float, float]
) -> np.ndarray:
    """The relief ``(h, w)`` float32 (mm) whose slopes these are, kept within a band of
    periods ``band_mm`` (shortest, longest): a Fourier-domain (Frankot-Chellappa)
    integration with a smooth band-pass."""
    rows, cols = along_cols.shape
    margin = int(np.ceil(2 * band_mm[1] / pitch_mm))
    padded = (fft.next_fast_len(rows + margin), fft.next_fast_len(cols + margin, real=True))
    k_row = (2 * np.pi * fft.fftfreq(padded[0], d=pitch_mm)[:, None]).astype(np.float32)
    k_col = (2 * np.pi * fft.rfftfreq(padded[1], d=pitch_mm)[None, :]).astype(np.float32)
    k_sq = k_row**2 + k_col**2
    k_sq[0, 0] = 1.0
    # Both slopes in one batched transform, as float32.
    workers = parallel.thread_count()
    spectra = fft.rfft2(np.stack([along_cols, along_rows]).astype(np.float32), s=padded, workers=workers)
    transfer = -1j * _band(np.sqrt(k_sq) / np.float32(2 * np.pi), band_mm) / k_sq
    relief = fft.irfft2((spectra[0] * k_col + spectra[1] * k_row) * transfer, s=padded, workers=workers)
    return relief[:rows, :cols].astype(np.float32)


def _band(frequency: np.ndarray, band_mm: tuple[float, float]) -> np.ndarray:
    """Smooth band-pass in cycles/mm: 1 between 1/longest and 1/shortest period, raised-
    cosine shoulders in log frequency, an octave wide below and half an octave above (what
    lies above is mostly noise, and noise is what a WSQ coder spends its bits on)."""
    low, high = 1.0 / band_mm[1], 1.0 / band_mm[0]
    octaves_below = np.log2(np.maximum(low / np.maximum(frequency, 1e-9), 1.0))
    octaves_above = np.log2(np.maximum(frequency / high, 1.0)) / 0.5
    shoulder = np.clip(np.maximum(octaves_below, octaves_above), 0.0, 1.0)
    return 0.5 + 0.5 * np.cos(np.pi * shoulder)


def dominant_period_px(normals: np.ndarray, mask: np.ndarray) -> float:
    """The ridges' period in image pixels, from the peak of the normals' power spectrum:
    what sets the scale of ridge processing when the pixel size is unknown.

    ``normals`` is ``(H, W, 3)`` (NaN off ``mask``). Their tilt less its local mean (over 8
    pixels) leaves the ridges; periods between 3 pixels and an eighth of the image count.
    """
    rows, cols = mask.shape
    power = np.zeros((rows, cols // 2 + 1))
    for component in (0, 1):
        values = np.where(mask, np.nan_to_num(normals[..., component]), 0.0).astype(np.float32)
        detail = np.where(mask, values - masked_blur(values, mask, 8.0), 0.0)
        power += np.abs(np.fft.rfft2(detail)) ** 2
    radius = np.hypot(np.fft.fftfreq(rows)[:, None], np.fft.rfftfreq(cols)[None, :])
    power = np.where((radius > 8.0 / min(rows, cols)) & (radius < 1.0 / 3.0), power, 0.0)
    row, col = np.unravel_index(int(np.argmax(power)), power.shape)
    return 1.0 / max(float(radius[row, col]), 1e-9)


def contact_print(relief: np.ndarray, usable: np.ndarray, *, pitch_mm: float) -> np.ndarray:
    """8-bit print ``(h, w)`` uint8: ridges dark on white, contrast normalised over
    ``CONTRAST_WINDOW_MM`` so that every ridge is as dark as on a contact print, fading to
    white over the last ``EDGE_FADE_MM`` of ``usable``; 255 off ``usable``."""
    local_rms = np.sqrt(masked_blur(relief.astype(np.float32) ** 2, usable, CONTRAST_WINDOW_MM / pitch_mm))
    normalised = np.tanh(CONTRAST_GAIN * relief / np.maximum(local_rms, 1e-12))
    fade = edge_fade(usable, pitch_mm=pitch_mm)
    return np.where(usable, np.clip(255.0 - fade * (127.0 + 100.0 * normalised), 0, 255), 255).astype(np.uint8)


def edge_fade(usable: np.ndarray, *, pitch_mm: float, fade_mm: float = EDGE_FADE_MM) -> np.ndarray:
    """``(h, w)`` float32 weight of the ridges: 0 at the edge of ``usable`` (and off it) rising
    to 1 at ``fade_mm`` inside, smooth at both ends, as a rolled contact print's edge fades."""
    inside_mm = cv2.distanceTransform(np.pad(usable, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] * pitch_mm
    fade = np.clip(inside_mm / fade_mm, 0.0, 1.0)
    return fade * fade * (3.0 - 2.0 * fade)
