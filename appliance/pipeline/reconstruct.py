"""Frames to mask, normals, albedo, depth, confidence and ridge images.

``reconstruct`` is the whole pipeline as one pure function: raw frames and lights in,
arrays out, with per-stage timings.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from appliance.errors import BadInput
from appliance.pipeline.integrate import integrate_normals
from appliance.pipeline.lambertian import PixelSolution, RejectionSettings, solve_lambertian
from appliance.pipeline.lights import LightSet, check_not_degenerate
from appliance.pipeline.mask import segment_finger
from appliance.pipeline.ridges import ridge_height, ridge_image
from appliance.pipeline.unroll import unroll


@dataclasses.dataclass(frozen=True)
class ReconstructionSettings:
    shadow_fraction: float = 0.06
    saturation_fraction: float = 0.98
    specular_rejection: bool = True
    near_light_iterations: int = 3
    nominal_height_mm: float = 0.0
    integration: str = "multigrid"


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


def pixel_grid_mm(shape: tuple[int, int], pitch: float) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = shape
    x = (np.arange(cols) - (cols - 1) / 2.0) * pitch
    y = ((rows - 1) / 2.0 - np.arange(rows)) * pitch
    return np.meshgrid(x, y)


def check_frames(frames: np.ndarray, ambient: np.ndarray | None, saturation_level: float) -> None:
    """Reject stacks that cannot be reconstructed, naming the frame at fault (1-based)."""
    if frames.ndim != 3:
        raise BadInput(f"frames must be a (K, H, W) stack, got shape {frames.shape}")
    if ambient is not None and ambient.shape != frames.shape[1:]:
        raise BadInput(f"ambient frame is {ambient.shape}, LED frames are {frames.shape[1:]}")
    floor = ambient if ambient is not None else 0.0
    for k, frame in enumerate(frames, start=1):
        if not np.isfinite(frame).all():
            raise BadInput(f"frame {k} contains NaN or infinite values")
        if np.percentile(frame - floor, 99) <= 0:
            raise BadInput(f"frame {k} is dark: no light above ambient")
        if np.mean(frame >= saturation_level) > 0.5:
            raise BadInput(f"frame {k} is saturated over more than half of the image")


def _confidence(solution: PixelSolution, light_count: int) -> np.ndarray:
    """Confidence in [0, 1]: more usable lights and a smaller relative residual are better.

    Three lights only just determine a normal (no redundancy to catch an outlier), so they
    count for a third; the residual term falls to a half at 10 % of the albedo.
    """
    used = solution.lights_used
    redundancy = np.clip((used - 2) / max(min(light_count, 5) - 2, 1), 0.0, 1.0)
    rho = np.maximum(solution.albedo, 1e-12)
    fit = 1.0 / (1.0 + (solution.residual / (0.1 * rho)) ** 2)
    return np.where(solution.solved, redundancy * fit, 0.0)


def reconstruct(
    frames: np.ndarray,
    lights: LightSet,
    *,
    bit_depth: int,
    ambient: np.ndarray | None = None,
    pixel_pitch_mm: float | None = None,
    mask: np.ndarray | None = None,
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
    mask : (H, W) bool, optional
        Finger mask; segmented from the frames when absent.
    """
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    if len(lights) != len(frames):
        raise BadInput(f"{len(frames)} frames but {len(lights)} lights")
    check_not_degenerate(lights)
    saturation_level = settings.saturation_fraction * (2**bit_depth - 1)
    raw = np.asarray(frames, dtype=np.float32)
    ambient_frame = None if ambient is None else np.asarray(ambient, dtype=np.float32)
    check_frames(raw, ambient_frame, saturation_level)
    lit = raw - ambient_frame if ambient_frame is not None else raw.copy()
    np.clip(lit, 0.0, None, out=lit)
    shape = raw.shape[1:]
    if mask is None:
        mask = segment_finger(lit)
    elif mask.shape != shape:
        raise BadInput(f"mask is {mask.shape}, frames are {shape}")
    timings["mask"] = time.perf_counter() - clock

    pitch = pixel_pitch_mm if pixel_pitch_mm is not None else 1.0
    pixels = lit[:, mask]
    raw_pixels = raw[:, mask]
    # Noise floor: three standard deviations of shot and read noise in the ambient frame.
    ambient_pixels = ambient_frame[mask] if ambient_frame is not None else np.zeros(pixels.shape[1])
    dark_floor_dn = 3.0 * np.sqrt(ambient_pixels + 4.0)
    rejection = RejectionSettings(
        shadow_fraction=settings.shadow_fraction,
        saturation_level=saturation_level,
        specular_rejection=settings.specular_rejection,
    )
    x, y = pixel_grid_mm(shape, pitch)
    heights = np.full(pixels.shape[1], settings.nominal_height_mm)
    iterations = settings.near_light_iterations if lights.any_near else 1
    depth = np.full(shape, np.nan)
    timings["normals"] = timings["integration"] = 0.0
    for _ in range(iterations):
        clock = time.perf_counter()
        if lights.any_near:
            points = np.stack([x[mask], y[mask], heights], axis=1)
            directions, irradiance = lights.at_points(points)
            irradiance = irradiance.T
        else:
            directions = lights.vectors
            irradiance = lights.intensities[:, None]
        solution = solve_lambertian(
            pixels / irradiance,
            raw_pixels,
            directions,
            dark_floor=dark_floor_dn / irradiance,
            settings=rejection,
        )
        normals_flat = solution.normals
        unsolved = ~solution.solved
        normals_flat[unsolved] = (0.0, 0.0, 1.0)  # integrated as flat, flagged by confidence 0
        normals = np.zeros(shape + (3,))
        normals[mask] = normals_flat
        timings["normals"] += time.perf_counter() - clock
        clock = time.perf_counter()
        depth = integrate_normals(normals, mask, pixel_pitch=pitch, method=settings.integration)
        depth += settings.nominal_height_mm - np.median(depth[mask])
        heights = depth[mask]
        timings["integration"] += time.perf_counter() - clock

    clock = time.perf_counter()
    relief = ridge_height(depth, mask, pixel_pitch_mm=pitch, sigma_mm=0.5 if pixel_pitch_mm else 12.0)
    ridges = ridge_image(relief, mask, pixel_pitch_mm=pitch, window_mm=1.0 if pixel_pitch_mm else 25.0)
    fingerprint = None
    if pixel_pitch_mm is not None:
        fingerprint, _ = unroll(ridges, depth, mask, pixel_pitch_mm=pixel_pitch_mm)
    timings["ridges"] = time.perf_counter() - clock

    def on_mask(values: np.ndarray) -> np.ndarray:
        out = np.full(shape, np.nan, dtype=np.float32)
        out[mask] = values
        return out

    normal_map = np.full(shape + (3,), np.nan, dtype=np.float32)
    normal_map[mask] = normals_flat
    lights_used = np.zeros(shape, dtype=np.uint8)
    lights_used[mask] = solution.lights_used
    confidence = _confidence(solution, len(lights))
    return Reconstruction(
        mask=mask,
        normals=normal_map,
        albedo=on_mask(solution.albedo),
        depth=depth.astype(np.float32),
        confidence=on_mask(confidence),
        lights_used=lights_used,
        ridges=ridges,
        fingerprint=fingerprint,
        timings_s=timings,
        figures={
            "mask_pixels": int(mask.sum()),
            "unsolved_pixels": int(unsolved.sum()),
            "mean_lights_used": float(solution.lights_used.mean()),
            "mean_confidence": float(confidence.mean()),
        },
    )
