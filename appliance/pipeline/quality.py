"""Quality figures of a ridge image: ridge spacing, contrast, orientation coherence.

Measured in square blocks of the 500 ppi print. A block is usable when it lies on the
finger and its ridges run one way (orientation coherence above a threshold); the
figures summarise the usable blocks.
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from appliance.pipeline import fft, parallel


@dataclasses.dataclass(frozen=True)
class BlockFigures:
    """Per-block measurements; every array is ``(B,)`` over the blocks on the finger.

    centres_px : (B, 2) int, row and column of each block's centre.
    period_mm : ridge period from the block's spectral peak.
    coherence : orientation coherence in [0, 1] from the structure tensor.
    contrast : (P75 - P25) / (P75 + P25) of the block's grey levels.
    usable : coherence at or above the threshold.
    """

    centres_px: np.ndarray
    period_mm: np.ndarray
    coherence: np.ndarray
    contrast: np.ndarray
    usable: np.ndarray


# Blocks whose spectra are taken in one batched transform (bounds the batch's memory).
SPECTRUM_BATCH = 32
# Blocks are zero-padded this many times over for their spectra. A block's period (the
# spectrum's mean radius near its peak, ``_peak_radii``) moves by up to 0.25 % between two-,
# four- and eightfold padding (under 0.01 % median): per-block figures are read fourfold;
# the print's summary (``print_quality``, a median over blocks) twofold, four times cheaper.
ZERO_PADDING = 4
SUMMARY_ZERO_PADDING = 2
# The ridges' frequency is the spectrum's mean within this factor of its peak's: wide
# enough for both lobes of a peak split by a minutia, short of the second harmonic.
PEAK_SPREAD = 1.5


def block_figures(
    image: np.ndarray,
    mask: np.ndarray,
    *,
    pitch_mm: float,
    block_px: int = 64,
    min_coherence: float = 0.5,
    min_coverage: float = 0.95,
    centres_px: np.ndarray | None = None,
    zero_padding: int = ZERO_PADDING,
) -> BlockFigures:
    """Measure every ``block_px`` square block (half-overlapping) that lies on the finger,
    or the blocks centred on ``centres_px`` ``(B, 2)`` (rows, columns) that do.

    The ridge period comes from the block's Hann-windowed power spectrum, zero-padded
    ``zero_padding`` times, near its peak (``_peak_radii``), read to a small fraction of a bin.
    """
    grey = image.astype(np.float32)
    if centres_px is None:
        step = block_px // 2
        tops, lefts = np.meshgrid(np.arange(0, image.shape[0] - block_px + 1, step),
                                  np.arange(0, image.shape[1] - block_px + 1, step), indexing="ij")
        corners = np.stack([tops.ravel(), lefts.ravel()], axis=1)
    else:
        corners = np.asarray(centres_px, dtype=int).reshape(-1, 2) - block_px // 2
    inside = ((corners >= 0).all(axis=1) & (corners[:, 0] + block_px <= image.shape[0])
              & (corners[:, 1] + block_px <= image.shape[1]))
    corners = corners[inside]
    tops, lefts = corners[:, 0], corners[:, 1]
    on_mask = _block_sums(cv2.integral(mask.astype(np.uint8)), tops, lefts, block_px)
    tops, lefts = tops[on_mask >= min_coverage * block_px**2], lefts[on_mask >= min_coverage * block_px**2]
    offsets = np.arange(block_px)
    take = np.s_[(tops[:, None] + offsets)[:, :, None], (lefts[:, None] + offsets)[:, None, :]]
    blocks = grey[take]  # (B, block_px, block_px)

    def coherences() -> np.ndarray:
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
        # The structure tensor's sums over each block, from integral images of the whole
        # image (the blocks overlap: fewer products than block by block).
        sums = cv2.integral(cv2.merge([gx * gx, gy * gy, gx * gy]), sdepth=cv2.CV_64F)
        jxx, jyy, jxy = (_block_sums(sums[..., k], tops, lefts, block_px) for k in range(3))
        return np.hypot(jxx - jyy, 2 * jxy) / np.maximum(jxx + jyy, 1e-12)

    # Independent of each other: at once. The grey levels are sorted as they are (an 8-bit
    # print's sort faster than their float copies).
    coherence, (low, high) = parallel.together(coherences, lambda: _quartiles(image[take].reshape(len(blocks), -1)))
    return BlockFigures(
        centres_px=np.stack([tops, lefts], axis=1).reshape(-1, 2) + block_px // 2,
        period_mm=pitch_mm / _peak_radii(blocks, block_px, zero_padding),
        coherence=coherence,
        contrast=(high - low) / np.maximum(high + low, 1e-12),
        usable=coherence >= min_coherence,
    )


def _block_sums(integral: np.ndarray, tops: np.ndarray, lefts: np.ndarray, block_px: int) -> np.ndarray:
    """Sums ``(B,)`` over the ``block_px`` square blocks at ``tops``, ``lefts`` of the image
    whose integral image (``cv2.integral``'s, one larger each way) this is."""
    bottoms, rights = tops + block_px, lefts + block_px
    return integral[bottoms, rights] - integral[tops, rights] - integral[bottoms, lefts] + integral[tops, lefts]


def _quartiles(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and third quartiles of each row of ``values`` (B, n), as ``np.percentile``
    with linear interpolation, from one partial sort."""
    places = np.array([0.25, 0.75]) * (values.shape[1] - 1)
    below = np.floor(places).astype(int)
    above = np.minimum(below + 1, values.shape[1] - 1)
    ordered = np.partition(values, np.unique(np.concatenate([below, above])), axis=1).astype(np.float64)
    low, high = (ordered[:, b] + (p - b) * (ordered[:, a] - ordered[:, b]) for b, a, p in zip(below, above, places))
    return low, high


def _peak_radii(blocks: np.ndarray, block_px: int, zero_padding: int) -> np.ndarray:
    """Radial frequency (cycles a pixel) of each block's ridges ``(B,)``: the power-weighted
    mean radius of its spectrum within ``PEAK_SPREAD`` of the peak's.

    The mean, not the peak: a ridge ending or fork in a block shifts the ridges' phase on
    one side of it, which splits the spectral peak into two lobes about a bin apart, one
    each side of the ridges' frequency; the highest of them (even refined by a parabola)
    is up to half a bin off, 5-12 % at ridge periods of 8-10 pixels in 64-pixel blocks,
    and which lobe wins flips between two prints of the same skin. Their mean stays on
    the ridges' frequency, and moves smoothly with it.
    """
    band = _SpectrumBand.of(block_px, zero_padding)
    window = np.outer(np.hanning(block_px), np.hanning(block_px)).astype(np.float32)
    radii = np.ones(len(blocks))

    def measure(start: int) -> None:
        batch = blocks[start : start + SPECTRUM_BATCH]
        centred = (batch - batch.mean(axis=(1, 2), keepdims=True)) * window
        # The zero-padded 2-D transform in two passes: along rows, then down the kept columns
        # (on this batch's thread: the batches share out the cores).
        along_rows = fft.rfft(centred, n=band.padded, axis=2, workers=1)[:, :, : band.columns]
        transform = fft.fft(along_rows, n=band.padded, axis=1, workers=1).reshape(len(batch), -1)[:, band.places]
        spectrum = transform.real**2 + transform.imag**2  # on the band's frequencies, by radius
        peak = band.radius[np.argmax(spectrum, axis=1)]
        # Within the spread of the peak is a run of the band's frequencies in order of radius:
        # its power and power-weighted radius are sums over that run.
        first = np.searchsorted(band.radius, peak / PEAK_SPREAD, side="right")
        stop = np.searchsorted(band.radius, peak * PEAK_SPREAD, side="left")
        runs = (np.stack([first, stop], axis=1) + np.arange(len(batch))[:, None] * spectrum.shape[1]).ravel()
        if runs[-1] == spectrum.size:  # the last run ends with the band: reduceat's last sum runs to the end
            runs = runs[:-1]
        power = spectrum * band.weight
        total, moment = (np.add.reduceat(values.ravel(), runs, dtype=np.float64)[::2]
                         for values in (power, power * band.radius))
        # A block without power in the band (a flat one) has no ridges to measure.
        radii[start : start + len(batch)] = np.where(total > 0, moment / np.maximum(total, 1e-30), 1.0)

    parallel.map_pieces(measure, range(0, len(blocks), SPECTRUM_BATCH))
    return radii


@dataclasses.dataclass(frozen=True)
class _SpectrumBand:
    """The frequencies of a block's zero-padded half-spectrum that can be ridges, in order
    of their radius.

    Ridges closer than 3 pixels or further than a quarter of the block are not ridges:
    only the columns of the half-spectrum below a third of a cycle a pixel are transformed
    (``columns`` of them, each ``padded`` long: a block zero-padded ``zero_padding`` times), and of
    those only the frequencies between those radii are kept (``places``, flat indices).
    ``weight`` is 1/2 on the first column, whose frequencies the half-spectrum holds with
    their opposites, else 1.
    """

    padded: int
    columns: int
    places: np.ndarray
    radius: np.ndarray
    weight: np.ndarray

    @classmethod
    @functools.cache
    def of(cls, block_px: int, zero_padding: int) -> _SpectrumBand:
        padded = block_px * zero_padding
        f_rows = np.fft.fftfreq(padded)
        f_cols = np.fft.rfftfreq(padded)[: int(np.count_nonzero(np.fft.rfftfreq(padded) < 1.0 / 3.0))]
        radius = np.hypot(f_rows[:, None], f_cols[None, :]).ravel()
        places = np.flatnonzero((radius > 4.0 / block_px) & (radius < 1.0 / 3.0))
        places = places[np.argsort(radius[places], kind="stable")]
        weight = np.where(places % len(f_cols) == 0, np.float32(0.5), np.float32(1.0))
        return cls(padded=padded, columns=len(f_cols), places=places, radius=radius[places], weight=weight)


def print_quality(image: np.ndarray, mask: np.ndarray, *, pitch_mm: float) -> dict[str, float]:
    """JSON-ready summary: median ridge period, contrast, coherence, usable area (mm^2)."""
    blocks = block_figures(image, mask, pitch_mm=pitch_mm, zero_padding=SUMMARY_ZERO_PADDING)
    usable = blocks.usable
    block_area_mm2 = (32 * pitch_mm) ** 2  # half-overlapping 64 px blocks tile at 32 px
    if not usable.any():
        return {"usable_blocks": 0, "usable_area_mm2": 0.0}
    return {
        "usable_blocks": int(usable.sum()),
        "usable_area_mm2": float(usable.sum() * block_area_mm2),
        "finger_area_mm2": float(mask.sum() * pitch_mm**2),
        "ridge_period_mm": float(np.median(blocks.period_mm[usable])),
        "ridge_valley_contrast": float(np.median(blocks.contrast[usable])),
        "orientation_coherence": float(np.median(blocks.coherence[usable])),
    }
