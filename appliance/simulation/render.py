"""Reflectance, cast shadows and the sensor of the simulated rig.

``light_transport`` gives the noiseless radiance of the scene under one LED (it is what
a physically honest camera would integrate); ``expose`` turns radiance into raw sensor
values with shot and read noise, quantisation and clipping.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from appliance.config import SceneConfig
from appliance.hk_study import PARAMETER_SETS
from appliance.hk_study import render as render_hk
from appliance.camera_frame import pixel_grid_mm
from appliance.simulation.finger import Surface

VIEW = np.array([0.0, 0.0, 1.0])


@dataclasses.dataclass(frozen=True)
class Led:
    """An LED of the ring in the camera frame.

    ``position_mm`` for a near LED; for a distant one only its direction matters and the
    light arrives parallel from ``position_mm / |position_mm|``. ``emitter_radius_mm`` is
    the radius of the LED's glowing disc: diffuse shading treats the LED as a point, but a
    mirror shows the disc, so a chrome sphere's highlight is a blob, not a single pixel.
    """

    position_mm: tuple[float, float, float]
    intensity: float = 1.0
    anisotropy: float = 0.0
    near: bool = True
    emitter_radius_mm: float = 3.0

    @property
    def direction(self) -> np.ndarray:
        p = np.asarray(self.position_mm, dtype=float)
        return p / np.linalg.norm(p)


def surface_points_mm(surface: Surface) -> np.ndarray:
    """3D points ``(H, W, 3)`` of the visible surface, mm."""
    x, y = pixel_grid_mm(surface.shape, surface.pixel_pitch_mm)
    return np.stack([x, y, surface.height_mm], axis=-1)


# The near-light model is written here once more, on purpose, rather than taken from
# appliance.pipeline.lights: the simulator is the pipeline's referee, and a mistake shared
# by both would never show up against the ground truth.
def incident_light(points_mm: np.ndarray, led: Led) -> tuple[np.ndarray, np.ndarray]:
    """Unit light vectors toward the LED ``(..., 3)`` and irradiance factor ``(...)``.

    The irradiance factor is 1 for a distant LED; for a near one it is the inverse-square
    falloff normalised to the origin, ``(|P| / |P - X|)^2``, times the emission lobe
    ``(a . -l)^mu`` about the LED's axis ``a``, which points at the origin.
    """
    if not led.near:
        light = np.broadcast_to(led.direction, points_mm.shape)
        return light, np.full(points_mm.shape[:-1], led.intensity)
    position = np.asarray(led.position_mm, dtype=float)
    to_led = position - points_mm
    distance = np.linalg.norm(to_led, axis=-1)
    light = to_led / distance[..., None]
    falloff = (np.linalg.norm(position) / distance) ** 2
    axis = -position / np.linalg.norm(position)
    emission = np.clip(-(light @ axis), 0.0, None) ** led.anisotropy
    return light, led.intensity * falloff * emission


def cast_shadow(surface: Surface, light: np.ndarray, *, max_steps: int = 96) -> np.ndarray:
    """True where the path from the surface toward the light is blocked, ``(H, W)`` bool.

    Marches each pixel's ray over the height field with steps that start at a pixel
    (thin ridges shadow their neighbours) and grow geometrically (the finger's body shadows
    the background far away).
    """
    height = surface.height_mm.astype(np.float32)
    pitch = surface.pixel_pitch_mm
    rows, cols = surface.shape
    col_grid, row_grid = np.meshgrid(np.arange(cols, dtype=np.float32), np.arange(rows, dtype=np.float32))
    horizontal = np.hypot(light[..., 0], light[..., 1])
    horizontal = np.maximum(horizontal, 1e-6)
    # Per horizontal pixel travelled: column, row and height change of the ray.
    dcol = (light[..., 0] / horizontal).astype(np.float32)
    drow = (-light[..., 1] / horizontal).astype(np.float32)
    dz = (light[..., 2] / horizontal * pitch).astype(np.float32)
    top = float(height.max())
    blocked = np.zeros(surface.shape, dtype=bool)
    travelled, step = 0.0, 0.75
    for _ in range(max_steps):
        travelled += step
        step = min(step * 1.08, 16.0)
        ray_z = height + dz * travelled
        if float(ray_z.min()) > top:
            break
        sampled = cv2.remap(
            height,
            col_grid + dcol * travelled,
            row_grid + drow * travelled,
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # A margin of a fifth of a pixel in height keeps a smooth surface from shadowing itself.
        blocked |= sampled > ray_z + 0.2 * pitch
    return blocked


def mirror_reflection(
    surface: Surface, led: Led, points_mm: np.ndarray, light: np.ndarray, irradiance: np.ndarray
) -> np.ndarray:
    """Radiance ``(H, W)`` float64 of the LED's disc as a mirror-like surface reflects it.

    A pixel sees the LED where its reflected view ray ``r = 2 (n . v) n - v`` points
    within the disc's angular radius of the light vector. The disc's radiance follows from
    the irradiance it gives: in units where a white Lambertian surface under irradiance E
    has radiance E, a disc of radius ``a`` at distance ``d`` has radiance ``E (d / a)^2``.
    Edges are anti-aliased by the pixel's coverage, estimated from how fast the angle to
    the LED changes per pixel, so that highlight centroids are sub-pixel accurate.

    Parameters
    ----------
    surface : Surface with ``mirror_reflectance``
    led : Led with ``emitter_radius_mm > 0``
    points_mm, light, irradiance : (H, W, 3), (H, W, 3), (H, W)
        The surface points and ``incident_light`` there.
    """
    position = np.asarray(led.position_mm, dtype=float)
    distance = np.linalg.norm(position - points_mm, axis=-1) if led.near else np.linalg.norm(position)
    cos_view = surface.normals[..., 2]
    reflected = 2.0 * cos_view[..., None] * surface.normals - VIEW
    angle = np.arccos(np.clip(np.einsum("hwc,hwc->hw", reflected, light), -1.0, 1.0))
    angular_radius = np.arctan(led.emitter_radius_mm / distance)
    angle_per_pixel = np.maximum(np.hypot(*np.gradient(angle)), 1e-9)
    coverage = np.clip(0.5 + (angular_radius - angle) / angle_per_pixel, 0.0, 1.0)
    disc_radiance = irradiance * (distance / led.emitter_radius_mm) ** 2
    return surface.mirror_reflectance * coverage * disc_radiance * (cos_view > 0)


def light_transport(surface: Surface, led: Led, scene: SceneConfig) -> np.ndarray:
    """Noiseless radiance ``(H, W)`` float32 under one LED at full level.

    Lambertian diffuse term, plus with ``reflectance`` hk the HK model's epidermal single
    scattering (both blurred by subsurface scattering), a Blinn-Phong specular lobe of the
    skin's oil film, the LED's mirror image where the surface has a
    ``mirror_reflectance``, attached and cast shadows; all as the camera images it, through
    its lens and over its pixels' area (``camera_blur_px``; the surface itself is sampled
    at one point per pixel). Radiance is in units where a white Lambertian
    surface facing a distant LED of intensity 1 gives 1.
    """
    points = surface_points_mm(surface)
    light, irradiance = incident_light(points, led)
    cos_incidence = np.einsum("hwc,hwc->hw", surface.normals, light)
    lit = cos_incidence > 0
    if scene.cast_shadows:
        lit &= ~cast_shadow(surface, light)
    diffuse = surface.albedo * np.clip(cos_incidence, 0.0, None) * irradiance * lit
    if scene.reflectance.startswith("hk"):
        diffuse = diffuse + epidermal_single_scattering(surface, light, scene) * irradiance * lit
    if scene.subsurface_blur_mm > 0:
        diffuse = subsurface_blur(diffuse, surface.shape_normals, scene.subsurface_blur_mm / surface.pixel_pitch_mm)
    radiance = diffuse
    if scene.reflectance.endswith("+specular") and scene.specular_strength > 0:
        half = light + VIEW
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        cos_half = np.clip(np.einsum("hwc,hwc->hw", surface.normals, half), 0.0, None)
        specular = scene.specular_strength * cos_half**scene.specular_shininess * irradiance * lit
        if surface.oil_film is not None:
            specular = specular * surface.oil_film
        # The background is matte; only skin carries the oil film.
        radiance = radiance + specular * surface.mask
    if surface.mirror_reflectance is not None:
        radiance = radiance + mirror_reflection(surface, led, points, light, irradiance) * lit
    radiance = radiance.astype(np.float32)
    if scene.camera_blur_px > 0:
        radiance = cv2.GaussianBlur(radiance, (0, 0), scene.camera_blur_px)
    return radiance


# Where the skin turns further from the camera than this, its blur across the slope is
# taken as this narrow: a line of zero width would leave the remapping nothing to sample.
_MIN_BLUR_NZ = 0.05
# Gauss-Hermite nodes and weights: five samples of a line reproduce a Gaussian blur along
# it (its moments up to the ninth).
_LINE_NODES, _LINE_WEIGHTS = np.polynomial.hermite_e.hermegauss(5)
_LINE_WEIGHTS = _LINE_WEIGHTS / _LINE_WEIGHTS.sum()
# Variances of the isotropic blurs (shares of sigma^2) between which each pixel's own is
# interpolated: a blend of two blurred images has the blend of their variances.
_BLUR_VARIANCES = np.linspace(0.0, 1.0, 5)


def subsurface_blur(diffuse: np.ndarray, normals: np.ndarray, sigma_px: float) -> np.ndarray:
    """Diffuse radiance ``(H, W)`` spread by subsurface scattering, float64.

    Light diffuses through the skin over ``sigma_px`` (the Gaussian's sigma, in pixels of
    the reference plane) *along the skin*, so the camera sees that spread foreshortened:
    ``sigma`` along the level direction of the surface, ``sigma * n_z`` across its slope.
    A blur of the image alike in every direction would spread the steep sides' ridges over
    three times as much skin at 70 degrees, and bias the normals found there towards the
    camera by a degree. The covariance ``sigma^2 (I - m m^T)`` (``m`` the normal's image-plane
    part, of ``normals`` (H, W, 3): the smooth surface's, not the ridges') is an isotropic
    blur of ``sigma * n_z`` (interpolated in variance between a few) followed by one along
    the level direction of ``sigma * |m|`` (five samples along it).
    """
    image = diffuse.astype(np.float32)
    nz = np.clip(normals[..., 2], _MIN_BLUR_NZ, 1.0).astype(np.float32)
    # Each pixel's place among the variances; its share of one falls linearly to 0 a step away.
    position = nz**2 * np.float32(len(_BLUR_VARIANCES) - 1)
    isotropic = np.zeros_like(image)
    for index, variance in enumerate(_BLUR_VARIANCES):
        share = np.clip(1 - np.abs(position - np.float32(index)), 0, 1)
        blurred = image if variance == 0 else cv2.GaussianBlur(image, (0, 0), float(np.sqrt(variance) * sigma_px))
        isotropic += share * blurred
    # The level direction in (column, row) order (the image's rows run down, y up) is
    # (n_y, n_x), across the image-plane normal (n_x, -n_y); its length is |m|.
    step_col = (sigma_px * normals[..., 1]).astype(np.float32)
    step_row = (sigma_px * normals[..., 0]).astype(np.float32)
    rows, cols = np.indices(image.shape, dtype=np.float32)
    blurred = np.zeros_like(image)
    for node, weight in zip(_LINE_NODES, _LINE_WEIGHTS):
        sampled = cv2.remap(isotropic, cols + np.float32(node) * step_col, rows + np.float32(node) * step_row,
                            interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        blurred += np.float32(weight) * sampled
    return blurred.astype(float)


def camera_resolved(normals: np.ndarray, albedo: np.ndarray, mask: np.ndarray, blur_px: float) -> np.ndarray:
    """Unit normals ``(H, W, 3)`` float64 as a camera blurred by ``blur_px`` (Gaussian
    sigma, pixels) can resolve them: the direction of the blur of ``albedo * normals``
    (``(H, W)``, ``(H, W, 3)``), of the surface on ``mask`` (H, W) only (the background
    beyond the finger's rim is no part of its shape).

    A pixel's radiance is the blur of ``rho n . l``, linear in ``rho n``, so this is what
    an ideal photometric stereo recovers; ridge detail finer than the blur is no one's to
    find, and a figure against the normals at single points would count it as error.
    """
    if blur_px <= 0:
        return normals
    inside = (normals * (albedo * mask)[..., None]).astype(np.float32)
    blurred = cv2.GaussianBlur(inside, (0, 0), blur_px).astype(float)
    length = np.linalg.norm(blurred, axis=-1, keepdims=True)
    return np.where(length > 0, blurred / np.where(length > 0, length, 1.0), normals)


def epidermal_single_scattering(surface: Surface, light: np.ndarray, scene: SceneConfig) -> np.ndarray:
    """The single-scattering term of HK Model 1 on the skin, ``(H, W)`` float64.

    ``sigma_q / sigma_t * HG(cos psi) * cos_i / (cos_i + cos_r) * (1 - exp(...))`` with the
    configured parameter set and sigma_q, per unit irradiance; 0 in attached shadow and
    on the background, which is matte paper, not skin. ``light`` is ``(H, W, 3)``.
    """
    skin = surface.mask
    count = int(skin.sum())
    scattered = np.zeros(surface.shape)
    scattered[skin] = render_hk(
        surface.normals[skin],
        np.zeros(count),  # the Lambertian part is the caller's
        np.full(count, scene.hk_sigma_q),
        light[skin][:, None, :],
        params=PARAMETER_SETS[scene.hk_parameter_set],
        model=1,
    )[:, 0]
    return scattered


def ambient_radiance(surface: Surface, scene: SceneConfig) -> np.ndarray:
    """Room light ``(H, W)`` float32 in full-scale units: soft, from above, uneven."""
    rows, cols = surface.shape
    gradient = np.linspace(0.7, 1.3, cols, dtype=np.float32)[None, :].repeat(rows, axis=0)
    skylight = 0.5 + 0.5 * surface.normals[..., 2]
    return (scene.ambient_level * gradient * skylight * surface.albedo / scene.albedo).astype(np.float32)


def expose(
    full_scale_fraction: np.ndarray,
    *,
    bit_depth: int,
    scene: SceneConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Raw sensor values from light in full-scale units, with noise, quantisation, clipping.

    Returns ``(H, W)`` uint8 for 8-bit sensors, else uint16 holding ``bit_depth`` bits.
    """
    electrons = np.clip(full_scale_fraction, 0.0, None) * scene.full_well_electrons
    noisy = electrons + rng.standard_normal(electrons.shape, dtype=np.float32) * np.sqrt(
        electrons + scene.read_noise_electrons**2
    )
    full_scale = 2**bit_depth - 1
    values = np.rint(noisy / scene.full_well_electrons * full_scale)
    return np.clip(values, 0, full_scale).astype(np.uint8 if bit_depth == 8 else np.uint16)
