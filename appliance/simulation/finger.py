"""Geometry of the simulated fingertip: height, normals, albedo and skin coordinates.

The finger lies along the image's vertical axis with its tip toward the top edge. Its
cross-section at every row is a circle (a cylinder that ends in a hemispherical tip), so
arc length along a row has a closed form: the skin coordinates ``u`` (across the finger,
along rows) and ``v`` (along the finger's top meridian) are exact arc lengths. Ridges are
concentric circles in ``(u, v)``, so their true spacing on the unrolled skin is
``ridge_period_mm`` everywhere except near the core.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from appliance.camera_frame import pixel_grid_mm
from appliance.config import SceneConfig

# Normals steeper than this (n_z below cos 85 deg) are rim pixels, hidden from an
# orthographic camera in practice; keeping them out of the truth mask avoids infinities.
RIM_MIN_NZ = float(np.cos(np.radians(85.0)))


@dataclasses.dataclass(frozen=True)
class Surface:
    """A visible height field on the camera's pixel grid: what the renderer needs.

    Attributes
    ----------
    height_mm : (H, W) float64
        Height of the visible surface above the reference plane z = 0, mm.
    normals : (H, W, 3) float64
        Unit outward normals in the camera frame (x right, y up, z to the camera).
    albedo : (H, W) float64
        Diffuse albedo in [0, 1].
    mask : (H, W) bool
        True on the object of interest (the finger, a calibration target).
    pixel_pitch_mm : float
    mirror_reflectance : (H, W) float64 or None
        Fraction of light a polished surface reflects like a mirror (a chrome sphere);
        None for matte scenes.
    """

    height_mm: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    mask: np.ndarray
    pixel_pitch_mm: float
    mirror_reflectance: np.ndarray | None = dataclasses.field(default=None, kw_only=True)

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_mm.shape  # type: ignore[return-value]


@dataclasses.dataclass(frozen=True)
class FingerSurface(Surface):
    """The fingertip (and background plane), with the skin coordinates of its ridges.

    Attributes
    ----------
    skin_uv_mm : (H, W, 2) float64
        Arc-length skin coordinates ``(u, v)`` in mm, NaN off the finger.
    ridge_period_mm : float
    """

    skin_uv_mm: np.ndarray
    ridge_period_mm: float


def _smooth_noise(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """Zero-mean, unit-std random field with correlation length ``sigma_px``."""
    field = cv2.GaussianBlur(rng.standard_normal(shape).astype(np.float32), (0, 0), sigma_px)
    return (field - field.mean()) / (field.std() + 1e-12)


def make_finger(shape: tuple[int, int], pixel_pitch_mm: float, scene: SceneConfig) -> FingerSurface:
    """Build the fingertip described by ``scene`` on a ``shape`` grid of ``pixel_pitch_mm``."""
    x, y = pixel_grid_mm(shape, pixel_pitch_mm)
    radius = scene.finger_width_mm / 2.0
    top_y = (shape[0] - 1) / 2.0 * pixel_pitch_mm
    tip_centre_y = top_y - scene.tip_offset_mm - radius
    # Height of the circular cross-section: full radius along the shaft, shrinking on the tip.
    along_tip = np.clip(y - tip_centre_y, 0.0, None)
    section_radius = np.sqrt(np.clip(radius**2 - along_tip**2, 0.0, None))
    inside = np.abs(x) < section_radius
    # The cross-section's height profile is flattened by finger_height / radius.
    flatten = scene.finger_height_mm / radius
    base_offset = scene.apex_height_mm - scene.finger_height_mm
    root = np.sqrt(np.clip(section_radius**2 - x**2, 1e-12, None))
    base = base_offset + flatten * root

    # Exact arc length along a row of a circle of radius section_radius (before flattening the
    # arc length is r * asin(x / r); the flattened ellipse's is integrated numerically).
    u = _row_arc_length(x, section_radius, flatten)
    v = _meridian_arc_length(y, tip_centre_y, radius, flatten)
    skin_uv = np.stack([u, v], axis=-1)

    rng = np.random.default_rng(scene.seed)
    core = np.array([rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0)]) + np.array([0.0, v[inside].mean()])
    radial = np.hypot(u - core[0], v - core[1])
    phase = 2 * np.pi * radial / scene.ridge_period_mm
    ridge = scene.ridge_amplitude_mm * np.cos(phase)

    # Analytic gradients: base by the chain rule, ridges through du/dx and dv/dy.
    dbase_dx = -flatten * x / root
    dbase_dy = flatten * (along_tip * (y > tip_centre_y)) * (-1.0) / root
    du_dx = np.sqrt(1.0 + dbase_dx**2)
    dv_dy = np.sqrt(1.0 + _meridian_slope(y, tip_centre_y, radius, flatten) ** 2)
    dridge_dradial = -scene.ridge_amplitude_mm * np.sin(phase) * 2 * np.pi / scene.ridge_period_mm
    safe_radial = np.maximum(radial, 1e-9)
    dridge_dx = dridge_dradial * (u - core[0]) / safe_radial * du_dx
    dridge_dy = dridge_dradial * (v - core[1]) / safe_radial * dv_dy
    dz_dx = dbase_dx + dridge_dx
    dz_dy = dbase_dy + dridge_dy
    normals = np.stack([-dz_dx, -dz_dy, np.ones_like(dz_dx)], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)

    mask = inside & (normals[..., 2] > RIM_MIN_NZ) & np.isfinite(normals).all(axis=-1)
    height = np.where(mask, base + ridge, scene.background_depth_mm)
    normals = np.where(mask[..., None], normals, np.array([0.0, 0.0, 1.0]))

    mottling = _smooth_noise(shape, rng, sigma_px=1.5 / pixel_pitch_mm)
    speckle = _smooth_noise(shape, rng, sigma_px=0.6)
    # Valleys are slightly darker (sweat pores and shading of the furrows' walls).
    ridge_tint = 0.05 * np.cos(phase)
    albedo_skin = scene.albedo * (1.0 + scene.albedo_variation * (0.8 * mottling + 0.2 * speckle) + ridge_tint)
    albedo = np.where(mask, np.clip(albedo_skin, 0.02, 1.0), scene.background_albedo)
    skin_uv[~mask] = np.nan
    return FingerSurface(
        height_mm=height,
        normals=normals,
        albedo=albedo,
        mask=mask,
        skin_uv_mm=skin_uv,
        pixel_pitch_mm=pixel_pitch_mm,
        ridge_period_mm=scene.ridge_period_mm,
    )


def _ellipse_arc(t: np.ndarray, radius: np.ndarray, flatten: float) -> np.ndarray:
    """Arc length from 0 to ``t`` along ``z = flatten * sqrt(radius^2 - s^2)``.

    With s = radius sin(angle) the arc length is ``radius * F(angle)``, where
    ``F(a) = integral_0^a sqrt(cos^2 + flatten^2 sin^2)`` depends on the angle alone; it is
    tabulated once and interpolated, which keeps the integrand bounded at the rim.
    """
    angle_end = np.arcsin(np.clip(t / np.maximum(radius, 1e-12), -1.0, 1.0))
    angles = np.linspace(-np.pi / 2, np.pi / 2, 4097)
    speed = np.sqrt(np.cos(angles) ** 2 + (flatten * np.sin(angles)) ** 2)
    table = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(angles))])
    table -= np.interp(0.0, angles, table)
    return radius * np.interp(angle_end, angles, table)


def _row_arc_length(x: np.ndarray, section_radius: np.ndarray, flatten: float) -> np.ndarray:
    return _ellipse_arc(x, section_radius, flatten)


def _meridian_arc_length(y: np.ndarray, tip_centre_y: float, radius: float, flatten: float) -> np.ndarray:
    """Arc length along the top meridian (x = 0) from the start of the tip; linear on the shaft."""
    along_tip = np.clip(y - tip_centre_y, 0.0, radius)
    on_tip = _ellipse_arc(along_tip, np.full_like(along_tip, radius), flatten)
    return np.where(y > tip_centre_y, on_tip, y - tip_centre_y)


def _meridian_slope(y: np.ndarray, tip_centre_y: float, radius: float, flatten: float) -> np.ndarray:
    along_tip = np.clip(y - tip_centre_y, 0.0, radius * (1 - 1e-9))
    return np.where(y > tip_centre_y, -flatten * along_tip / np.sqrt(radius**2 - along_tip**2), 0.0)
