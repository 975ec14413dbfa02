"""Frames to mask, normals, albedo, depth, confidence and ridge images.

``reconstruct`` is the whole pipeline as one pure function: raw frames and lights in,
arrays out, with per-stage timings.

Near lights give every pixel its own light directions and falloff, which depend on the
depth being reconstructed. The alternation of solve and integration runs on a coarse
grid (about 0.16 mm), where it is cheap and where the smooth finger shape that decides
the lighting is already resolved; one full-resolution solve with the upsampled coarse
depth, and one full-resolution integration, follow.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from appliance.camera_frame import pixel_grid_mm
from appliance.errors import BadInput, FingerNotDetected
from appliance.pipeline import parallel, register, specular_lobe
from appliance.pipeline.flat_field import flat_field
from appliance.pipeline.integrate import bounding_box, gradients_from_normals, integrate_normals
from appliance.pipeline.lambertian import PixelSolution, RejectionSettings, predicted_values, solve_lambertian
from appliance.pipeline.lights import LightSet, check_not_degenerate
from appliance.pipeline.mask import MIN_FINGER_AREA_FRACTION, segment_finger, without_rim
from appliance.pipeline.quality import print_quality
from appliance.pipeline.ridges import PPI_500_MM, masked_blur
from appliance.pipeline.unroll import rolled_print

COARSE_PITCH_MM = 0.16
# The integration weighs the gradients of the mask less this band (a share of the finger's
# half-width: one pixel at 0.3 MP, two at 1.3 MP), the skin sloping past about 80°, and
# carries the depth out to it. Weighed, its noisy gradients raised the depth error on the
# skin under 60° by a third on matte skin (11.0 -> 14.6 um at 0.3 MP, 12.9 -> 17.5 um at 1.3 MP).
STEEP_RIM_FRACTION = 0.005


@dataclasses.dataclass(frozen=True)
class ReconstructionSettings:
    """Options of the pipeline (see ``PipelineConfig`` for their meaning and units)."""

    shadow_fraction: float = 0.06
    saturation_fraction: float = 0.98
    specular_rejection: bool = True
    specular_cone_deg: float = 20.0
    specular_lobe: bool = True
    near_light_iterations: int = 3
    nominal_height_mm: float = 0.0
    depth_anchor: str = "residual"
    integration: str = "dct-pcg"
    threads: int = 0
    register_frames: bool = True

    def rejection(self) -> RejectionSettings:
        return RejectionSettings(
            shadow_fraction=self.shadow_fraction,
            specular_rejection=self.specular_rejection,
            specular_cone_deg=self.specular_cone_deg,
        )


@dataclasses.dataclass
class Reconstruction:
    """Pipeline output; every float map is NaN off the mask.

    mask (H, W) bool; normals (H, W, 3) float32; albedo, depth, confidence (H, W) float32;
    lights_used (H, W) uint8; ridges (H, W) uint8; fingerprint (h, w) uint8 at 500 ppi.
    Depth is in mm with a pixel pitch, else in pixels.
    """

    mask: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    depth: np.ndarray
    confidence: np.ndarray
    lights_used: np.ndarray
    ridges: np.ndarray
    fingerprint: np.ndarray | None
    timings_s: dict[str, float]
    figures: dict[str, Any]


# Read noise of a typical sensor in raw units; shot noise comes on top of it.
READ_NOISE_DN = 2.0


def ambient_noise_dn(ambient: np.ndarray | float) -> np.ndarray:
    """Standard deviation (raw units) of a frame at the ambient level: shot and read noise."""
    return np.sqrt(np.abs(ambient) + READ_NOISE_DN**2)


def check_frames(frames: np.ndarray, ambient: np.ndarray | None, saturation_level: float) -> None:
    """Reject stacks that cannot be reconstructed, naming the frame at fault (1-based)."""
    if frames.ndim != 3:
        raise BadInput(f"frames must be a (K, H, W) stack, got shape {frames.shape}")
    if ambient is not None and ambient.shape != frames.shape[1:]:
        raise BadInput(f"ambient frame is {ambient.shape}, LED frames are {frames.shape[1:]}")
    # Every fourth row and column: these are whole-frame verdicts, and a sixteenth of the
    # pixels decides them as well as all of them.
    floor = ambient[::4, ::4] if ambient is not None else 0.0
    # Lit means clearly above the ambient's shot and read noise, not just above it.
    lit_above = floor + (5.0 * ambient_noise_dn(floor) + 0.01 * saturation_level)
    for k, frame in enumerate(frames, start=1):
        # Integer frames hold no NaN: only float ones are read through for it.
        if frame.dtype.kind == "f" and not np.isfinite(frame).all():
            raise BadInput(f"frame {k} contains NaN or infinite values")
        sample = frame[::4, ::4]
        if np.count_nonzero(sample > lit_above) < 0.01 * sample.size:
            raise BadInput(f"frame {k} is dark: no light above ambient")
        if np.count_nonzero(sample >= saturation_level) > 0.5 * sample.size:
            raise BadInput(f"frame {k} is saturated over more than half of the image")


def frame_signals(frames: np.ndarray, gains: np.ndarray | None, ambient: np.ndarray,
                  saturation_level: float, shifts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The frames' signal, ambient removed, flat-fielded and clipped at zero, float32, and
    the values at or above ``saturation_level`` (judged on the raw values), bool: frame by
    frame on the pipeline's threads. ``frames`` and ``gains`` are ``(K, ...)`` stacks of
    whole frames ``(K, H, W)`` or of their masked pixels ``(K, N)``, ``ambient`` of one.
    With ``shifts`` (K, 2) pixels, each whole frame is first read where its shift moved
    every pixel (``shifted_frame``): the frames show the finger at their mean pose."""
    lit = np.empty(frames.shape, dtype=np.float32)
    saturated = np.empty(frames.shape, dtype=bool)
    if frames.dtype.kind in "ui" and shifts is None:
        # The same test on integers (a Python int: numpy compares one past the dtype's range
        # right), without converting every value to float to compare it: six times faster.
        saturation_level = int(np.ceil(saturation_level))
    whole = np.s_[0 : frames.shape[1], 0 : frames.shape[2]] if shifts is not None else None

    def one_frame(k: int) -> None:
        raw = frames[k : k + 1] if shifts is None else shifted_frame(frames[k], whole, shifts[k], saturation_level)[None]
        np.greater_equal(raw[0], saturation_level, out=saturated[k])
        frame = np.s_[k : k + 1]
        flat_field(raw, None if gains is None else gains[frame], ambient=ambient, out=lit[frame])
        np.maximum(lit[k], 0.0, out=lit[k])

    parallel.map_pieces(one_frame, range(len(frames)))
    return lit, saturated


def brightest_signal(frames: np.ndarray, gains: np.ndarray | None, ambient: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32: the largest of ``frame_signals``' signals at every pixel (what
    the finger is segmented on), in bands of rows on the pipeline's threads, with no
    stack of signals made."""
    brightest = np.empty(frames.shape[1:], dtype=np.float32)

    def rows(part: slice) -> None:
        if gains is None:
            # Removing the ambient and clipping at zero commute with the maximum: one
            # subtraction a pixel instead of one a frame.
            np.subtract(frames[:, part].max(axis=0), ambient[part], out=brightest[part], dtype=np.float32)
        else:
            np.max(flat_field(frames[:, part], gains[:, part], ambient=ambient[part]), axis=0, out=brightest[part])
        np.maximum(brightest[part], 0.0, out=brightest[part])

    parallel.map_pieces(rows, parallel.spans(len(brightest), least=64))
    return brightest


def _confidence(solution: PixelSolution, light_count: int) -> np.ndarray:
    """Confidence ``(N,)`` float32 in [0, 1]: more usable lights and a smaller relative
    residual are better.

    Three lights only just determine a normal (no redundancy to catch an outlier), so they
    count for a third; the residual term falls to a half at 10 % of the albedo.
    """
    # The redundancy of every count of lights, looked up: an unsolved pixel uses none, so 0.
    redundancy = np.clip((np.arange(light_count + 1) - 2) / max(min(light_count, 5) - 2, 1), 0.0, 1.0)
    ratio = solution.residual / (np.float32(0.1) * np.maximum(solution.albedo, np.float32(1e-12)))
    ratio *= ratio
    ratio += np.float32(1.0)
    return np.take(redundancy.astype(np.float32), solution.lights_used) / ratio


@dataclasses.dataclass(frozen=True)
class Samples:
    """The masked pixels of one grid level, as columns.

    lit : (K, N) ambient-subtracted values; saturated : (K, N) bool;
    dark_floor : (N,) noise floor in the same units as ``lit``; x, y : (N,) mm, or None
    where no light needs the pixels' places (distant lights).
    """

    lit: np.ndarray
    saturated: np.ndarray
    dark_floor: np.ndarray
    x: np.ndarray | None
    y: np.ndarray | None

    def every(self, step: int) -> "Samples":
        """Every ``step``-th pixel: a sparse, evenly spread subset."""
        return self.part(slice(None, None, step))

    def part(self, pixels: slice) -> "Samples":
        """The pixels of a slice (views, no copies)."""
        def part(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else values[pixels]

        return Samples(self.lit[:, pixels], self.saturated[:, pixels], self.dark_floor[pixels],
                       part(self.x), part(self.y))


def make_samples(lit: np.ndarray, saturated: np.ndarray, ambient: np.ndarray, mask: np.ndarray,
                 x: np.ndarray | None, y: np.ndarray | None, *, noise_scale: float = 1.0) -> Samples:
    """The ``mask``'s pixels of the ``(K, H, W)`` stacks and ``(H, W)`` images (``x``, ``y``
    in mm, None where the lights are distant)."""
    return _samples(on_mask_columns(lit, mask), on_mask_columns(saturated, mask), ambient[mask], mask, x, y,
                    noise_scale=noise_scale)


def masked_samples(frames: np.ndarray, gains: np.ndarray | None, ambient: np.ndarray, mask: np.ndarray,
                   saturation_level: float, x: np.ndarray | None, y: np.ndarray | None,
                   shifts: np.ndarray | None = None) -> Samples:
    """``make_samples`` of ``frame_signals``, made from the raw frames' masked pixels alone
    (the whole frames' signals are never made); with ``shifts`` (K, 2) pixels, each
    frame's values are read where its shift moved the mask's pixels (``shifted_columns``)."""
    ambient_on_mask = ambient[mask]
    raw = on_mask_columns(frames, mask) if shifts is None else shifted_columns(frames, mask, shifts, saturation_level)
    lit, saturated = frame_signals(raw, None if gains is None else on_mask_columns(gains, mask),
                                   ambient_on_mask, saturation_level)
    return _samples(lit, saturated, ambient_on_mask, mask, x, y)


def _samples(lit: np.ndarray, saturated: np.ndarray, ambient_at: np.ndarray, where: np.ndarray | tuple,
             x: np.ndarray | None, y: np.ndarray | None, *, noise_scale: float = 1.0) -> Samples:
    """``Samples`` of the ``(K, N)`` values and the ambient's ``(N,)`` at the pixels
    ``where`` picks out of the images (a mask, or row and column indices)."""
    # Three standard deviations of the ambient frame's noise (raw units); averaging
    # ``noise_scale**2`` pixels divides it by ``noise_scale``.
    dark_floor = (3.0 * ambient_noise_dn(ambient_at) / noise_scale).astype(np.float32)
    places = [None if grid is None else grid[where] for grid in (x, y)]
    return Samples(lit, saturated, dark_floor, *places)


# The pixels a bicubic read at (i, j) takes, from (i, j) on (``register.shifted_read``).
_BICUBIC_REACH = np.ones((4, 4), np.uint8)


def shifted_frame(frame: np.ndarray, window: tuple[slice, slice], shift: np.ndarray,
                  saturation_level: float) -> np.ndarray:
    """``(h, w)`` float32: the raw ``frame`` (H, W) read (bicubic) at every pixel of
    ``window`` moved by ``shift`` (column, row pixels), so that it shows the finger where
    the frames' mean pose has it (``register.shifted_read``).

    A value read next to a clipped pixel (within the bicubic's 4 x 4 pixels) is given as
    clipped: interpolated, it would be a mixture of the clip and the light and pass for
    neither.
    """
    values, read = register.shifted_read(frame, window, shift)
    clipped = read >= saturation_level
    if clipped.any():
        near_clip = cv2.dilate(clipped.view(np.uint8), _BICUBIC_REACH, anchor=(0, 0))[: values.shape[0], : values.shape[1]]
        np.maximum(values, np.float32(saturation_level), out=values, where=near_clip.view(bool))
    return values


def shifted_columns(frames: np.ndarray, mask: np.ndarray, shifts: np.ndarray, saturation_level: float) -> np.ndarray:
    """``(K, N)`` float32: each raw frame ``(K, H, W)`` read at the mask's N pixels, in
    ``on_mask_columns``' order, moved by the frame's shift ``(K, 2)`` (``shifted_frame``)."""
    box = bounding_box(mask)
    inside = mask[box]
    columns = np.empty((len(frames), np.count_nonzero(inside)), dtype=np.float32)

    def one_frame(k: int) -> None:
        columns[k] = shifted_frame(frames[k], box, shifts[k], saturation_level)[inside]

    parallel.map_pieces(one_frame, range(len(frames)))
    return columns


# Registration reads the finger this many pixels in from its rim: the silhouette is no
# Lambertian surface, and holds the frames' sharpest gradients.
REGISTRATION_RIM_PX = 3
# Frames whose shifts all stay under this (pixels) are read where they are: on still
# fingers the registration's own error reached 0.075 px (0.3 MP, 20 bench fingers).
MIN_REGISTERED_SHIFT_PX = 0.1
# Fewer unclipped pixels inside the rim than this tell no shift (a mask given by hand).
MIN_REGISTERED_PIXELS = 1000


def frame_registration(frames: np.ndarray, gains: np.ndarray | None, ambient: np.ndarray, mask: np.ndarray,
                       saturation_level: float, lights: LightSet, heights: np.ndarray | None,
                       x: np.ndarray | None, y: np.ndarray | None,
                       rejection: RejectionSettings) -> register.FrameShifts:
    """Each frame's shift from the frames' mean pose (``register.frame_shifts``), told
    from the mask's box with the pipeline's own robust solve; ``heights`` (H, W) mm where
    the lights are near."""
    box = bounding_box(mask)
    stack = np.s_[:, box[0], box[1]]
    signal, saturated = frame_signals(frames[stack], None if gains is None else gains[stack], ambient[box],
                                      saturation_level)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * REGISTRATION_RIM_PX + 1,) * 2)
    inner = cv2.erode(mask[box].astype(np.uint8), kernel) > 0
    inner &= ~saturated.any(axis=0)
    if len(frames) < register.MIN_FRAMES or np.count_nonzero(inner) < MIN_REGISTERED_PIXELS:
        return register.FrameShifts(np.zeros((len(frames), 2)), 0, False, False)  # nothing to tell them from
    width = signal.shape[2]

    def at_pixels(places: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.divmod(places, width)
        return rows + box[0].start, cols + box[1].start

    def fit(values: np.ndarray, places: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        where = at_pixels(places)
        samples = _samples(values, np.zeros(values.shape, dtype=bool), ambient[where], where, x, y)
        # The lights made once for the solve and the prediction (a part of ``solve_at_heights``:
        # the registration's pixels are fewer than ``NEAR_LIGHT_PIXELS``).
        directions, irradiance = lights_at(samples, lights, None if heights is None else heights[where])
        solution = solve_lambertian(samples.lit, samples.saturated, directions, dark_floor=samples.dark_floor,
                                    irradiance=irradiance, settings=rejection)
        return solution.valid & solution.solved, predicted_values(solution, directions, irradiance)

    # The equations' matrix takes the lights as seen from the finger's middle.
    on = np.flatnonzero(inner.ravel())
    rows, cols = at_pixels(on[len(on) // 2])
    point = np.zeros((1, 3)) if heights is None else np.array([[x[rows, cols], y[rows, cols], heights[rows, cols]]])
    directions, irradiance = lights.at_points(point)
    light_matrix = directions[:, :, 0].T * irradiance
    return register.frame_shifts(signal, inner, light_matrix, fit)


def on_mask_columns(stack: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The ``(K, N)`` values of a ``(K, H, W)`` stack on the mask's N pixels, C-ordered.

    ``stack[:, mask]`` comes out Fortran-ordered (each pixel's K values together), and a
    reduction over K on that layout (``max(axis=0)``, the rules' commonest step) is a
    thousand times slower than on rows. Frame by frame (on the pipeline's threads), a
    boolean index of the mask's box is three to four times faster than ``np.compress``.
    """
    box = bounding_box(mask) if mask.any() else np.s_[:0, :0]
    inside = mask[box]
    columns = np.empty((len(stack), np.count_nonzero(inside)), dtype=stack.dtype)

    def one_frame(k: int) -> None:
        columns[k] = stack[k][box][inside]

    parallel.map_pieces(one_frame, range(len(stack)))
    return columns


def lights_at(samples: Samples, lights: LightSet, heights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Light directions ``(K, 3)`` or ``(3, K, N)`` and irradiance ``(K, 1)`` or ``(K, N)``
    seen from the samples' surface points at ``heights`` (mm; unused for distant lights).

    float32: the solve is memory-bound, and single precision keeps normals to 1e-5 deg.
    """
    if not lights.any_near:
        return lights.vectors.astype(np.float32), lights.intensities[:, None].astype(np.float32)
    return lights.at_points(np.stack([samples.x, samples.y, heights], axis=1), dtype=np.float32)


# Pixels whose near-light directions are made and used together (7 MB of them with 7 LEDs),
# a part for one thread: a multiple of the solve's blocks, so that a part's blocks are
# those of a whole-array solve, pixel for pixel.
NEAR_LIGHT_PIXELS = 1 << 16


def over_parts(samples: Samples, lights: LightSet, heights: np.ndarray | None, work) -> list:
    """``work(part, directions, irradiance, pixels)`` for the samples' pixels with the
    lights seen from surface points at ``heights`` (mm; ``lights_at``): once for all of
    them under distant lights; under near ones, which give every pixel its own directions
    and irradiance (``4 K`` floats a pixel), for ``NEAR_LIGHT_PIXELS`` pixels at a time,
    each part on one of the pipeline's threads. The results in the parts' order."""
    if not lights.any_near:
        directions, irradiance = lights_at(samples, lights, None)
        return [work(samples, directions, irradiance, slice(None))]

    def one_part(start: int):
        pixels = slice(start, start + NEAR_LIGHT_PIXELS)
        part = samples.part(pixels)
        directions, irradiance = lights_at(part, lights, heights[pixels])
        return work(part, directions, irradiance, pixels)

    return parallel.map_pieces(one_part, range(0, len(heights), NEAR_LIGHT_PIXELS))


def _joined(parts: list[PixelSolution]) -> PixelSolution:
    return parts[0] if len(parts) == 1 else PixelSolution.concatenate(parts)


def _solve(values: np.ndarray, part: Samples, directions: np.ndarray, irradiance: np.ndarray,
           rejection: RejectionSettings) -> PixelSolution:
    """``solve_lambertian`` of ``values`` (the part's own, or changed) with the part's clipping
    and noise floor."""
    return solve_lambertian(values, part.saturated, directions, dark_floor=part.dark_floor,
                            irradiance=irradiance, settings=rejection)


def solve_at_heights(samples: Samples, lights: LightSet, heights: np.ndarray | None,
                     rejection: RejectionSettings) -> PixelSolution:
    """Robust Lambertian solve with the lights seen from surface points at ``heights`` (mm),
    in parts (``over_parts``)."""
    def solve(part: Samples, directions: np.ndarray, irradiance: np.ndarray, pixels: slice) -> PixelSolution:
        return _solve(part.lit, part, directions, irradiance, rejection)

    return _joined(over_parts(samples, lights, heights, solve))


# The lobe is measured on 32k to 64k pixels spread over the finger (every n-th): the bins a
# few degrees from the mirror direction hold hundreds of values (the fit wants 200; the
# one or two nearest it may hold fewer and are left out), and measuring costs a few
# milliseconds at any size.
LOBE_PIXELS_MEASURED = 32768


def solve_without_lobe(samples: Samples, lights: LightSet, heights: np.ndarray | None,
                       rejection: RejectionSettings) -> tuple[PixelSolution, specular_lobe.SpecularLobe | None]:
    """``solve_at_heights``, with the skin's specular lobe taken out of the values and the
    values solved again where one shows (``measured_lobe``); the lobe, or None."""
    lobe = measured_lobe(samples, lights, heights, rejection)
    if lobe is None:
        return solve_at_heights(samples, lights, heights, rejection), None

    # Part by part, so that near lights' directions are made once for both solves.
    def solve_twice(part: Samples, directions: np.ndarray, irradiance: np.ndarray, pixels: slice) -> PixelSolution:
        first = _solve(part.lit, part, directions, irradiance, rejection)
        values = specular_lobe.without_lobe(part.lit, first.normals, directions, irradiance, lobe)
        return _solve(values, part, directions, irradiance, rejection)

    return _joined(over_parts(samples, lights, heights, solve_twice)), lobe


def measured_lobe(samples: Samples, lights: LightSet, heights: np.ndarray | None,
                  rejection: RejectionSettings) -> specular_lobe.SpecularLobe | None:
    """The skin's specular lobe (``specular_lobe``) in the values inside the specular cone
    of the solved normals, on ``LOBE_PIXELS_MEASURED`` to twice as many pixels spread over
    the finger (each pixel's solve is its own: these are the normals a solve of every
    pixel gives them); None without specular rejection or where no lobe shows."""
    if not rejection.specular_rejection or not samples.lit.shape[1]:
        return None
    step = max(1, samples.lit.shape[1] // LOBE_PIXELS_MEASURED)
    sparse = samples.every(step)

    def measure(part: Samples, directions: np.ndarray, irradiance: np.ndarray, pixels: slice):
        solution = _solve(part.lit, part, directions, irradiance, rejection)
        angles, excess = specular_lobe.excess_in_cone(part.lit, part.saturated, part.dark_floor, directions,
                                                      irradiance, solution, cone_deg=rejection.specular_cone_deg)
        return angles, excess, solution.albedo[solution.solved]

    measured = over_parts(sparse, lights, None if heights is None else heights[::step], measure)
    albedo = np.concatenate([part[2] for part in measured])
    if not albedo.size:
        return None
    return specular_lobe.fit_lobe(np.concatenate([part[0] for part in measured]),
                                  np.concatenate([part[1] for part in measured]),
                                  cone_deg=rejection.specular_cone_deg, albedo=float(np.median(albedo)))


def normal_map(solution: PixelSolution, mask: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` float32 normals on the mask, unsolved pixels filled from their
    neighbours, NaN off the mask.

    A pixel lit by fewer than three usable LEDs (typically the finger's steep sides when
    few LEDs are used) has no normal of its own. Taking it as flat would bend the depth
    there; instead its surface gradients are inpainted from the solved pixels around it
    (OpenCV's Telea method), so the side keeps sloping. Confidence stays 0 there.
    """
    normals = np.full(mask.shape + (3,), np.nan, dtype=np.float32)
    values = np.empty((len(solution.solved), 3), dtype=np.float32)

    def normalise(pixels: slice) -> None:
        values[pixels] = solution.normals_of(pixels)

    parallel.map_pieces(normalise, parallel.spans(len(values)))
    # Each pixel's three floats as one 12-byte item, placed by the mask: a fifth of the
    # time of placing them by flat index, a tenth of ``normals[mask] = values``.
    pixel = np.dtype((np.void, normals.itemsize * 3))
    normals.reshape(-1).view(pixel).reshape(mask.shape)[mask] = values.view(pixel)[:, 0]
    unsolved = np.zeros(mask.shape, dtype=bool)
    unsolved[mask] = ~solution.solved
    if not unsolved.any():
        return normals
    if not solution.solved.any():
        normals[mask] = (0.0, 0.0, 1.0)
        return normals
    # Only the pixels within the inpainting's reach of a hole take part: the holes' box,
    # grown by it (two unsolved pixels had cost 60 ms of whole-frame work at 1.3 MP).
    rows, cols = bounding_box(unsolved)
    reach = INPAINT_RADIUS_PX + 1
    box = (slice(max(rows.start - reach, 0), rows.stop + reach), slice(max(cols.start - reach, 0), cols.stop + reach))
    inside, holes, window = mask[box], unsolved[box], normals[box]
    p, q = gradients_from_normals(window)
    hole = holes.astype(np.uint8)
    p = cv2.inpaint(np.where(inside, p, 0).astype(np.float32), hole, INPAINT_RADIUS_PX, cv2.INPAINT_TELEA)
    q = cv2.inpaint(np.where(inside, q, 0).astype(np.float32), hole, INPAINT_RADIUS_PX, cv2.INPAINT_TELEA)
    filled = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    filled /= np.linalg.norm(filled, axis=-1, keepdims=True)
    window[holes] = filled[holes]
    return normals


# Telea's inpainting of unsolved pixels' gradients reads the known pixels this near.
INPAINT_RADIUS_PX = 3


# The residual fit needs pixels whose solve used at least this many values (two spare).
MIN_REDUNDANT_LIGHTS = 5
MIN_REDUNDANT_PIXELS = 500


def residual_fit_possible(solution: PixelSolution) -> bool:
    """Whether enough pixels have redundant values to fix depth's constant by residual.

    With 4 or 5 LEDs, rank rejection leaves at most four values a pixel: one spare value
    says too little, and the fit lands millimetres off (measured: +5 mm with LEDs 1,3,5,7),
    so the nominal height is used instead.
    """
    return int((solution.lights_used >= MIN_REDUNDANT_LIGHTS).sum()) >= MIN_REDUNDANT_PIXELS


def fit_depth_offset(samples: Samples, lights: LightSet, shape_heights: np.ndarray,
                     rejection: RejectionSettings, *, around_mm: float, span_mm: float = 8.0,
                     tolerance_mm: float = 0.1, max_pixels: int = 4000) -> float:
    """Height offset (mm) that best explains the frames under the near-light model.

    Integration leaves depth unknown up to a constant; under near lights a wrong constant
    bends every light direction and falloff, so the Lambertian fit gets worse. Golden-
    section search of the median relative residual over ``around_mm +- span_mm``, on at
    most ``max_pixels`` evenly spread pixels (the optimum is a single number).
    """
    step = max(1, len(shape_heights) // max_pixels)
    subset, subset_heights = samples.every(step), shape_heights[::step]

    def cost(offset: float) -> float:
        solution = solve_at_heights(subset, lights, subset_heights + offset, rejection)
        ok = solution.solved
        return float(np.median(solution.residual[ok] / np.maximum(solution.albedo[ok], 1e-12)))

    ratio = (np.sqrt(5.0) - 1.0) / 2.0
    low, high = around_mm - span_mm, around_mm + span_mm
    left, right = high - ratio * (high - low), low + ratio * (high - low)
    cost_left, cost_right = cost(left), cost(right)
    while high - low > tolerance_mm:
        if cost_left < cost_right:
            high, right, cost_right = right, left, cost_left
            left = high - ratio * (high - low)
            cost_left = cost(left)
        else:
            low, left, cost_left = left, right, cost_right
            right = low + ratio * (high - low)
            cost_right = cost(right)
    return (low + high) / 2.0


def block_mean(images: np.ndarray, factor: int) -> np.ndarray:
    """Mean over ``factor x factor`` blocks of the last two axes (remainders dropped), in
    the images' float dtype.

    Each block's rows are added first, then its columns: the rows' sums run along whole
    image rows, four times faster than numpy's mean over the two block axes at once (27 ->
    7 ms for seven 1.3 MP frames). Integer-valued images (frames less an ambient frame
    without gain maps, masks) give numpy's means exactly, their sums being exact in any
    order; other values (flat-fielded signals, positions in mm) may differ in the last bit.
    """
    *lead, rows, cols = images.shape
    rows, cols = rows // factor * factor, cols // factor * factor
    blocks = images[..., :rows, :cols].reshape(*lead, rows // factor, factor, cols // factor, factor)
    return blocks.sum(axis=-3).sum(axis=-1) / (factor * factor)


def integration_part(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the part of ``mask`` whose gradients integration weighs, the mask
    less its steepest rim (``STEEP_RIM_FRACTION``, at least the outermost pixel); the rim's
    depth is carried out to it. A given mask too thin to show its half-width is weighed whole."""
    try:
        return without_rim(mask.astype(np.uint8) * np.uint8(255), STEEP_RIM_FRACTION, least_px=1) > 0
    except FingerNotDetected:
        return mask


# A start from an earlier estimate (``coarse_depth``'s ``start``): its offset is searched
# this far either way first (the frames' tremor moved it by up to 1.6 mm), in this many rounds.
RESTART_SPAN_MM = 2.5
RESTART_ROUNDS = 2


def coarse_depth(lit: np.ndarray, saturated: np.ndarray, ambient: np.ndarray, mask: np.ndarray,
                 x: np.ndarray, y: np.ndarray, pitch: float, lights: LightSet,
                 settings: ReconstructionSettings, factor: int, start: np.ndarray | None = None) -> np.ndarray:
    """Smooth finger height (mm) under near lights, by alternation on a coarse grid.

    Returns the coarse depth upsampled to the full grid ``(H, W)`` float32, filled past the
    mask so that it can be sampled anywhere on it. ``start`` (H, W) mm, an earlier such
    depth, is where the alternation begins instead of the nominal height: it then takes
    ``RESTART_ROUNDS`` rounds, its first search ``RESTART_SPAN_MM`` wide.
    """
    coarse_mask = block_mean(mask.astype(np.float32), factor) > 0.999
    samples = make_samples(
        block_mean(lit, factor), block_mean(saturated.astype(np.float32), factor) > 0,
        block_mean(ambient, factor), coarse_mask, block_mean(x, factor), block_mean(y, factor),
        noise_scale=factor,
    )
    rejection = settings.rejection()
    if start is None:
        heights = np.full(samples.x.shape, settings.nominal_height_mm)
        span_mm = 8.0  # the first search spans any plausible finger rest; later ones refine
        rounds = settings.near_light_iterations
    else:
        heights = block_mean(start, factor)[coarse_mask].astype(float)
        span_mm, rounds = RESTART_SPAN_MM, min(RESTART_ROUNDS, settings.near_light_iterations)
    depth = None
    for _ in range(rounds):
        solution = solve_at_heights(samples, lights, heights, rejection)
        # Each round's normals differ little from the last's: its depth is a good start.
        depth = integrate_normals(normal_map(solution, coarse_mask), coarse_mask, pixel_pitch=pitch * factor,
                                  method=settings.integration, initial=depth)
        shape_heights = depth[coarse_mask]
        if settings.depth_anchor == "residual" and residual_fit_possible(solution):
            offset = fit_depth_offset(samples, lights, shape_heights, rejection,
                                      around_mm=float(np.median(heights - shape_heights)), span_mm=span_mm)
            span_mm = 1.0
        else:
            offset = settings.nominal_height_mm - float(np.median(shape_heights))
        heights = shape_heights + offset
    coarse = np.zeros(coarse_mask.shape, dtype=np.float32)
    coarse[coarse_mask] = heights
    filled = masked_blur(coarse, coarse_mask, 2.0)
    filled[coarse_mask] = coarse[coarse_mask]
    rows, cols = mask.shape
    # Block centres line up with cv2.resize's pixel-centre convention; the rows and columns
    # the blocks left over at the bottom and right take the edge's value.
    inner = cv2.resize(filled, (coarse_mask.shape[1] * factor, coarse_mask.shape[0] * factor),
                       interpolation=cv2.INTER_LINEAR)
    return np.pad(inner, ((0, rows - inner.shape[0]), (0, cols - inner.shape[1])), mode="edge").astype(np.float32)


def reconstruct(
    frames: np.ndarray,
    lights: LightSet,
    *,
    bit_depth: int,
    ambient: np.ndarray | None = None,
    pixel_pitch_mm: float | None = None,
    mask: np.ndarray | None = None,
    gains: np.ndarray | None = None,
    settings: ReconstructionSettings = ReconstructionSettings(),
) -> Reconstruction:
    """Reconstruct the finger from raw frames.

    Parameters
    ----------
    frames : (K, H, W) uint8/uint16/float
        Raw values at ``bit_depth`` bits, one frame per light.
    lights : LightSet
        K lights in the camera frame.
    ambient : (H, W), optional
        Frame with every LED off; subtracted before solving.
    pixel_pitch_mm : float, optional
        Pixel size on z = 0; without it depth is in pixels and no 500 ppi print is made.
        Near lights need it.
    mask : (H, W) bool, optional
        Finger mask; segmented from the frames when absent.
    gains : (K, H, W) float, optional
        Flat-field gain of each LED (calibration): the ambient-subtracted frames are
        divided by it, after saturation has been judged on the raw values.
    """
    # Our BLAS calls are tiny (3-column products, short dot products); OpenBLAS's worker
    # threads only spin against the web server and the camera thread on a 2-core board,
    # making a 550k-element dot product 30 times slower than on one thread. The cores are
    # used by the pipeline's own threads instead, on blocks each big enough to be worth it.
    with threadpool_limits(limits=1, user_api="blas"), parallel.threads(settings.threads):
        return _reconstruct(frames, lights, bit_depth=bit_depth, ambient=ambient,
                            pixel_pitch_mm=pixel_pitch_mm, mask=mask, gains=gains, settings=settings)


def _reconstruct(
    frames: np.ndarray,
    lights: LightSet,
    *,
    bit_depth: int,
    ambient: np.ndarray | None,
    pixel_pitch_mm: float | None,
    mask: np.ndarray | None,
    gains: np.ndarray | None,
    settings: ReconstructionSettings,
) -> Reconstruction:
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    if len(lights) != len(frames):
        raise BadInput(f"{len(frames)} frames but {len(lights)} lights")
    check_not_degenerate(lights)
    if lights.any_near and pixel_pitch_mm is None:
        raise BadInput("LEDs given by position_mm need pixel_pitch_mm to place the pixels in mm")
    saturation_level = settings.saturation_fraction * (2**bit_depth - 1)
    # The frames are read as they come (no float copy of the stack): saturation is judged
    # on the raw values, and the ambient-subtracted signal is made on the mask's pixels only.
    frames = np.asarray(frames)
    ambient_frame = np.zeros(frames.shape[1:], np.float32) if ambient is None else np.asarray(ambient, np.float32)
    check_frames(frames, None if ambient is None else ambient_frame, saturation_level)
    if gains is not None and not np.all(gains > 0):
        raise BadInput("gain maps must be positive everywhere")
    shape = frames.shape[1:]
    segmented = mask is None
    if segmented:
        mask = segment_finger(brightest_signal(frames, gains, ambient_frame))
    elif mask.shape != shape:
        raise BadInput(f"mask is {mask.shape}, frames are {shape}")
    elif np.count_nonzero(mask) < MIN_FINGER_AREA_FRACTION * mask.size:
        raise BadInput(f"the given mask covers {100 * np.count_nonzero(mask) / mask.size:.2f} % of the image; "
                       f"a finger covers at least {100 * MIN_FINGER_AREA_FRACTION:.0f} %")
    timings["mask"] = time.perf_counter() - clock

    pitch = pixel_pitch_mm if pixel_pitch_mm is not None else 1.0
    # Only near lights need every pixel's place.
    x, y = pixel_grid_mm(shape, pitch) if lights.any_near else (None, None)
    heights = smooth_depth = None
    if lights.any_near:
        clock = time.perf_counter()
        factor = max(1, int(round(COARSE_PITCH_MM / pitch)))
        # The coarse grid's values are block means of the whole frames' signals.
        lit, saturated = frame_signals(frames, gains, ambient_frame, saturation_level)
        smooth_depth = coarse_depth(lit, saturated, ambient_frame, mask, x, y, pitch, lights, settings, factor)
        del lit, saturated
        timings["near_light"] = time.perf_counter() - clock

    shifts = None
    if settings.register_frames:
        clock = time.perf_counter()
        found = frame_registration(frames, gains, ambient_frame, mask, saturation_level, lights, smooth_depth, x, y,
                                   settings.rejection())
        shifts = found.shifts
        registration = {"frame_shifts_px": np.round(shifts, 3).tolist(), "rounds": found.rounds,
                        "converged": found.converged, "from_shading": found.from_shading,
                        "applied": bool(np.abs(shifts).max() >= MIN_REGISTERED_SHIFT_PX)}
        if not registration["applied"]:
            shifts = None
        elif segmented:  # a mask given is the caller's to keep
            mask = register.mean_pose_mask(mask, shifts)
        timings["registration"] = time.perf_counter() - clock
    if smooth_depth is not None and shifts is not None:
        # The near-light depth told again from the frames at their mean pose: told from the
        # frames as taken, each where the finger trembled to, its height came out too high
        # (bench.print_match's finger 3 at 0.3 MP: 1.57 mm at the default tremor of 0.01 mm,
        # 0.37 mm still), which tilted the near lights and flattened every slope (-2.4° at
        # 40-50°) and shortened the print's tip by up to 7 %.
        clock = time.perf_counter()
        lit, saturated = frame_signals(frames, gains, ambient_frame, saturation_level, shifts)
        smooth_depth = coarse_depth(lit, saturated, ambient_frame, mask, x, y, pitch, lights, settings, factor,
                                    start=smooth_depth)
        del lit, saturated
        timings["near_light"] += time.perf_counter() - clock
    if smooth_depth is not None:
        heights = smooth_depth[mask]
    clock = time.perf_counter()
    samples = masked_samples(frames, gains, ambient_frame, mask, saturation_level, x, y, shifts)
    # Its own stage: the masked gather serves any solve (the bench's plain least squares
    # takes its samples the same way, outside its timing).
    timings["samples"] = time.perf_counter() - clock
    clock = time.perf_counter()
    if settings.specular_lobe:
        solution, lobe = solve_without_lobe(samples, lights, heights, settings.rejection())
    else:
        solution, lobe = solve_at_heights(samples, lights, heights, settings.rejection()), None
    normals = normal_map(solution, mask)
    timings["normals"] = time.perf_counter() - clock
    clock = time.perf_counter()
    # Under near lights the coarse depth is a start close to the answer.
    depth = integrate_normals(normals, mask, pixel_pitch=pitch, method=settings.integration, initial=smooth_depth,
                              level="mean" if heights is not None else "median",
                              weighed=integration_part(mask))
    # The constant: that of the near-light depth where there is one, else the nominal
    # height (in mm, so only where depth is in mm; depth in pixels keeps median zero).
    if heights is not None:
        depth += float(np.mean(heights - depth[mask]))
    elif pixel_pitch_mm is not None and settings.nominal_height_mm:
        depth += settings.nominal_height_mm
    timings["integration"] = time.perf_counter() - clock

    clock = time.perf_counter()
    rolled = rolled_print(normals, depth, mask, pixel_pitch_mm=pixel_pitch_mm)
    ridges, fingerprint, print_figures = rolled.ridges, rolled.image, rolled.figures
    if fingerprint is not None:
        print_figures.update(print_quality(fingerprint, rolled.usable, pitch_mm=PPI_500_MM))
    timings["ridges"] = time.perf_counter() - clock

    def on_mask(values: np.ndarray, fill: float = np.nan, dtype: type = np.float32) -> np.ndarray:
        out = np.full(shape, fill, dtype=dtype)
        out[mask] = values
        return out

    confidence = _confidence(solution, len(lights))
    # The output images are independent of each other: made at once.
    albedo_map, confidence_map, lights_used, depth_map = parallel.together(
        lambda: on_mask(solution.albedo), lambda: on_mask(confidence),
        lambda: on_mask(solution.lights_used, 0, np.uint8), lambda: depth.astype(np.float32))
    unsolved = int((~solution.solved).sum())
    return Reconstruction(
        mask=mask,
        normals=normals,
        albedo=albedo_map,
        depth=depth_map,
        confidence=confidence_map,
        lights_used=lights_used,
        ridges=ridges,
        fingerprint=fingerprint,
        timings_s=timings,
        figures={
            "mask_pixels": int(mask.sum()),
            "unsolved_pixels": unsolved,
            "mean_lights_used": float(solution.lights_used.mean()),
            "mean_confidence": float(confidence.mean()),
            "print": print_figures,
            "specular_lobe": None if lobe is None else {"exponent": round(lobe.exponent, 1),
                                                        "peak_over_albedo": round(lobe.peak_over_albedo, 3)},
            **({"registration": registration} if settings.register_frames else {}),
        },
    )
