"""The simulator must be as hard as real skin, and its truth must be right."""

import dataclasses
import threading
import time

import cv2
import numpy as np
import pytest

from appliance.config import AppConfig, SceneConfig
from appliance.hardware.simulated import SimulatedCamera, SimulatedWorld
from appliance.interchange import nbis_engine
from appliance.pipeline.quality import block_figures
from appliance.simulation.finger import ROLLED_EDGE_FADE_MM, finger_pattern, make_finger, truth_print
from appliance.simulation.ridge_pattern import RidgePattern, orientation_field, singular_bends
from appliance.simulation.render import (Led, camera_resolved, cast_shadow, incident_light, subsurface_blur,
                                        surface_points_mm)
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
    low, high = scene.ridge_period_range_mm
    assert 0.38 <= low < high <= 0.56
    assert 0.01 <= 2 * scene.ridge_amplitude_mm <= 0.1  # tens of micrometres peak to valley
    surface = make_finger((480, 640), 0.04, scene)
    u = surface.skin_uv_mm[..., 0]
    row = surface.mask.shape[0] * 2 // 3
    on = surface.mask[row]
    assert np.all(np.diff(u[row][on]) > 0)  # u is arc length along the row
    # Measured on the rolled truth print, the spacing follows the period field.
    truth = truth_print(scene, surface.pattern)
    blocks = block_figures(truth.image, truth.mask, pitch_mm=truth.pitch_mm)
    usable = blocks.usable
    assert usable.sum() > 40
    periods = blocks.period_mm[usable]
    assert low * 0.95 < periods.min() and periods.max() < high * 1.05
    expected = truth.period_mm[blocks.centres_px[usable, 0], blocks.centres_px[usable, 1]]
    assert np.median(np.abs(periods / expected - 1)) < 0.04


def _stripes(period_mm: float) -> RidgePattern:
    """A pattern of straight ridges along v at one period: spacing along u is the period."""
    template = finger_pattern(SceneConfig())
    u, _ = template.coordinates()
    relief = np.cos(2 * np.pi * u / period_mm)[None, :].repeat(template.relief.shape[0], axis=0)
    return dataclasses.replace(template, relief=relief.astype(np.float32))


def _crossing_spacing(position: np.ndarray, values: np.ndarray) -> float:
    """Mean distance between successive zero crossings of ``values`` along ``position``."""
    index = np.flatnonzero(np.signbit(values[1:]) != np.signbit(values[:-1]))
    fraction = values[index] / (values[index] - values[index + 1])
    crossings = position[index] + fraction * (position[index + 1] - position[index])
    assert crossings.size >= 8
    return float((crossings[-1] - crossings[0]) / (crossings.size - 1))


def test_ridges_keep_their_spacing_along_the_skin_and_are_compressed_by_the_slope():
    period = 0.45
    pitch = 0.01
    # A strip across the finger's cylinder, the tip beyond the top edge: rows are lines of constant v.
    scene = SceneConfig(tip_offset_mm=-10.0)
    surface = make_finger((200, 1700), pitch, scene, pattern=_stripes(period))
    row = 100
    on = surface.mask[row]
    x = np.flatnonzero(on) * pitch
    z = surface.height_mm[row, on]
    n_z = surface.smooth_normals[row, on, 2]
    for low, high in ((0.95, 1.01), (0.3, 0.7)):  # the top of the finger, a steep side
        window = (n_z > low) & (n_z <= high) & (x > x.mean())
        xs, zs = x[window], z[window]
        smooth = np.polyval(np.polyfit(xs - xs.mean(), zs, 4), xs - xs.mean())
        ridges = (zs - smooth) * n_z[window]  # relief along the normal
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs), np.diff(smooth)))])
        skin_period = 2 * _crossing_spacing(arc, ridges)
        image_period = 2 * _crossing_spacing(xs, ridges)
        assert abs(skin_period / period - 1) < 0.03, (low, skin_period)
        # The camera sees the spacing shrunk by the cosine of the slope.
        assert abs(image_period / (period * np.mean(n_z[window])) - 1) < 0.1, (low, image_period)
        # Ridges stand off the skin by the same amount on the steep side as on top.
        amplitude = scene.ridge_amplitude_mm
        assert 0.8 * amplitude < np.percentile(np.abs(ridges), 95) < 1.1 * amplitude
    assert image_period < 0.7 * period


def test_each_finger_id_has_its_own_pattern_and_the_truth_print_ignores_the_pose():
    first, second = SceneConfig(finger_id=3), SceneConfig(finger_id=4)
    a, b = truth_print(first), truth_print(second)
    rolled = truth_print(first.model_copy(update={"roll_deg": 20.0, "pitch_deg": 10.0, "centre_x_mm": 2.0}))
    assert np.array_equal(a.image, rolled.image)
    shape = tuple(min(p, q) for p, q in zip(a.image.shape, b.image.shape))
    # Away from the edge, where both prints fade alike to white.
    fade_px = int(np.ceil(ROLLED_EDGE_FADE_MM / a.pitch_mm))
    inner = [cv2.erode(p.mask.astype(np.uint8), np.ones((2 * fade_px + 1,) * 2, np.uint8)) > 0 for p in (a, b)]
    both = inner[0][: shape[0], : shape[1]] & inner[1][: shape[0], : shape[1]]
    same = a.image[: shape[0], : shape[1]][both].astype(float)
    other = b.image[: shape[0], : shape[1]][both].astype(float)
    assert abs(np.corrcoef(same, other)[0, 1]) < 0.2
    # 500 ppi, ridges dark on white, and the print spans nail edge to nail edge.
    assert a.pitch_mm == 25.4 / 500 and a.image.dtype == np.uint8
    assert (a.image[~a.mask] == 255).all() and np.median(a.image[a.mask]) < 200
    width_mm = a.mask.sum(axis=1).max() * a.pitch_mm
    assert 17.0 < width_mm < 22.0


def winding(theta: np.ndarray) -> float:
    """How far an orientation (radians, modulo pi) turns round a closed loop of samples."""
    steps = np.diff(np.append(theta, theta[0]))
    return float(np.sum((steps + np.pi / 2) % np.pi - np.pi / 2))


def test_each_singular_point_is_bent_its_own_way_and_keeps_its_index():
    # Zero-pole alone gives every core the same field up to a turn, and so the same cluster
    # of minutiae, which Bozorth3 then matches across fingers; bends make each core its own.
    core, delta = np.array([[0.0, 1.0]]), np.array([[5.0, -4.0]])
    angles = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    ring = 0.8 * np.exp(1j * angles)
    fields = []
    for seed in (1, 2):
        bends = singular_bends(2, np.random.default_rng(seed))
        assert np.all(np.diff(bends, axis=1) > 0) and np.allclose(bends[:, [0, -1]], [-np.pi, np.pi])
        around_core = orientation_field(ring.real, 1.0 + ring.imag, "left_loop", core, delta, bends)
        around_delta = orientation_field(5.0 + ring.real, -4.0 + ring.imag, "left_loop", core, delta, bends)
        assert winding(around_core) == pytest.approx(np.pi, abs=1e-6)  # a core stays +1/2
        assert winding(around_delta) == pytest.approx(-np.pi, abs=1e-6)  # a delta -1/2
        fields.append(around_core)
    plain = orientation_field(ring.real, 1.0 + ring.imag, "left_loop", core, delta)
    off = [np.degrees(np.abs((field - plain + np.pi / 2) % np.pi - np.pi / 2)) for field in fields]
    assert min(o.max() for o in off) > 10.0  # each bent well away from zero-pole...
    between = np.degrees(np.abs((fields[0] - fields[1] + np.pi / 2) % np.pi - np.pi / 2))
    assert between.max() > 10.0  # ...and differently


@pytest.mark.skipif(not nbis_engine.AVAILABLE, reason="NIST's tools ship for x86-64 only")
def test_two_loops_of_one_hand_truth_prints_do_not_match_each_other():
    # Fingers 6 and 17 scored 47 against each other (above Bozorth3's ~40 for a match)
    # while every core grew the same cluster of minutiae.
    six, seventeen = (nbis_engine.minutiae(truth_print(SceneConfig(finger_id=f)).image) for f in (6, 17))
    assert finger_pattern(SceneConfig(finger_id=6)).pattern_class == "right_loop"
    assert finger_pattern(SceneConfig(finger_id=17)).pattern_class == "right_loop"
    assert nbis_engine.bozorth3(six, seventeen) < 30
    assert nbis_engine.bozorth3(six, six) > 200


def test_the_pose_moves_and_turns_the_finger():
    rest = make_finger((240, 320), 0.064, SceneConfig(finger_width_mm=12.0, tip_offset_mm=2.0))
    moved = make_finger((240, 320), 0.064, SceneConfig(finger_width_mm=12.0, tip_offset_mm=2.0, centre_x_mm=2.0,
                                                       roll_deg=25.0))
    centre = lambda s: np.average(np.flatnonzero(s.mask.any(axis=0)))  # noqa: E731
    assert (centre(moved) - centre(rest)) * 0.064 > 1.0
    # Rolled towards +x, the pad's centre line (u = 0) moves that way and the -u side comes into view.
    row = 200
    u_rest, u_moved = rest.skin_uv_mm[row, :, 0], moved.skin_uv_mm[row, :, 0]
    assert np.nanmin(u_moved) < np.nanmin(u_rest) - 1.0
    tilted = make_finger((240, 320), 0.064, SceneConfig(finger_width_mm=12.0, tip_offset_mm=2.0, pitch_deg=15.0))
    # Pitched up, the crest of the shaft (lower half of the frame) rises towards the tip at the angle.
    rows = np.arange(140, 230)
    crest = np.array([tilted.height_mm[r][tilted.mask[r]].max() for r in rows])
    rise_per_mm = -np.polyfit(rows * 0.064, crest, 1)[0]
    assert abs(rise_per_mm - np.tan(np.radians(15.0))) < 0.02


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
    # Without the camera's blur, which would spread the skin's highlights onto the background.
    matte = world({"simulator": {"reflectance": "lambertian", "camera_blur_px": 0.0}})
    shiny = world({"simulator": {"specular_strength": 0.6, "camera_blur_px": 0.0}})
    led = matte.leds[0]
    diffuse = matte._led_transport(0)
    glossy = shiny._led_transport(0)
    assert glossy.max() > 1.2 * diffuse.max()
    assert np.allclose(glossy[~shiny.surface.mask], diffuse[~matte.surface.mask])  # background matte
    assert led.near


def test_the_oil_film_lies_in_patches():
    # The lobe's strength varies over the skin, so that no one lobe fits every pixel
    # (pipeline/specular_lobe.py fits one per capture).
    settings = {"camera_blur_px": 0.0, "subsurface_blur_mm": 0.0}
    even = world({"simulator": {**settings, "specular_variation": 0.0}})
    patchy = world({"simulator": settings})
    matte = world({"simulator": {**settings, "specular_strength": 0.0}})
    skin = patchy.surface.mask
    oil = patchy.surface.oil_film[skin]
    # The field is normalised over the frame; the finger holds a few of its patches (0.22).
    assert 0.5 < np.std(oil) / SceneConfig().specular_variation < 1.2
    assert np.all(even.surface.oil_film == 1.0)
    lobe, even_lobe = (sim._led_transport(0) - matte._led_transport(0) for sim in (patchy, even))
    shining = skin & (even_lobe > 1e-3)
    assert shining.sum() > 1000
    np.testing.assert_allclose(lobe[shining], (even_lobe * patchy.surface.oil_film)[shining], rtol=1e-4, atol=1e-6)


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


def test_the_simulated_camera_works_out_every_leds_light_once_it_opens():
    # Rendered on the first frame of each LED, the light made the first capture at 1.3 MP
    # take 6 s (19 s on a loaded machine) against 1 s for the next.
    world = SimulatedWorld.from_config(AppConfig(**SMALL_RIG))
    camera = SimulatedCamera(world)
    assert world._transport == {}
    camera.open()
    deadline = time.monotonic() + 20
    while len(world._transport) < len(world.leds):
        assert time.monotonic() < deadline, sorted(world._transport)
        time.sleep(0.05)
    ambient, frames = world.render_sequence()  # the same light as rendered on demand
    fresh = SimulatedWorld.from_config(AppConfig(**SMALL_RIG))
    assert np.array_equal(frames, fresh.render_sequence()[1])
    camera.close()


def test_closing_the_simulated_camera_stops_working_out_the_light_and_reopening_finishes_it():
    # Left running in the background, the render made a daemon stopped right after it
    # started exit with SIGABRT (-6) from OpenCV's code as the process went down.
    world = SimulatedWorld.from_config(AppConfig(**SMALL_RIG))
    camera = SimulatedCamera(world)
    camera.open()
    camera.close()
    assert not [thread for thread in threading.enumerate() if thread.name == "simulated-light"]
    assert len(world._transport) < len(world.leds)
    camera.open()
    deadline = time.monotonic() + 20
    while len(world._transport) < len(world.leds):
        assert time.monotonic() < deadline, sorted(world._transport)
        time.sleep(0.05)
    camera.close()


def _spread_px(image: np.ndarray) -> tuple[float, float]:
    """Standard deviations (pixels) of ``image``'s mass down its rows and across its columns."""
    rows, cols = np.indices(image.shape)
    total = image.sum()
    centre = (rows * image).sum() / total, (cols * image).sum() / total
    return (float(np.sqrt(((rows - centre[0]) ** 2 * image).sum() / total)),
            float(np.sqrt(((cols - centre[1]) ** 2 * image).sum() / total)))


@pytest.mark.parametrize("tilt_deg", [0.0, 60.0, 75.0])
def test_subsurface_light_spreads_along_the_skin_as_the_camera_sees_it(tilt_deg):
    # The spread used to be the same in every image direction, so that on skin sloping 70°
    # it covered three times as much skin across the slope as along it. On skin turned about
    # the image's columns (normal in x-z) the camera now sees sigma down the columns and
    # sigma * n_z across them.
    sigma = 2.0
    spot = np.zeros((61, 61))
    spot[30, 30] = 1.0
    tilt = np.radians(tilt_deg)
    normals = np.broadcast_to([np.sin(tilt), 0.0, np.cos(tilt)], (61, 61, 3))
    down, across = _spread_px(subsurface_blur(spot, normals, sigma))
    assert down == pytest.approx(sigma, rel=0.05)
    assert across == pytest.approx(sigma * np.cos(tilt), rel=0.12, abs=0.08)
    # Turned about the rows instead, the two swap.
    turned = np.broadcast_to([0.0, np.sin(tilt), np.cos(tilt)], (61, 61, 3))
    down, across = _spread_px(subsurface_blur(spot, turned, sigma))
    assert across == pytest.approx(sigma, rel=0.05)
    assert down == pytest.approx(sigma * np.cos(tilt), rel=0.12, abs=0.08)


@pytest.mark.parametrize("n_z", [0.2, 0.45, 0.7])
def test_subsurface_spread_follows_the_slope_in_any_direction(n_z):
    # Sloping towards +x and +y at once (azimuth 30°), between the blur levels: the spread's
    # covariance in (row, column) must be sigma^2 (I - m m^T) with m = (-n_y, n_x), rows
    # running down against y. The opposite sign of its off-diagonal would be the level
    # direction mirrored, which a slope along x or y alone cannot show.
    sigma = 3.0
    spot = np.zeros((81, 81))
    spot[40, 40] = 1.0
    m = np.sqrt(1 - n_z**2) * np.array([np.cos(np.radians(30)), np.sin(np.radians(30))])
    normals = np.broadcast_to([m[0], m[1], n_z], (81, 81, 3))
    spread = subsurface_blur(spot, normals, sigma)
    rows, cols = np.indices(spread.shape) - 40.0
    measured = np.array([[(spread * rows * rows).sum(), (spread * rows * cols).sum()],
                         [(spread * rows * cols).sum(), (spread * cols * cols).sum()]]) / spread.sum()
    in_image = np.array([-m[1], m[0]])  # (row, column) of the image-plane normal
    np.testing.assert_allclose(measured, sigma**2 * (np.eye(2) - np.outer(in_image, in_image)), atol=0.35)


def test_the_camera_blurs_what_it_images_and_its_truth_is_at_its_resolution():
    sharp = world({"simulator": {"camera_blur_px": 0.0}})
    blurred = world({"simulator": {"camera_blur_px": 1.5}})
    np.testing.assert_allclose(blurred._led_transport(0), cv2.GaussianBlur(sharp._led_transport(0), (0, 0), 1.5),
                               atol=1e-6)
    skin = sharp.surface.mask
    point, resolved = sharp.ground_truth()["normals"][skin], blurred.ground_truth()["normals"][skin]
    np.testing.assert_allclose(point, sharp.surface.normals[skin], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(resolved, axis=-1), 1.0, atol=1e-5)
    # The ridges' tilts, finer than the blur, are what it takes from the truth.
    smooth = sharp.surface.smooth_normals[skin]

    def off_smooth_deg(normals: np.ndarray) -> float:
        return float(np.degrees(np.arccos(np.clip((normals * smooth).sum(axis=-1), -1, 1))).mean())

    assert off_smooth_deg(resolved) < 0.8 * off_smooth_deg(point)
    # The rim's truth is the finger's alone: the background's flat normal beyond it is no
    # part of the blur (with it, the rim would lean 15° nearer the camera than its smooth
    # surface, not 6°: the blur's skin there is all on one side, less steep).
    rim = skin & ~cv2.erode(skin.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    smooth_tilt = np.degrees(np.arccos(sharp.surface.smooth_normals[..., 2]))

    def rim_lean_deg(normals: np.ndarray) -> float:
        return float(np.median(smooth_tilt[rim] - np.degrees(np.arccos(np.clip(normals[..., 2][rim], -1, 1)))))

    with_background = camera_resolved(sharp.surface.normals, sharp.surface.albedo, np.ones_like(skin), 1.5)
    assert rim_lean_deg(blurred.ground_truth()["normals"]) < 0.5 * rim_lean_deg(with_background)


def test_a_trembling_finger_moves_between_frames_and_a_still_one_does_not():
    def shifts_px(tremor_mm: float) -> np.ndarray:
        sim = world({"simulator": {"tremor_mm": tremor_mm}})
        sim.set_led(1, 1.0)
        frames = [sim.render().astype(np.float32) for _ in range(9)]
        return np.array([cv2.phaseCorrelate(frames[0], frame)[0] for frame in frames[1:]])

    pitch_mm = AppConfig(**SMALL_RIG).rig.pixel_pitch_mm
    assert np.abs(shifts_px(0.0)).max() < 0.05
    trembling = shifts_px(0.1)
    # Each frame's offset is drawn afresh (sigma 0.1 mm per axis): their spread about their
    # mean is about sigma.
    spread_mm = float(np.sqrt(np.mean((trembling - trembling.mean(axis=0)) ** 2))) * pitch_mm
    assert 0.05 < spread_mm < 0.3, spread_mm
    np.testing.assert_allclose(shifts_px(0.1), trembling)  # the same seed, the same shake
