"""Frames to the report's comparison of the HK skin model against Lambertian.

The Lambertian pipeline runs first (mask, and for near lights the depth that places
every pixel), then the pixels are solved Lambertian once more at that geometry keeping
at least four values each (the HK model has four unknowns), and both HK models are
fitted from that start on the same values, once per HK parameter set. Each model's
normals are integrated to depth, and the report's figures are gathered over all compared
pixels and over the shadowed ones. Pure numpy, built on the pipeline's own solvers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from appliance.pipeline.evaluate import angular_error_deg, depth_error
from appliance.pipeline.flat_field import flat_field
from appliance.hk_study import Fresnel, ModelComparison, SkinParameters, compare_models, count_pixels_by_strength
from appliance.hk_study import equivalent_sigma_q, rho_histograms
from appliance.pipeline.integrate import integrate_normals
from appliance.pipeline.lambertian import initial_validity, solve_lambertian
from appliance.pipeline.lights import LightSet
from appliance.camera_frame import pixel_grid_mm
from appliance.pipeline.reconstruct import (
    Reconstruction,
    ReconstructionSettings,
    integration_part,
    lights_at,
    make_samples,
    reconstruct,
)

HK_MIN_LIGHTS = 4
HK_MODELS = ("hk_model_1", "hk_model_2")
REGIONS = ("all", "shadowed")


@dataclasses.dataclass(frozen=True)
class FrameComparison:
    """Per-pixel maps and figures of the comparison.

    Models are named ``lambertian`` and ``hk_model_{1,2}_{set}`` for each parameter set
    (``hk_model_1_A``); :func:`model_names` lists them in order.

    Attributes
    ----------
    mask : ndarray, (H, W), bool
        The finger.
    maps : dict of str to ndarray
        ``(H, W, 3)`` normals and ``(H, W)`` maps, float32, NaN where not compared:
        ``{model}_{normals, albedo, energy}``, HK models' ``_sigma_q`` (per mm; Model 2's
        at normal incidence) and ``_status`` (the ``FitStatus`` code),
        ``hk_model_2_{set}_incident_radiance``; ``depth_{model}`` (mm, or pixels without
        a pitch, NaN off the mask) and ``shadowed`` (bool). Intensities, albedo, sigma_q
        and L_i are in fractions of the sensor's full scale (per unit LED irradiance),
        energies in their square.
    figures : dict
        JSON-ready: pixel counts, timings, the figures of
        :func:`appliance.hk_study.compare_models` per parameter set, a shared albedo
        histogram, and ``regions``: for ``all`` compared pixels and the ``shadowed``
        ones, one row per model (see :func:`region_rows`).
    """

    mask: np.ndarray
    maps: dict[str, np.ndarray]
    figures: dict


def model_names(parameter_sets: Sequence[str]) -> list[str]:
    """``["lambertian", "hk_model_1_A", "hk_model_2_A", ...]`` for the given sets."""
    return ["lambertian", *(f"{model}_{label}" for label in parameter_sets for model in HK_MODELS)]


def compare_models_on_frames(
    frames: np.ndarray,
    lights: LightSet,
    *,
    bit_depth: int,
    parameter_sets: Mapping[str, SkinParameters],
    fresnel: Fresnel = "report",
    ambient: np.ndarray | None = None,
    pixel_pitch_mm: float | None = None,
    mask: np.ndarray | None = None,
    settings: ReconstructionSettings = ReconstructionSettings(),
    sigma_q_thresholds: Sequence[float] = (1.0, 100.0),
    truth: Mapping[str, np.ndarray] | None = None,
    gains: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
) -> FrameComparison:
    """Compare Lambertian and HK on raw frames.

    Parameters
    ----------
    frames : ndarray, (K, H, W)
        Raw values at ``bit_depth`` bits, one frame per light.
    lights : LightSet
        K lights in the camera frame.
    bit_depth : int
    parameter_sets : mapping of str to SkinParameters
        HK parameter sets by label, e.g. ``{"A": PARAMETER_SET_A}``; each is fitted.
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
    truth : mapping, optional
        Ground truth: ``normals`` (H, W, 3), NaN off the finger, and optionally
        ``depth`` (H, W), for each model's angular and depth error.
    gains : ndarray, (K, H, W), optional
        Flat-field gain maps, divided out as the Lambertian pipeline does.
    progress : callable, optional
        Called with a short message as each stage starts (the fits take seconds to minutes).

    Returns
    -------
    FrameComparison
    """
    report = progress or (lambda message: None)
    if not parameter_sets:
        raise ValueError("parameter_sets is empty: name at least one HK parameter set")
    report(f"Lambertian pipeline on {frames.shape[0]} frames of {frames.shape[2]}x{frames.shape[1]}")
    clock = time.perf_counter()
    lambertian_run = reconstruct(frames, lights, bit_depth=bit_depth, ambient=ambient,
                                 pixel_pitch_mm=pixel_pitch_mm, mask=mask, gains=gains, settings=settings)
    mask = lambertian_run.mask
    pipeline_s = time.perf_counter() - clock

    raw = np.asarray(frames, dtype=np.float32)
    ambient_frame = np.zeros(raw.shape[1:], np.float32) if ambient is None else np.asarray(ambient, np.float32)
    pitch = pixel_pitch_mm if pixel_pitch_mm is not None else 1.0
    x, y = pixel_grid_mm(mask.shape, pitch)
    signal = raw - ambient_frame if gains is None else flat_field(raw, gains, ambient=ambient_frame)
    samples = make_samples(np.clip(signal, 0.0, None),
                           raw >= settings.saturation_fraction * (2**bit_depth - 1), ambient_frame, mask, x, y)
    directions, irradiance = lights_at(samples, lights, lambertian_run.depth[mask])
    # in fractions of full scale, so that rho is at most about 1 and the report's sigma_q
    # thresholds have a scale whatever the bit depth
    full_scale = float(2**bit_depth - 1)
    intensities = samples.lit / irradiance / full_scale
    dark_floor = samples.dark_floor / irradiance / full_scale
    rejection = dataclasses.replace(settings.rejection(), min_lights=HK_MIN_LIGHTS)
    clock = time.perf_counter()
    solution = solve_lambertian(intensities, samples.saturated, directions, dark_floor=dark_floor, settings=rejection)
    solve_s = time.perf_counter() - clock
    compared = solution.solved
    # The HK code takes per-pixel lights pixel-major, (M, K, 3).
    pixel_lights = directions if directions.ndim == 2 else directions[:, :, compared].transpose(2, 1, 0)
    comparisons = {}
    for label, params in parameter_sets.items():
        report(f"fitting HK models 1 and 2 with parameter set {label} on {int(compared.sum())} pixels")
        comparisons[label] = compare_models(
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
        "lambertian_energy": next(iter(comparisons.values())).lambertian_energy,
    }
    for label, comparison in comparisons.items():
        per_pixel |= _hk_per_pixel(comparison, label, parameter_sets[label], fresnel)
    maps = {name: _on_image(values, where) for name, values in per_pixel.items()}
    models = model_names(list(parameter_sets))
    report(f"integrating depth of {len(models)} models")
    for model in models:
        maps[f"depth_{model}"] = _depth(maps[f"{model}_normals"], lambertian_run, pitch, settings.integration)
    # shadowed: a value of the pixel fell below the shadow threshold or the noise floor
    shadow = ~initial_validity(intensities, samples.saturated, dark_floor, rejection) & ~samples.saturated
    maps["shadowed"] = np.zeros(mask.shape, dtype=bool)
    maps["shadowed"][mask] = shadow.any(axis=0)
    maps["shadowed"] &= where

    fit_time_s = {"lambertian": solve_s} | {
        f"{model}_{label}": comparison.figures[model]["fit_time_s"]
        for label, comparison in comparisons.items() for model in HK_MODELS
    }
    figures = {
        "intensity_unit": "fraction of full scale per unit irradiance",
        "mask_pixels": int(mask.sum()),
        "compared_pixels": int(compared.sum()),
        "shadowed_pixels": int(maps["shadowed"].sum()),
        "lambertian_pipeline_s": pipeline_s,
        "model_2_fresnel": fresnel,
        "sigma_q_thresholds": [float(t) for t in sigma_q_thresholds],
        "parameter_sets": {label: comparison.figures for label, comparison in comparisons.items()},
        "rho_histogram": rho_histograms({model: maps[f"{model}_albedo"][where] for model in models}),
        "regions": {
            "all": region_rows(maps, models, where, sigma_q_thresholds, truth, fit_time_s),
            "shadowed": region_rows(maps, models, maps["shadowed"], sigma_q_thresholds, truth),
        },
    }
    return FrameComparison(mask=mask, maps=maps, figures=figures)


def _hk_per_pixel(comparison: ModelComparison, label: str, params: SkinParameters, fresnel: Fresnel) -> dict:
    """Per-pixel arrays ``(M,)`` or ``(M, 3)`` of both HK fits of one parameter set, by map name."""
    arrays = {}
    for model, fit in comparison.fits.items():
        arrays |= {f"{model}_{label}_normals": fit.normals, f"{model}_{label}_albedo": fit.rho,
                   f"{model}_{label}_energy": fit.energy, f"{model}_{label}_status": fit.status}
    model_2 = comparison.fits["hk_model_2"]
    arrays[f"hk_model_1_{label}_sigma_q"] = comparison.fits["hk_model_1"].strength
    arrays[f"hk_model_2_{label}_sigma_q"] = equivalent_sigma_q(model_2.strength, params=params, fresnel=fresnel)
    arrays[f"hk_model_2_{label}_incident_radiance"] = model_2.strength
    return arrays


def _on_image(values: np.ndarray, where: np.ndarray) -> np.ndarray:
    """Per-pixel values ``(M,)`` or ``(M, 3)`` as a float32 image, NaN off ``where``."""
    image = np.full(where.shape + values.shape[1:], np.nan, dtype=np.float32)
    image[where] = values
    return image


def _depth(normals: np.ndarray, lambertian_run: Reconstruction, pitch: float, method: str) -> np.ndarray:
    """A model's normals integrated on the finger mask, float32, at the pipeline's height.

    Mask pixels the comparison left out keep the pipeline's normals; the constant of
    integration is the pipeline depth's, so that all models' depths share one datum.
    """
    mask = lambertian_run.mask
    filled = np.where(np.isfinite(normals), normals, lambertian_run.normals)
    depth = integrate_normals(filled, mask, pixel_pitch=pitch, method=method, weighed=integration_part(mask))
    depth += float(np.mean(lambertian_run.depth[mask] - depth[mask]))
    return depth.astype(np.float32)


def region_rows(
    maps: Mapping[str, np.ndarray],
    models: Sequence[str],
    region: np.ndarray,
    sigma_q_thresholds: Sequence[float],
    truth: Mapping[str, np.ndarray] | None = None,
    fit_time_s: Mapping[str, float] | None = None,
) -> list[dict]:
    """The report's table over the pixels of ``region``: one JSON-ready row per model.

    Each row has ``model``, ``pixels``, ``energy_total``, ``sigma_q_above``
    (``{threshold: pixels}`` among converged fits, None for Lambertian) and
    ``sigma_q_above_share`` (of the region's pixels), ``angular_error_deg`` (median,
    mean, p95) and ``depth_rms_error`` with truth, else None, and ``fit_time_s`` when
    given (a time of the whole image, so not for a part of it).
    """
    pixels = int(region.sum())
    rows = []
    for model in models:
        row = {"model": model, "pixels": pixels,
               "energy_total": float(np.sum(maps[f"{model}_energy"][region], dtype=np.float64))}
        sigma_q = maps.get(f"{model}_sigma_q")
        counts = None if sigma_q is None else count_pixels_by_strength(
            sigma_q[region], thresholds=sigma_q_thresholds, pixels=maps[f"{model}_status"][region] == 0)
        row["sigma_q_above"] = None if counts is None else {str(t): n for t, n in counts.items()}
        row["sigma_q_above_share"] = None if counts is None else {
            str(t): n / pixels if pixels else None for t, n in counts.items()}
        row |= _errors(maps, model, region, truth)
        if fit_time_s is not None:
            row["fit_time_s"] = fit_time_s[model]
        rows.append(row)
    return rows


def _errors(maps: Mapping[str, np.ndarray], model: str, region: np.ndarray,
            truth: Mapping[str, np.ndarray] | None) -> dict:
    """A model's angular error (degrees) and RMS depth error on ``region``, None without truth."""
    if truth is None or "normals" not in truth:
        return {"angular_error_deg": None, "depth_rms_error": None}
    common = region & np.isfinite(truth["normals"]).all(axis=-1)
    angles = angular_error_deg(maps[f"{model}_normals"], truth["normals"], common)
    figures = {"angular_error_deg": None if not angles.size else {
        "median": float(np.median(angles)), "mean": float(np.mean(angles)), "p95": float(np.percentile(angles, 95))}}
    depth = truth.get("depth")
    error = depth_error(maps[f"depth_{model}"], depth, common) if depth is not None and common.any() else None
    figures["depth_rms_error"] = None if error is None else float(np.sqrt(np.mean(error**2)))
    return figures
