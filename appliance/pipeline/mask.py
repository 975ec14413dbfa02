"""Finger segmentation from the frames alone."""

from __future__ import annotations

import cv2
import numpy as np

from appliance.errors import FingerNotDetected


def largest_part(mask: np.ndarray, *, connectivity: int) -> np.ndarray:
    """The largest ``connectivity``-connected (4 or 8) part of ``mask`` ``(H, W)``, bool;
    all False if ``mask`` is."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=connectivity)
    if count <= 1:
        return np.zeros(mask.shape, dtype=bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of ``mask`` with its holes filled, ``(H, W)`` bool."""
    return filled(largest_part(mask, connectivity=4).astype(np.uint8)) > 0


def filled(region: np.ndarray) -> np.ndarray:
    """``region`` ``(H, W)`` uint8 (nonzero inside) with its holes filled, uint8 0/255.

    Holes are background that does not reach the border: flood the background from a
    one-pixel frame around the image (it joins every piece that touches the border), and
    what stays unflooded is the region or a hole in it. One pass, no labelling.
    """
    framed = cv2.copyMakeBorder(region, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    cv2.floodFill(framed, None, (0, 0), _FLOODED, flags=4)
    return cv2.compare(framed[1:-1, 1:-1], _FLOODED, cv2.CMP_NE)


def flooded_from(region: np.ndarray, seed: tuple[int, int]) -> np.ndarray:
    """The 4-connected part of ``region`` ``(H, W)`` uint8 0/255 that holds ``seed``
    ``(x, y)``, uint8 0/255; ``region`` is overwritten."""
    cv2.floodFill(region, None, seed, _FLOODED, flags=4)
    return cv2.compare(region, _FLOODED, cv2.CMP_EQ)


_FLOODED = 128  # regions are 255, the background 0 until flooded
# A region smaller than this share of the image is not a finger.
MIN_FINGER_AREA_FRACTION = 0.02


def deepest_point(region: np.ndarray, *, step: int = 4) -> tuple[tuple[int, int], float]:
    """The point of ``region`` ``(H, W)`` uint8 furthest from its edge, ``(x, y)``, and
    that distance in pixels: the centre and radius of the largest disc inside it, the
    finger's half-width whichever way it lies. Measured on every ``step``-th row and column
    (a sixteenth of the pixels), which is exact to ``step`` pixels; the image's border
    does not count as an edge (a finger runs out of the frame)."""
    coarse = np.ascontiguousarray(region[::step, ::step])
    if coarse.all():
        # No background (a given mask of the whole frame): no edge to measure from, and the
        # largest disc is the frame's own.
        return (region.shape[1] // 2, region.shape[0] // 2), min(region.shape) / 2
    _, radius, _, (x, y) = cv2.minMaxLoc(cv2.distanceTransform(coarse, cv2.DIST_L2, 3))
    if radius <= 0:
        raise FingerNotDetected("no finger detected: nothing stands out from the background")
    return (x * step, y * step), step * radius


def without_rim(region: np.ndarray, rim_fraction: float, *, rim_px: int | None = None, least_px: int = 0) -> np.ndarray:
    """``region`` ``(H, W)`` uint8 0/255 eroded by a rim of ``rim_px`` pixels, by default
    ``rim_fraction`` of its half-width (its largest inscribed radius, ``deepest_point``),
    rounded, and at least ``least_px``: uint8 0/255, the 4-connected part around the
    deepest point (an erosion, or an opening before it, may cut off slivers; the part has no
    holes that ``region`` lacks, since what the erosion removes touches the background).
    ``FingerNotDetected`` if ``region`` is empty.
    """
    seed, half_width = deepest_point(region)
    rim_px = max(least_px, round(rim_fraction * half_width)) if rim_px is None else rim_px
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rim_px + 1, 2 * rim_px + 1))
    inner = cv2.erode(region, kernel) if rim_px > 0 else region.copy()
    if not inner[seed[1], seed[0]]:
        # The seed, found on a coarse grid, lies in a hole the erosion widened (a given
        # mask's): the largest part instead, which a flood from there would have missed.
        return largest_part(inner, connectivity=4).astype(np.uint8) * np.uint8(255)
    return flooded_from(inner, seed)


def percentile(values: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` (linear interpolation, in double precision) from one
    partial sort: numpy's own sorts about both neighbouring ranks at once, four times
    slower at 1.3 MP."""
    flat = values.ravel()
    position = q / 100.0 * (flat.size - 1)
    below = int(np.floor(position))
    ordered = np.partition(flat, below)[below:]
    low = float(ordered[0])
    high = float(ordered[1:].min()) if ordered.size > 1 else low
    return low + (high - low) * (position - below)


def class_levels(histogram: np.ndarray, threshold: float) -> tuple[float, float]:
    """Median grey levels at and below ``threshold`` and above it, of a 256-bin ``histogram``."""
    cumulative = np.cumsum(histogram)
    below = cumulative[int(threshold)]
    middle = below + (cumulative[-1] - below) / 2.0
    return float(np.searchsorted(cumulative, below / 2.0)), float(np.searchsorted(cumulative, middle))


def segment_finger(
    brightest: np.ndarray,
    *,
    rim_px: int | None = None,
    weak_fraction: float = 0.2,
    rim_fraction: float = 0.002,
    min_area_fraction: float = MIN_FINGER_AREA_FRACTION,
) -> np.ndarray:
    """Finger mask from the brightest of the ambient-subtracted frames at every pixel.

    The brightest value over the LEDs separates skin from background: every skin pixel
    faces some LED closely, the background is darker, further away and shadowed by the
    finger. Otsu's threshold on it finds the finger's confident core, but skin sloping
    60-80° and skin of low albedo fall below that threshold though they are far brighter
    than the background. So the mask grows from the core (from its deepest point) into
    every joined pixel brighter than the background by ``weak_fraction`` of the skin's
    contrast (hysteresis), fills its holes, opens away one-pixel spurs (they slow
    integration and carry no ridge) and is eroded by a thin rim (``without_rim``). Skin
    that fewer than three LEDs light stays in the mask: the solve marks it unsolved, and
    the verdict counts it.

    The rim is the skin blurred with the background past the silhouette. The hysteresis
    already stops 1-3 pixels inside the true silhouette, where the skin slopes 75-84°, so
    the rim eroded is thin: ``rim_fraction`` of the finger's half-width (none at 0.3 MP,
    one pixel at 1.3 MP) unless ``rim_px`` fixes it. Every pixel more costs the print the
    skin it shows, 0.12 mm at 80° at 1.3 MP, 0.23 at 0.3 MP: eroding 0.05 mm of 7.5 mm cut the
    print's side bands off, so that it covered 0.83 of its truth print's ridges. The
    steep skin's normals are several degrees off; the integration does not weigh them
    (``reconstruct.STEEP_RIM_FRACTION``).

    Parameters
    ----------
    brightest : (H, W) float
        The largest value over the frames, ambient subtracted (any scale).
    rim_px : int, optional
        Erosion away from the silhouette, pixels; by default from the finger's size.
    weak_fraction : float
        The mask takes the pixels joined to the core that are above ``background +
        weak_fraction * (skin - background)``, from the median levels of the two Otsu classes.
    rim_fraction : float
        Rim width as a fraction of the finger's half-width (its largest inscribed radius).
    min_area_fraction : float
        A region smaller than this fraction of the image is not a finger.

    Returns
    -------
    (H, W) bool

    Raises
    ------
    FingerNotDetected
        When nothing bright enough and large enough is in view.
    """
    brightness = np.asarray(brightest, dtype=np.float32)
    if brightness.ndim != 2:
        raise ValueError(f"segment_finger takes one (H, W) image of the brightest values, not {brightness.shape}")
    top = percentile(brightness[::2, ::2], 99.5)  # a quarter of the pixels fixes the scale
    if top <= 0:
        raise FingerNotDetected("the frames are dark: no finger in view")
    scaled = cv2.convertScaleAbs(brightness, alpha=255.0 / top)  # rounded, saturating at 255
    histogram = cv2.calcHist([scaled], [0], None, [256], [0, 256]).ravel()
    threshold, core = cv2.threshold(scaled, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    background, skin = class_levels(histogram, threshold)
    core_seed, _ = deepest_point(core)
    # Never above Otsu's threshold: the core must lie inside the grown region.
    weak = min(threshold, background + weak_fraction * (skin - background))
    region = filled(flooded_from(cv2.compare(scaled, weak, cv2.CMP_GT), core_seed))
    region = cv2.morphologyEx(region, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    mask = without_rim(region, rim_fraction, rim_px=rim_px) > 0
    if np.count_nonzero(mask) < min_area_fraction * mask.size:
        raise FingerNotDetected(
            f"no finger detected: the brightest region covers {100 * mask.mean():.1f} % of the image"
        )
    return mask
