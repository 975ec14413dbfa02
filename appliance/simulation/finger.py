"""Geometry of the simulated fingertip: height, normals, albedo, skin coordinates, pose.

In its own frame the finger is a capsule flattened in height: an elliptic cylinder
(half-width ``R`` across, half-height ``f R`` towards the pad) along -y that ends in a
half ellipsoid, the tip, towards +y. Its pad faces +z. The pose rolls it about its axis,
pitches its tip towards the camera, and places it in the frame; the camera, looking down
-z orthographically, sees the highest surface along each pixel's ray.

The skin's coordinates are arc lengths: ``u`` around the circumference (along the
cross-section through the point, 0 on the pad's centre line, positive towards the
finger's +x), ``v`` along the pad's centre line (0 where the tip begins, positive towards
the tip). On the cylinder the map is an isometry; on the tip it is what a rolled print
does to it. Each finger identity has a ridge pattern grown in ``(u, v)``
(``ridge_pattern``); the skin is displaced along its normal by the pattern's relief, so
the camera sees ridges at their true spacing on the skin, compressed by the slope.
"""

from __future__ import annotations

import dataclasses
import functools
import threading

import cv2
import numpy as np

from appliance.camera_frame import pixel_grid_mm
from appliance.config import SceneConfig
from appliance.pipeline.ridges import PPI_500_MM, gaussian_blur
from appliance.simulation.ridge_pattern import RidgePattern, make_pattern

# Normals steeper than this (n_z below cos 85 deg) are rim pixels, hidden from an
# orthographic camera in practice; keeping them out of the truth mask avoids infinities.
RIM_MIN_NZ = float(np.cos(np.radians(85.0)))
# The rolled print reaches this far round the finger, nail edge to nail edge: skin whose
# normal tilts more than this from the pad's direction is not in it.
NAIL_EDGE_TILT_DEG = 80.0
# A rolled contact print's ridges fade out where the skin leaves the platen rather than
# stop at a cut (which a minutiae extractor reads as a row of ridge endings): over this
# much skin at the truth print's edge their contrast falls smoothly to white.
ROLLED_EDGE_FADE_MM = 1.0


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
    oil_film : (H, W) float32 or None
        The skin's oil film, about 1 on average (a random field of unit mean over the frame,
        clipped at 0): scales the specular lobe (``specular_strength``); None where it is even.
    """

    height_mm: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    mask: np.ndarray
    pixel_pitch_mm: float
    mirror_reflectance: np.ndarray | None = dataclasses.field(default=None, kw_only=True)
    oil_film: np.ndarray | None = dataclasses.field(default=None, kw_only=True)

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_mm.shape  # type: ignore[return-value]

    @property
    def shape_normals(self) -> np.ndarray:
        """``(H, W, 3)``: the normals of the surface's shape, without fine relief."""
        return self.normals


@dataclasses.dataclass(frozen=True)
class FingerSurface(Surface):
    """The fingertip (and background plane), with the skin coordinates of its ridges.

    Attributes
    ----------
    skin_uv_mm : (H, W, 2) float64
        Arc-length skin coordinates ``(u, v)`` in mm, NaN off the finger.
    relief : (H, W) float32
        The ridge pattern's value at each pixel, in [-1, 1] (1 on a crest), 0 off the finger;
        the skin there stands ``ridge_amplitude_mm * relief`` off the smooth finger.
    smooth_normals : (H, W, 3) float64
        Normals of the finger without its ridges.
    pattern : RidgePattern
    """

    skin_uv_mm: np.ndarray
    relief: np.ndarray
    smooth_normals: np.ndarray
    pattern: RidgePattern

    @property
    def shape_normals(self) -> np.ndarray:
        return self.smooth_normals


@dataclasses.dataclass(frozen=True)
class FingerShape:
    """The finger in its own frame: radius ``R`` across, height ``flatten * R``."""

    radius_mm: float
    flatten: float

    @classmethod
    def of(cls, scene: SceneConfig) -> "FingerShape":
        radius = scene.finger_width_mm / 2.0
        return cls(radius_mm=radius, flatten=scene.finger_height_mm / radius)

    def section_arc(self, angle: np.ndarray) -> np.ndarray:
        """``F(angle) = integral_0^angle sqrt(cos^2 + flatten^2 sin^2)``: arc length per unit
        radius along a cross-section's ellipse (and along the tip's meridian)."""
        return np.interp(angle, *self._arc_table())

    def section_angle(self, arc: np.ndarray) -> np.ndarray:
        """Inverse of ``section_arc``."""
        angles, table = self._arc_table()
        return np.interp(arc, table, angles, left=np.nan, right=np.nan)

    def _arc_table(self) -> tuple[np.ndarray, np.ndarray]:
        angles = np.linspace(-np.pi, np.pi, 8193)
        speed = np.sqrt(np.cos(angles) ** 2 + (self.flatten * np.sin(angles)) ** 2)
        table = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(angles))])
        return angles, table - table[len(angles) // 2]

    def skin_coordinates(self, point: np.ndarray) -> dict[str, np.ndarray]:
        """Skin coordinates of points ``(..., 3)`` on the surface (finger frame), and the
        pieces the surface gradient needs: the section angle ``phi`` and radius ``r``,
        ``dr/dy`` and ``dv/dy`` (0 and 1 on the cylinder)."""
        x, y, z = point[..., 0], point[..., 1], point[..., 2]
        radius, flatten = self.radius_mm, self.flatten
        on_tip = y > 0
        along = np.clip(y, 0.0, radius * (1 - 1e-6))
        section = np.sqrt(radius**2 - along**2)
        phi = np.arctan2(x, z / flatten)
        tip_angle = np.arcsin(along / radius)
        speed = np.sqrt(np.cos(tip_angle) ** 2 + (flatten * np.sin(tip_angle)) ** 2)
        return {
            "u": section * self.section_arc(phi),
            "v": np.where(on_tip, radius * self.section_arc(tip_angle), y),
            "phi": phi,
            "r": section,
            "dr_dy": np.where(on_tip, -along / section, 0.0),
            "dv_dy": np.where(on_tip, speed / np.cos(tip_angle), 1.0),
        }

    def point_at(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Finger-frame points ``(..., 3)`` at skin coordinates; NaN beyond the skin."""
        radius = self.radius_mm
        tip_angle = self.section_angle(np.clip(v, 0.0, None) / radius)
        y = np.where(v > 0, radius * np.sin(tip_angle), v)
        section = np.where(v > 0, radius * np.cos(tip_angle), radius)
        phi = self.section_angle(u / np.maximum(section, 1e-9))
        return np.stack([section * np.sin(phi), y, self.flatten * section * np.cos(phi)], axis=-1)

    def normal_at(self, point: np.ndarray) -> np.ndarray:
        """Unit outward normals ``(..., 3)`` at finger-frame surface points."""
        gradient = np.stack([point[..., 0], np.clip(point[..., 1], 0.0, None), point[..., 2] / self.flatten**2], -1)
        return gradient / np.linalg.norm(gradient, axis=-1, keepdims=True)


def _smooth_noise(shape: tuple[int, int], rng: np.random.Generator, sigma_px: float) -> np.ndarray:
    """Zero-mean, unit-std random field with correlation length ``sigma_px``."""
    field = gaussian_blur(rng.standard_normal(shape).astype(np.float32), sigma_px)
    return (field - field.mean()) / (field.std() + 1e-12)


def pose_rotation(scene: SceneConfig) -> np.ndarray:
    """Finger frame to camera frame: roll about the finger's axis, then pitch about x.

    Positive roll turns the pad towards +x; positive pitch lifts the tip towards the camera.
    """
    roll, pitch = np.radians(scene.roll_deg), np.radians(scene.pitch_deg)
    about_y = np.array([[np.cos(roll), 0, np.sin(roll)], [0, 1, 0], [-np.sin(roll), 0, np.cos(roll)]])
    about_x = np.array([[1, 0, 0], [0, np.cos(pitch), -np.sin(pitch)], [0, np.sin(pitch), np.cos(pitch)]])
    return about_x @ about_y


def pose_origin_mm(shape: tuple[int, int], pixel_pitch_mm: float, scene: SceneConfig) -> np.ndarray:
    """Camera-frame position of the finger frame's origin (where the tip begins, on the axis)."""
    finger = FingerShape.of(scene)
    top_y = (shape[0] - 1) / 2.0 * pixel_pitch_mm
    tip_y = top_y - scene.tip_offset_mm - finger.radius_mm
    return np.array([scene.centre_x_mm, tip_y, scene.apex_height_mm - scene.finger_height_mm])


def _ray_hits(start: np.ndarray, direction: np.ndarray, finger: FingerShape) -> np.ndarray:
    """Largest ray parameter ``t`` where ``start + t direction`` (finger frame) meets the
    capsule, -inf where it misses. ``start`` is ``(H, W, 3)``, ``direction`` ``(3,)``."""
    scale = np.array([1.0, 1.0, 1.0 / finger.flatten])
    a, d = start * scale, direction * scale
    best = np.full(start.shape[:2], -np.inf)
    for axes, keep in (((0, 2), lambda y: y <= 0), ((0, 1, 2), lambda y: y >= 0)):  # cylinder, tip
        axes = list(axes)
        qa = float(np.sum(d[axes] ** 2))
        qb = 2.0 * np.sum(a[..., axes] * d[axes], axis=-1)
        qc = np.sum(a[..., axes] ** 2, axis=-1) - finger.radius_mm**2
        disc = qb**2 - 4 * qa * qc
        t = (-qb + np.sqrt(np.clip(disc, 0.0, None))) / (2 * qa)
        valid = (disc >= 0) & keep(start[..., 1] + t * direction[1])
        best = np.where(valid & (t > best), t, best)
    return best


def make_finger(
    shape: tuple[int, int], pixel_pitch_mm: float, scene: SceneConfig, pattern: RidgePattern | None = None
) -> FingerSurface:
    """Build the fingertip described by ``scene`` on a ``shape`` grid of ``pixel_pitch_mm``.

    ``pattern`` defaults to the one grown for ``scene.finger_id``.
    """
    pattern = pattern if pattern is not None else finger_pattern(scene)
    finger = FingerShape.of(scene)
    rotation = pose_rotation(scene)
    x, y = pixel_grid_mm(shape, pixel_pitch_mm)
    start = np.stack([x, y, np.zeros_like(x)], axis=-1) - pose_origin_mm(shape, pixel_pitch_mm, scene)
    start = start @ rotation  # rows times R: R^T applied to each vector
    direction = rotation.T @ np.array([0.0, 0.0, 1.0])
    t = _ray_hits(start, direction, finger)
    hit = np.isfinite(t)
    point = start + np.where(hit, t, 0.0)[..., None] * direction
    base_height = np.where(hit, t, scene.background_depth_mm)

    skin = finger.skin_coordinates(point)
    smooth_normals = finger.normal_at(point) @ rotation.T
    relief, d_du, d_dv = pattern.sample(np.where(hit, skin["u"], np.nan), np.where(hit, skin["v"], np.nan))
    gradient = _surface_gradient(skin, finger, d_du, d_dv) @ rotation.T
    # Skin displaced by d along its normal is, to first order, the height field raised by
    # d / n_z; the normals are that height field's, differentiated by the chain rule.
    amplitude = scene.ridge_amplitude_mm
    n_z = np.maximum(smooth_normals[..., 2], RIM_MIN_NZ)
    slope_x = -smooth_normals[..., 0] / n_z
    slope_y = -smooth_normals[..., 1] / n_z
    stretch_drow, stretch_dx = np.gradient(1.0 / n_z, pixel_pitch_mm)
    relief_dx = gradient[..., 0] + gradient[..., 2] * slope_x
    relief_dy = gradient[..., 1] + gradient[..., 2] * slope_y
    dz_dx = slope_x + amplitude * (relief_dx / n_z + relief * stretch_dx)
    dz_dy = slope_y + amplitude * (relief_dy / n_z - relief * stretch_drow)
    normals = np.stack([-dz_dx, -dz_dy, np.ones_like(dz_dx)], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)

    mask = hit & (smooth_normals[..., 2] > RIM_MIN_NZ) & (normals[..., 2] > RIM_MIN_NZ)
    height = np.where(mask, base_height + amplitude * relief / n_z, scene.background_depth_mm)
    flat = np.array([0.0, 0.0, 1.0])
    normals = np.where(mask[..., None], normals, flat)
    smooth_normals = np.where(mask[..., None], smooth_normals, flat)
    relief = np.where(mask, relief, 0.0).astype(np.float32)

    rng = np.random.default_rng(scene.seed)
    mottling = _smooth_noise(shape, rng, sigma_px=1.5 / pixel_pitch_mm)
    speckle = _smooth_noise(shape, rng, sigma_px=0.6)
    # Valleys are slightly darker (sweat pores and shading of the furrows' walls).
    ridge_tint = 0.05 * relief
    albedo_skin = scene.albedo * (1.0 + scene.albedo_variation * (0.8 * mottling + 0.2 * speckle) + ridge_tint)
    albedo = np.where(mask, np.clip(albedo_skin, 0.02, 1.0), scene.background_albedo)
    # Sebum lies on the skin in patches a few millimetres across: the lobe's strength
    # varies over the finger, so no one lobe fits every pixel.
    oil_film = np.clip(1.0 + scene.specular_variation * _smooth_noise(shape, rng, sigma_px=2.0 / pixel_pitch_mm),
                       0.0, None).astype(np.float32)
    skin_uv = np.stack([skin["u"], skin["v"]], axis=-1)
    skin_uv[~mask] = np.nan
    return FingerSurface(
        height_mm=height,
        normals=normals,
        albedo=albedo,
        mask=mask,
        skin_uv_mm=skin_uv,
        pixel_pitch_mm=pixel_pitch_mm,
        oil_film=oil_film,
        relief=relief,
        smooth_normals=smooth_normals,
        pattern=pattern,
    )


def _surface_gradient(skin: dict[str, np.ndarray], finger: FingerShape, d_du: np.ndarray, d_dv: np.ndarray) -> np.ndarray:
    """Surface gradient ``(H, W, 3)`` (finger frame, 1/mm) of the relief ``h(u, v)``.

    With the surface parametrised by section angle and y, ``P(phi, y)``, the gradient is
    ``J G^-1 (dh/dphi, dh/dy)`` for the Jacobian ``J = [P_phi, P_y]`` and metric
    ``G = J^T J``.
    """
    phi, r, dr_dy, flatten = skin["phi"], skin["r"], skin["dr_dy"], finger.flatten
    p_phi = np.stack([r * np.cos(phi), np.zeros_like(phi), -flatten * r * np.sin(phi)], axis=-1)
    p_y = np.stack([dr_dy * np.sin(phi), np.ones_like(phi), flatten * dr_dy * np.cos(phi)], axis=-1)
    du_dphi = r * np.sqrt(np.cos(phi) ** 2 + (flatten * np.sin(phi)) ** 2)
    du_dy = dr_dy * finger.section_arc(phi)
    dh_dphi = d_du * du_dphi
    dh_dy = d_du * du_dy + d_dv * skin["dv_dy"]
    g11 = np.sum(p_phi**2, axis=-1)
    g12 = np.sum(p_phi * p_y, axis=-1)
    g22 = np.sum(p_y**2, axis=-1)
    det = np.maximum(g11 * g22 - g12**2, 1e-12)
    a = (g22 * dh_dphi - g12 * dh_dy) / det
    b = (-g12 * dh_dphi + g11 * dh_dy) / det
    return a[..., None] * p_phi + b[..., None] * p_y


_pattern_lock = threading.Lock()


@functools.lru_cache(maxsize=16)
def _pattern(identity: int, pattern_class: str, period_range_mm: tuple[float, float]) -> RidgePattern:
    return make_pattern(identity, pattern_class=None if pattern_class == "auto" else pattern_class,
                        period_range_mm=period_range_mm)


def finger_pattern(scene: SceneConfig) -> RidgePattern:
    """The ridge pattern of the scene's finger identity (grown once per identity, even
    when several threads ask at once)."""
    with _pattern_lock:
        return _pattern(scene.finger_id, scene.pattern_class, tuple(scene.ridge_period_range_mm))


@dataclasses.dataclass(frozen=True)
class TruthPrint:
    """The finger's rolled print: its skin laid flat, nail edge to nail edge.

    Attributes
    ----------
    image : (h, w) uint8
        500 ppi, ridges dark on white, an impression as a contact print is: tip up, the
        skin as it lay on the platen, mirrored from a view of the pad (the finger's +u
        side, towards the camera's +x, to the left), fading to white over the last
        ``ROLLED_EDGE_FADE_MM``; 255 off the print.
    mask : (h, w) bool
    period_mm : (h, w) float32
        The ridge period on the skin at each pixel.
    u0_mm, v0_mm : float
        Skin coordinates of pixel (0, 0); columns step -``pitch_mm`` in u, rows -``pitch_mm`` in v.
    pitch_mm : float
    """

    image: np.ndarray
    mask: np.ndarray
    period_mm: np.ndarray
    u0_mm: float
    v0_mm: float
    pitch_mm: float


def truth_print(scene: SceneConfig, pattern: RidgePattern | None = None) -> TruthPrint:
    """The rolled truth print of the scene's finger; it depends on the finger, not the pose.

    It covers the skin whose normal is within ``NAIL_EDGE_TILT_DEG`` of the pad's direction
    and that lies within ``distal_phalanx_length_mm`` (along the pad's centre line) of the
    tip's edge.
    """
    pattern = pattern if pattern is not None else finger_pattern(scene)
    finger = FingerShape.of(scene)
    u_grid, v_grid = pattern.coordinates()
    u = np.arange(u_grid[0], u_grid[-1], PPI_500_MM)
    v = np.arange(v_grid[0], v_grid[-1], -PPI_500_MM)
    uu, vv = np.meshgrid(u, v)
    point = finger.point_at(uu, vv)
    on_skin = np.isfinite(point).all(axis=-1)
    normal = finger.normal_at(np.nan_to_num(point))
    in_roll = on_skin & (normal[..., 2] > np.cos(np.radians(NAIL_EDGE_TILT_DEG)))
    tip_edge = vv[:, len(u) // 2][in_roll[:, len(u) // 2]].max()
    mask = in_roll & (vv >= tip_edge - scene.distal_phalanx_length_mm)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    crop = np.s_[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    relief = pattern.sample(uu[crop], vv[crop])[0]
    inside_mm = cv2.distanceTransform(np.pad(mask[crop], 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] * PPI_500_MM
    fade = np.clip(inside_mm / ROLLED_EDGE_FADE_MM, 0.0, 1.0)
    fade = fade * fade * (3.0 - 2.0 * fade)
    image = np.where(mask[crop], np.clip(255.0 - fade * (127.0 + 100.0 * relief), 0, 255), 255).astype(np.uint8)
    # Laid out on the skin's grid (columns along +u), then mirrored into an impression.
    impression = np.s_[:, ::-1]
    return TruthPrint(
        image=np.ascontiguousarray(image[impression]),
        mask=np.ascontiguousarray(mask[crop][impression]),
        period_mm=np.ascontiguousarray(pattern.period_at(uu[crop], vv[crop])[impression]),
        u0_mm=float(u[cols[-1]]),
        v0_mm=float(v[rows[0]]),
        pitch_mm=PPI_500_MM,
    )
