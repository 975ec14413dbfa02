"""The simulator must be as hard as real skin, and its truth must be right."""

import numpy as np

from appliance.config import AppConfig, SceneConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.simulation.finger import make_finger
from appliance.simulation.render import Led, cast_shadow, incident_light, surface_points_mm
from tests.conftest import deep_merge, SMALL_RIG, render_stack


def test_truth_normals_agree_with_truth_height():
    # At a fine pitch central differences of the height approach the analytic normals.
    surface = make_finger((600, 800), 0.015, SceneConfig(finger_width_mm=10.0, tip_offset_mm=1.0))
    gy, gx = np.gradient(surface.height_mm, surface.pixel_pitch_mm)
    numeric = np.dstack([-gx, gy, np.ones_like(gx)])
    numeric /= np.linalg.norm(numeric, axis=2, keepdims=True)
    inner = surface.mask.copy()
    for _ in range(4):
        inner[1:-1, 1:-1] &= inner[:-2, 1:-1] & inner[2:, 1:-1] & inner[1:-1, :-2] & inner[1:-1, 2:]
    angle = np.degrees(np.arccos(np.clip((numeric * surface.normals).sum(axis=2), -1, 1)))
    assert np.median(angle[inner]) < 0.1


def test_ridges_are_spaced_and_sized_like_skin():
    scene = SceneConfig()
    assert 0.4 <= scene.ridge_period_mm <= 0.5
    assert 0.01 <= 2 * scene.ridge_amplitude_mm <= 0.1  # tens of micrometres peak to valley
    surface = make_finger((480, 640), 0.04, scene)
    u = surface.skin_uv_mm[..., 0]
    row = surface.mask.shape[0] * 2 // 3
    on = surface.mask[row]
    assert np.all(np.diff(u[row][on]) > 0)  # u is arc length along the row


def world(extra: dict | None = None) -> SimulatedWorld:
    return SimulatedWorld.from_config(AppConfig(**deep_merge(SMALL_RIG, extra or {})))


def test_frames_show_ambient_noise_speculars_saturation_and_shadows():
    sim = world({"simulator": {"exposure_gain": 1.0, "specular_strength": 0.6}})
    ambient, frames = render_stack(sim)
    full_scale = 2**sim.bit_depth - 1
    mask = sim.surface.mask
    assert 0 < ambient[mask].mean() < 0.1 * full_scale  # room light, dim
    assert (frames == full_scale).any()  # clipping happens
    again = sim.render()
    assert not np.array_equal(again, ambient)  # fresh noise every frame
    # Attached and cast shadows: some finger pixels are dark under each LED.
    for frame in frames:
        assert np.mean(frame[mask] <= ambient[mask] + 3) > 0.005


def test_specular_lobe_brightens_skin_beyond_lambertian():
    matte = world({"simulator": {"reflectance": "lambertian"}})
    shiny = world({"simulator": {"specular_strength": 0.6}})
    led = matte.leds[0]
    diffuse = matte._led_transport(0)
    glossy = shiny._led_transport(0)
    assert glossy.max() > 1.2 * diffuse.max()
    assert np.allclose(glossy[~shiny.surface.mask], diffuse[~matte.surface.mask])  # background matte
    assert led.near


def test_cast_shadows_exist_beyond_attached_shadows():
    sim = world()
    surface = sim.surface
    light, _ = incident_light(surface_points_mm(surface), sim.leds[0])
    facing = np.einsum("hwc,hwc->hw", surface.normals, light) > 0
    blocked = cast_shadow(surface, light)
    # The finger shadows the background on the side away from the LED.
    assert (blocked & facing & ~surface.mask).sum() > 500


def test_leds_off_gives_ambient_only_and_levels_add():
    sim = world({"simulator": {"read_noise_electrons": 0.0, "full_well_electrons": 1e9}})
    sim.all_off()
    dark = sim.render().astype(float)
    sim.set_led(1, 1.0)
    one = sim.render().astype(float)
    sim.set_led(1, 0.5)
    half = sim.render().astype(float)
    lit = sim.surface.mask & (one - dark > 100) & (one < 1000)
    ratio = (half - dark)[lit] / (one - dark)[lit]
    assert abs(np.median(ratio) - 0.5) < 0.01


def test_distant_and_near_models_differ():
    near = Led(position_mm=(20.0, 0.0, 20.0))
    distant = Led(position_mm=(20.0, 0.0, 20.0), near=False)
    points = np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    l_near, e_near = incident_light(points, near)
    l_far, e_far = incident_light(points, distant)
    assert not np.allclose(l_near[0], l_near[1])
    assert np.allclose(l_far[0], l_far[1]) and np.allclose(e_far, 1.0)
    assert e_near[1] > e_near[0]  # the nearer point is brighter
