"""The skin's specular lobe, measured inside the specular cone and taken out of the values."""

import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline import specular_lobe
from appliance.pipeline.evaluate import accuracy_figures
from appliance.pipeline.lambertian import RejectionSettings, solve_lambertian
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from appliance.reconstruction.inputs import rig_lights
from tests.conftest import render_stack

CONE_DEG = RejectionSettings().specular_cone_deg


def ring_of_lights(count: int = 7, zenith_deg: float = 40.0) -> np.ndarray:
    azimuth = np.linspace(0, 2 * np.pi, count, endpoint=False)
    zenith = np.radians(zenith_deg)
    return np.stack([np.sin(zenith) * np.cos(azimuth), np.sin(zenith) * np.sin(azimuth),
                     np.full(count, np.cos(zenith))], axis=1).astype(np.float32)


def skin_pixels(count: int, rng: np.random.Generator, max_tilt_deg: float = 60.0) -> np.ndarray:
    tilt = np.radians(max_tilt_deg) * np.sqrt(rng.uniform(0, 1, count))
    azimuth = rng.uniform(0, 2 * np.pi, count)
    return np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)], axis=1)


def rendered(normals: np.ndarray, lights: np.ndarray, *, albedo: float, strength: float, exponent: float,
             noise: float = 0.002, noise_seed: int = 9) -> np.ndarray:
    """``(K, N)`` values of Lambertian skin with a Blinn-Phong lobe, and noise (the same
    noise for the same seed, whatever the lobe)."""
    rng = np.random.default_rng(noise_seed)
    diffuse = albedo * np.clip(lights @ normals.T, 0, None)
    cosine = specular_lobe.half_vector_cosines(normals, lights.astype(np.float64))
    values = diffuse + strength * np.clip(cosine, 0, None) ** exponent * (diffuse > 0)
    return np.clip(values + rng.normal(0, noise, values.shape), 0, None).astype(np.float32)


def angles_deg(normals: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(normals * truth, axis=1), -1, 1)))


def measured(strength: float, seed: int):
    """Rendered pixels (``rendered``, exponent 40) under a ring of seven lights, their truth,
    robust solve and the lobe fitted inside its cone (or None)."""
    lights, truth = ring_of_lights(), skin_pixels(60_000, np.random.default_rng(seed))
    values = rendered(truth, lights, albedo=0.5, strength=strength, exponent=40.0)
    solution = solve_lambertian(values, np.zeros(values.shape, dtype=bool), lights, dark_floor=0.01)
    angles, excess = specular_lobe.excess_in_cone(values, np.zeros(values.shape, dtype=bool), np.float32(0.01),
                                                  lights, np.float32(1.0), solution, cone_deg=CONE_DEG)
    assert len(angles) > 10_000  # values to measure, whether they show a lobe or not
    lobe = specular_lobe.fit_lobe(angles, excess, cone_deg=CONE_DEG, albedo=float(np.median(solution.albedo)))
    return lights, truth, values, solution, lobe


def test_the_lobe_inside_the_cone_is_measured_and_taken_out():
    lights, truth, values, first, lobe = measured(strength=0.3, seed=3)
    clipped = np.zeros(values.shape, dtype=bool)
    assert lobe is not None
    # Measured 40.7 and 0.290 (0.58 of the albedo).
    assert lobe.exponent == pytest.approx(40.0, rel=0.1)
    assert lobe.strength == pytest.approx(0.3, rel=0.1)
    assert lobe.peak_over_albedo == pytest.approx(0.6, rel=0.1)
    cleaned = specular_lobe.without_lobe(values, first.normals, lights, np.float32(1.0), lobe)
    assert cleaned.dtype == values.dtype and (cleaned >= 0).all()
    second = solve_lambertian(cleaned, clipped, lights, dark_floor=0.01)
    matte = solve_lambertian(rendered(truth, lights, albedo=0.5, strength=0.0, exponent=40.0), clipped, lights,
                             dark_floor=0.01)
    before, after, floor = (angles_deg(solution.normals, truth).mean() for solution in (first, second, matte))
    # Measured 0.55 -> 0.31 degrees mean, the same pixels without a lobe 0.28 (the noise):
    # the values just outside the cone had tilted the normals towards their LEDs.
    assert before > floor + 0.2 and after < floor + 0.05, (before, after, floor)


def test_matte_skin_shows_no_lobe():
    assert measured(strength=0.0, seed=4)[-1] is None


def test_per_pixel_lights_give_the_shared_lights_cosines():
    rng = np.random.default_rng(5)
    lights, normals = ring_of_lights(), skin_pixels(100, rng)
    per_pixel = np.broadcast_to(lights.T[:, :, None], (3, len(lights), len(normals))).copy()
    np.testing.assert_allclose(specular_lobe.half_vector_cosines(normals, per_pixel),
                               specular_lobe.half_vector_cosines(normals, lights), atol=1e-6)


@pytest.mark.parametrize("light_model", ["distant", "near"])
def test_an_oily_finger_is_solved_as_matte_skin_is(light_model):
    # bench.reconstruct's oily finger (a lobe twice the default's, clipped highlights).
    config = AppConfig(rig={"light_model": light_model}, simulator={"specular_strength": 0.5, "exposure_gain": 1.1})
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    truth = world.ground_truth()
    lights = rig_lights(config, list(range(1, len(world.leds) + 1)))

    def mean_error(**settings) -> tuple[float, dict]:
        result = reconstruct(frames, lights, bit_depth=world.bit_depth, ambient=ambient,
                             pixel_pitch_mm=config.rig.pixel_pitch_mm, settings=ReconstructionSettings(**settings))
        return accuracy_figures(result.normals, result.depth, result.mask, truth)["mean_angular_error_deg"], result.figures

    with_lobe, figures = mean_error()
    without, plain_figures = mean_error(specular_lobe=False)
    assert plain_figures["specular_lobe"] is None
    # The simulator's lobe: Blinn-Phong, exponent 40, its strength in patches (measured
    # 37.2 and 37.3).
    assert 30 < figures["specular_lobe"]["exponent"] < 50, figures["specular_lobe"]
    # Measured 1.31 -> 0.99° (distant) and 1.18 -> 0.99° (near).
    assert with_lobe < without - 0.15, (with_lobe, without)


def test_the_lobe_is_measured_on_the_normals_every_pixel_gets():
    # measured_lobe solves a sparse subset of the pixels: each pixel's solve is its own, so
    # they get exactly the normals of a solve of every pixel.
    rng = np.random.default_rng(6)
    lights, truth = ring_of_lights(), skin_pixels(80_000, rng)
    values = rendered(truth, lights, albedo=0.5, strength=0.3, exponent=40.0)
    clipped = values > 0.6
    every = solve_lambertian(values, clipped, lights, dark_floor=0.01)
    sparse = solve_lambertian(values[:, ::7], clipped[:, ::7], lights, dark_floor=0.01)
    np.testing.assert_array_equal(sparse.scaled_normals, every.scaled_normals[::7])
    np.testing.assert_array_equal(sparse.valid, every.valid[:, ::7])
    # Near lights: each pixel its own directions.
    own = lights.T[:, :, None] * (1 + 0.01 * rng.standard_normal((1, 1, len(truth))))
    own = (own / np.linalg.norm(own, axis=0, keepdims=True)).astype(np.float32)
    every = solve_lambertian(values, clipped, own, dark_floor=0.01)
    sparse = solve_lambertian(values[:, ::7], clipped[:, ::7], np.ascontiguousarray(own[:, :, ::7]), dark_floor=0.01)
    np.testing.assert_array_equal(sparse.scaled_normals, every.scaled_normals[::7])


def test_clipped_highlights_make_the_lobe_weaker_not_stronger():
    # A third of the values inside the cone clipped, and left out (excess_in_cone): the
    # lobe comes out weaker and broader (measured 0.22 for 0.3, exponent 34.3 for 40), so
    # less is taken out than the highlights hold, never more.
    lights, truth = ring_of_lights(), skin_pixels(60_000, np.random.default_rng(3))
    values = rendered(truth, lights, albedo=0.5, strength=0.3, exponent=40.0)
    clipped = values >= 0.6
    values = np.minimum(values, 0.6)
    solution = solve_lambertian(values, clipped, lights, dark_floor=0.01)
    angles, excess = specular_lobe.excess_in_cone(values, clipped, np.float32(0.01), lights, np.float32(1.0),
                                                  solution, cone_deg=CONE_DEG)
    lobe = specular_lobe.fit_lobe(angles, excess, cone_deg=CONE_DEG, albedo=float(np.median(solution.albedo)))
    assert 0.15 < lobe.strength < 0.3 and 25 < lobe.exponent < 40, lobe
