"""Frames to the report's comparison of the HK skin model against Lambertian.

The Lambertian pipeline runs first (mask, and for near lights the depth that places
every pixel), then the pixels are solved Lambertian once more at that geometry keeping
at least four values each (the HK model has four unknowns), and both HK models are
fitted from that start on the same values. Pure numpy, like the rest of the pipeline.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from appliance.pipeline.evaluate import angular_error_deg
from appliance.pipeline.hk import Fresnel, SkinParameters, compare_models
from appliance.pipeline.lambertian import solve_lambertian
from appliance.pipeline.lights import LightSet
from appliance.camera_frame import pixel_grid_mm
from appliance.pipeline.reconstruct import (
    ReconstructionSettings,
    lights_at,
    make_samples,
    reconstruct,
)

HK_MIN_LIGHTS = 4


@dataclasses.dataclass(frozen=True)
class FrameComparison:
    """Per-pixel maps and figures of the comparison.

    Attributes
    ----------
    mask : ndarray, (H, W), bool
        The finger.
    maps : dict of str to ndarray
        ``(H, W, 3)`` normals and ``(H, W)`` maps, float32, NaN where not compared:
        ``{lambertian, hk_model_1, hk_model_2}_{normals, albedo, energy}``,
        ``hk_model_1_sigma_q`` (per mm), ``hk_model_2_incident_radiance`` and
        ``hk_model_{1,2}_status`` (the ``FitStatus`` code). Intensities, albedo,
        sigma_q and L_i are in fractions of the sensor's full scale (per unit LED
        irradiance), energies in their square.
    figures : dict
        JSON-ready: the figures of :func:`appliance.pipeline.hk.compare_models`, pixel
        counts, timings and, given ground truth, each model's angular error.
    """

    mask: np.ndarray
    maps: dict[str, np.ndarray]
    figures: dict


def compare_models_on_frames(
    frames: np.ndarray,
    lights: LightSet,
    *,
    bit_depth: int,
    params: SkinParameters,
    fresnel: Fresnel = "report",
    ambient: np.ndarray | None = None,
    pixel_pitch_mm: float | None = None,
    mask: np.ndarray | None = None,
    settings: ReconstructionSettings = ReconstructionSettings(),
    sigma_q_thresholds: Sequence[float] = (1.0, 100.0),
    truth_normals: np.ndarray | None = None,
) -> FrameComparison:
    """Compare Lambertian and HK on raw frames.

    Parameters
    ----------
    frames : ndarray, (K, H, W)
        Raw values at ``bit_depth`` bits, one frame per light.
    lights : LightSet
        K lights in the camera frame.
    bit_depth : int
    params : SkinParameters
        HK parameter set.
    fresnel : {"report", "physical"}
        T12·T21 form of Model 2.
    ambient : ndarray, (H, W), optional
        Frame with every LED off.
    pixel_pitch_mm : float, optional
    mask : ndarray, (H, W), bool, optional
        Finger mask; segmented when absent.
    settings : ReconstructionSettings
        Of the Lambertian pipeline, whose rejection thresholds the comparison shares.
    sigma_q_thresholds : sequence of float
        Thresholds of the report's pixel counts.
    truth_normals : ndarray, (H, W, 3), optional
        Ground-truth normals (NaN off the finger), for each model's angular error.

    Returns
    -------
    FrameComparison
    """
    clock = time.perf_counter()
    lambertian_run = reconstruct(frames, lights, bit_depth=bit_depth, ambient=ambient,
                                 pixel_pitch_mm=pixel_pitch_mm, mask=mask, settings=settings)
    mask = lambertian_run.mask
    pipeline_s = time.perf_counter() - clock

    raw = np.asarray(frames, dtype=np.float32)
    ambient_frame = np.zeros(raw.shape[1:], np.float32) if ambient is None else np.asarray(ambient, np.float32)
    x, y = pixel_grid_mm(mask.shape, pixel_pitch_mm if pixel_pitch_mm is not None else 1.0)
    samples = make_samples(np.clip(raw - ambient_frame, 0.0, None),
                           raw >= settings.saturation_fraction * (2**bit_depth - 1), ambient_frame, mask, x, y)
    directions, irradiance = lights_at(samples, lights, lambertian_run.depth[mask])
    # in fractions of full scale, so that rho is at most about 1 and the report's sigma_q
    # thresholds have a scale whatever the bit depth
    full_scale = float(2**bit_depth - 1)
    intensities = samples.lit / irradiance / full_scale
    solution = solve_lambertian(
        intensities,
        samples.saturated,
        directions,
        dark_floor=samples.dark_floor / irradiance / full_scale,
        settings=dataclasses.replace(settings.rejection(), min_lights=HK_MIN_LIGHTS),
    )
    compared = solution.solved
    # The HK code takes per-pixel lights pixel-major, (M, K, 3).
    pixel_lights = directions if directions.ndim == 2 else directions[:, :, compared].transpose(2, 1, 0)
    comparison = compare_models(
        intensities[:, compared].T,
        pixel_lights,
        solution.valid[:, compared].T,
        solution.normals[compared],
        solution.albedo[compared],
        params=params,
        fresnel=fresnel,
        sigma_q_thresholds=sigma_q_thresholds,
    )

    where = np.zeros(mask.shape, dtype=bool)
    where[mask] = compared
    per_pixel = {
        "lambertian_normals": solution.normals[compared],
        "lambertian_albedo": solution.albedo[compared],
        "lambertian_energy": comparison.lambertian_energy,
    }
    for name, fit in comparison.fits.items():
        per_pixel |= {f"{name}_normals": fit.normals, f"{name}_albedo": fit.rho, f"{name}_energy": fit.energy,
                      f"{name}_status": fit.status}
    per_pixel["hk_model_1_sigma_q"] = comparison.fits["hk_model_1"].strength
    per_pixel["hk_model_2_incident_radiance"] = comparison.fits["hk_model_2"].strength
    maps = {name: _on_image(values, where) for name, values in per_pixel.items()}

    figures = {
        "intensity_unit": "fraction of full scale per unit irradiance",
        "mask_pixels": int(mask.sum()),
        "compared_pixels": int(compared.sum()),
        "lambertian_pipeline_s": pipeline_s,
        **comparison.figures,
    }
    if truth_normals is not None:
        figures["angular_error_deg"] = _accuracy(maps, truth_normals, where)
    return FrameComparison(mask=mask, maps=maps, figures=figures)


def _on_image(values: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Per-pixel values ``(M,)`` or ``(M, 3)`` as a float32 image, NaN off ``where``."""
    image = np.full(where.shape + values.shape[1:], np.nan, dtype=np.float32)
    image[where] = values
    return image


def _accuracy(maps: dict[str, np.ndarray], truth_normals: np.ndarray, where: np.ndarray) -> dict:
    """Median and 95th percentile angular error (degrees) of each model's normals."""
    common = where & np.isfinite(truth_normals).all(axis=-1)
    figures = {}
    for name in ("lambertian", "hk_model_1", "hk_model_2"):
        angles = angular_error_deg(maps[f"{name}_normals"], truth_normals, common)
        figures[name] = (
            {"median": float(np.median(angles)), "p95": float(np.percentile(angles, 95))} if angles.size else None
        )
    return figures
