"""Calibration recovers the simulated rig: LED directions and positions, gains, pitch, lens."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from appliance.calibration.apply import (
    apply_calibration,
    calibrated_pitch_mm,
    gain_stack,
    undistort_frames,
)
from appliance.calibration.flatfield import white_target_gains
from appliance.calibration.lens import LensCalibration, calibrate_lens, camera_matrix, undistort_points
from appliance.calibration.record import CalibrationRecord, LedCalibration, merge, read_record, write_record
from appliance.calibration.sphere import observe_highlights
from appliance.calibration.triangulate import led_positions
from appliance.cli import main
from appliance.config import AppConfig
from appliance.errors import BadInput
from appliance.hardware.simulated import SimulatedWorld, rig_leds
from appliance.pipeline.evaluate import accuracy_figures
from appliance.pipeline.flat_field import flat_field
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from appliance.reconstruction.inputs import rig_lights
from appliance.simulation import targets
from appliance.simulation.render import Led, expose
from tests.conftest import SMALL_RIG, deep_merge, render_stack

SHAPE = (240, 320)
PITCH = 0.064
RADIUS_MM = 4.0
# A rig as built: its LEDs sit a little off the mechanical design (the config's ring).
AS_BUILT = {"rig": {"leds": {"distance_mm": 39.0, "elevation_deg": 51.0, "azimuth_offset_deg": 6.0}}}
PLACEMENTS = [(-5.0, -2.0, 0.0), (5.0, 2.0, 8.0), (0.0, 0.0, -6.0)]
LED_NUMBERS = list(range(1, 8))


@pytest.fixture(scope="module")
def config() -> AppConfig:
    # A lobed emission makes the flat-field test depend on the model's emission term too.
    return AppConfig(**deep_merge(SMALL_RIG, {"rig": {"leds": {"anisotropy": 1.0}}}))


def exposed(radiance: np.ndarray, config: AppConfig, seed: int = 0) -> np.ndarray:
    return expose(radiance, bit_depth=10, scene=config.simulator, rng=np.random.default_rng(seed))


def sphere_frames(config: AppConfig, leds: list[Led], centre: tuple[float, float, float],
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The sphere's frames at the rig's exposure and at the short one that keeps highlights unclipped."""
    surface = targets.mirror_sphere(SHAPE, PITCH, centre_mm=centre, radius_mm=RADIUS_MM)
    rng = np.random.default_rng(seed)
    return targets.sphere_exposures(surface, leds, config.simulator,
                                    lambda radiance: expose(radiance, bit_depth=10, scene=config.simulator, rng=rng))


def observed_placements(config: AppConfig, leds: list[Led], *, short: bool = True,
                        leds_seen: list[int] = LED_NUMBERS) -> list:
    """``observe_highlights`` of the sphere at each of PLACEMENTS, lit by ``leds`` in turn."""
    placements = []
    for i, centre in enumerate(PLACEMENTS, start=1):
        frames, short_frames = sphere_frames(config, leds, centre, seed=i)
        placements.append(observe_highlights(
            frames, led_numbers=leds_seen, radius_mm=RADIUS_MM, pixel_pitch_mm=PITCH, centre_z_mm=centre[2],
            highlight_images=short_frames if short else None, placement=f"placement {i}"))
    return placements


@pytest.fixture(scope="module")
def placements(config):
    return observed_placements(config, rig_leds(config))


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


# --- simulated targets --------------------------------------------------------------------


def test_sphere_shows_a_highlight_blob_on_a_dark_disc(config):
    led = rig_leds(config)[0]
    surface = targets.mirror_sphere(SHAPE, PITCH, centre_mm=(0.0, 0.0, 0.0), radius_mm=RADIUS_MM)
    radiance = targets.target_radiance(surface, led, config.simulator)
    highlight = radiance > 1.0
    assert 5 <= highlight.sum() < 200 and surface.mask[highlight].all()
    sphere_rest = surface.mask & ~cv2.dilate(highlight.astype(np.uint8), np.ones((5, 5))).astype(bool)
    assert np.median(radiance[sphere_rest]) < 0.2 * np.median(radiance[~surface.mask]) < 0.1
    # A point LED (no disc) leaves no mirror image.
    point = Led(led.position_mm, emitter_radius_mm=1e-6)
    assert targets.target_radiance(surface, point, config.simulator).max() < 1.0


def test_white_plane_follows_falloff_and_sensor_gain(config):
    led = rig_leds(config)[0]  # at +x
    plane = targets.white_plane(SHAPE, PITCH, height_mm=0.0)
    plain = targets.target_radiance(plane, led, config.simulator)
    assert plain[120, -1] > 1.2 * plain[120, 0]  # nearer the LED is brighter
    response = targets.sensor_gain(SHAPE, vignetting=0.3)
    vignetted = targets.target_radiance(plane, led, config.simulator, sensor_gain=response)
    assert vignetted[0, 0] / plain[0, 0] == pytest.approx(0.7, rel=1e-3)
    assert vignetted[119, 159] / plain[119, 159] == pytest.approx(1.0, abs=1e-3)


# --- LED directions and positions ---------------------------------------------------------


def test_led_directions_within_a_fifth_of_a_degree(config, placements):
    # Measured 0.12 degrees at most (0.07 mean); from the clipped highlights alone 0.43 (0.24).
    for observations in placements:
        for observation, led in zip(observations, rig_leds(config)):
            truth = np.asarray(led.position_mm) - observation.point_mm
            assert angle_deg(observation.direction, truth) < 0.2, observation.led
            # The normal is half-way to the LED: reporting it instead would be ~20 degrees off.
            assert angle_deg(observation.normal, truth) > 15.0


def test_distant_led_directions_within_a_tenth_of_a_degree(config):
    distant = [Led(p, near=False) for p in config.rig.leds.positions_mm()]
    frames, short = sphere_frames(config, distant, (1.0, -1.0, 0.0))
    observations = observe_highlights(frames, led_numbers=LED_NUMBERS, radius_mm=RADIUS_MM, highlight_images=short)
    errors = [angle_deg(o.direction, led.direction) for o, led in zip(observations, distant)]
    assert max(errors) < 0.1  # measured 0.05; 0.40 from the clipped highlights


def test_clipped_highlights_still_give_directions_within_half_a_degree(config):
    # Without the short exposure a clipped highlight is known only to the pixel grid.
    for observations in observed_placements(config, rig_leds(config)[:2], short=False, leds_seen=[1, 2]):
        for observation, led in zip(observations, rig_leds(config)):
            assert angle_deg(observation.direction, np.asarray(led.position_mm) - observation.point_mm) < 0.6


@pytest.mark.parametrize(("used", "worst_mm"), [([0, 1, 2], 0.3), ([0, 1], 0.5)])
def test_led_positions_within_a_few_tenths_of_a_millimetre(config, placements, used, worst_mm):
    # Measured at most 0.22 mm (mean 0.11) from three placements, 0.44 (0.20) from two:
    # the rays of two placements cross at only 8 degrees for some LEDs.
    positions = led_positions([placements[i] for i in used])
    for number, led in zip(LED_NUMBERS, rig_leds(config)):
        found = positions[number]
        assert np.linalg.norm(found.position_mm - np.asarray(led.position_mm)) < worst_mm, number
        assert found.rms_mm < 0.1 and found.spread_deg > 5.0


def test_led_positions_need_two_placements(placements):
    with pytest.raises(BadInput, match="2 or more"):
        led_positions(placements[:1])


def test_no_sphere_or_no_highlight_is_bad_input(config):
    leds = rig_leds(config)
    frames, _ = sphere_frames(config, leds[:3], (0.0, 0.0, 0.0))
    plane = targets.white_plane(SHAPE, PITCH)
    frames[1] = exposed(0.5 * targets.target_radiance(plane, leds[1], config.simulator), config)
    with pytest.raises(BadInput, match="placement A, LED 2: no sphere found"):
        observe_highlights(frames, led_numbers=[1, 2, 3], radius_mm=RADIUS_MM, placement="placement A")
    # LED 3 did not light: the sphere is there (in room light) but has no highlight.
    surface = targets.mirror_sphere(SHAPE, PITCH, centre_mm=(0.0, 0.0, 0.0), radius_mm=RADIUS_MM)
    dim = targets.target_radiance(surface, Led(leds[2].position_mm, emitter_radius_mm=1e-6), config.simulator)
    frames, _ = sphere_frames(config, leds[:3], (0.0, 0.0, 0.0))
    frames[2] = exposed(0.8 * dim, config)
    with pytest.raises(BadInput, match="LED 3: no highlight"):
        observe_highlights(frames, led_numbers=[1, 2, 3], radius_mm=RADIUS_MM, pixel_pitch_mm=PITCH)
    with pytest.raises(BadInput, match="radius"):
        observe_highlights(frames[:2], led_numbers=[1, 2], radius_mm=2 * RADIUS_MM, pixel_pitch_mm=PITCH)


# --- flat field ---------------------------------------------------------------------------


def white_frames(config: AppConfig, response: np.ndarray, *, height_mm: float = 1.0) -> np.ndarray:
    plane = targets.white_plane(SHAPE, PITCH, height_mm=height_mm)
    radiance = np.stack([targets.target_radiance(plane, led, config.simulator, sensor_gain=response)
                         for led in rig_leds(config)])
    scale = 0.8 / radiance.max()  # exposed so the brightest frame is not clipped
    return np.stack([exposed(scale * r, config, k) for k, r in enumerate(radiance)])


def smooth(gain: np.ndarray) -> np.ndarray:
    """The gain's low-frequency part (shot noise averaged out), inner area."""
    return cv2.GaussianBlur(gain.astype(np.float32), (0, 0), 4)[12:-12, 12:-12]


def test_gains_are_flat_without_vignetting(config):
    frames = white_frames(config, np.ones(SHAPE))
    lights = rig_lights(config, LED_NUMBERS)
    measured = white_target_gains(frames, lights, plane_height_mm=1.0, pixel_pitch_mm=PITCH, bit_depth=10)
    # The raw frames vary by tens of percent (falloff, lobe); the gains must not.
    assert frames[0].max() / frames[0].min() > 1.3
    for gain in measured.gains:
        assert np.abs(smooth(gain) - 1.0).max() < 0.01
    assert np.allclose(measured.relative_intensity, 1.0, atol=0.005)
    assert measured.valid.all()


def test_gains_recover_vignetting_and_pixel_response(config):
    response = targets.sensor_gain(SHAPE, vignetting=0.3, nonuniformity=0.03, seed=4)
    frames = white_frames(config, response)
    lights = rig_lights(config, LED_NUMBERS)
    measured = white_target_gains(frames, lights, plane_height_mm=1.0, pixel_pitch_mm=PITCH, bit_depth=10)
    truth = response / np.median(response)
    for gain in measured.gains:
        assert np.abs(smooth(gain) / smooth(truth) - 1.0).max() < 0.01
        def fine(g):
            return (g / cv2.GaussianBlur(g, (0, 0), 4)).ravel()

        assert np.corrcoef(fine(truth), fine(gain))[0, 1] > 0.7
    # Flat-fielded frames are what the light model predicts, up to the LED's scale.
    corrected = flat_field(frames, measured.gains)
    clean = white_target_gains(np.clip(corrected, 0, None), lights, plane_height_mm=1.0, pixel_pitch_mm=PITCH,
                               bit_depth=16)
    assert np.abs(smooth(clean.gains[3]) - 1.0).max() < 0.01


def test_relative_intensity_of_a_brighter_led(config):
    leds = rig_leds(config)
    leds[2] = Led(leds[2].position_mm, intensity=1.2, anisotropy=leds[2].anisotropy)
    plane = targets.white_plane(SHAPE, PITCH)
    frames = np.stack([exposed(0.5 * targets.target_radiance(plane, led, config.simulator), config) for led in leds])
    measured = white_target_gains(frames, rig_lights(config, LED_NUMBERS), plane_height_mm=0.0,
                                  pixel_pitch_mm=PITCH, bit_depth=10)
    assert measured.relative_intensity[2] / measured.relative_intensity[0] == pytest.approx(1.2, rel=0.01)


def test_dark_white_frame_is_bad_input(config):
    frames = white_frames(config, np.ones(SHAPE))
    frames[4] = 0
    with pytest.raises(BadInput, match="LED 5: the frame is dark"):
        white_target_gains(frames, rig_lights(config, LED_NUMBERS), plane_height_mm=1.0, pixel_pitch_mm=PITCH,
                           bit_depth=10)


# --- pitch and lens -----------------------------------------------------------------------


def lens_error_mm(lens: LensCalibration, truth: LensCalibration, grid: np.ndarray) -> float:
    """Largest difference of where the two lenses put image points on the plane, mm.

    Comparing positions rather than coefficients: k1, k2 and the pitch trade off against
    one another over the board, but the mm positions they give are what matters.
    """
    centre = truth.camera_matrix[:2, 2]
    measured = (undistort_points(grid, lens) - centre) * lens.pixel_pitch_mm
    expected = (undistort_points(grid, truth) - centre) * truth.pixel_pitch_mm
    return float(np.abs(measured - expected).max())


def checkerboard(config: AppConfig, distortion: tuple[float, float]) -> np.ndarray:
    radiance = targets.checkerboard_radiance(SHAPE, PITCH, square_mm=1.6, squares=(11, 8), rotation_deg=2.0,
                                             radial_distortion=distortion)
    return exposed(radiance, config)


@pytest.mark.parametrize("distortion", [(0.0, 0.0), (-0.15, 0.04), (0.1, 0.0)])
def test_pitch_and_distortion_from_checkerboard(config, distortion):
    measured = calibrate_lens(checkerboard(config, distortion), square_mm=1.6, inner_corners=(10, 7))
    assert measured.pixel_pitch_mm == pytest.approx(PITCH, rel=0.005)
    # Compare the distortion by what it does: where it moves points over the board's area.
    grid = np.stack(np.meshgrid(np.linspace(40, 280, 7), np.linspace(40, 200, 5)), axis=-1).reshape(-1, 2)
    truth = LensCalibration(PITCH, camera_matrix(SHAPE), np.array([*distortion, 0.0, 0.0, 0.0]), 0.0)
    assert lens_error_mm(measured, truth, grid) < 0.3 * PITCH
    assert measured.reprojection_rms_px < 0.3


def test_no_checkerboard_is_bad_input(config):
    blank = exposed(np.full(SHAPE, 0.5, np.float32), config)
    with pytest.raises(BadInput, match="frame 9: no checkerboard"):
        calibrate_lens(blank, square_mm=1.6, inner_corners=(10, 7), what="frame 9")


def test_undistorted_frames_show_the_board_undistorted(config):
    measured = calibrate_lens(checkerboard(config, (-0.15, 0.04)), square_mm=1.6, inner_corners=(10, 7))
    record = CalibrationRecord(created_utc="x", camera_matrix=measured.camera_matrix, distortion=measured.distortion)
    straightened = undistort_frames(checkerboard(config, (-0.15, 0.04))[None], record)[0]
    again = calibrate_lens(straightened, square_mm=1.6, inner_corners=(10, 7))
    ideal = LensCalibration(PITCH, camera_matrix(SHAPE), np.zeros(5), 0.0)
    grid = np.stack(np.meshgrid(np.linspace(40, 280, 7), np.linspace(40, 200, 5)), axis=-1).reshape(-1, 2)
    assert lens_error_mm(again, ideal, grid) < 0.3 * PITCH
    frames = straightened[None]
    assert undistort_frames(frames, CalibrationRecord(created_utc="x")) is frames


# --- the record and applying it -----------------------------------------------------------


def sample_record() -> CalibrationRecord:
    gain = np.full(SHAPE, 1.1, np.float32)
    return CalibrationRecord(
        created_utc="2026-12-12T12:00:00Z",
        image_shape=SHAPE,
        pixel_pitch_mm=0.0655,
        camera_matrix=camera_matrix(SHAPE),
        distortion=np.array([-0.1, 0.01, 0.0, 0.0, 0.0]),
        reprojection_rms_px=0.1,
        leds={
            1: LedCalibration(1, direction=np.array([0.7, 0.0, 0.7]) / np.sqrt(0.98),
                              position_mm=np.array([25.0, 0.5, 24.0]), position_rms_mm=0.1,
                              relative_intensity=1.1, gain=gain),
            2: LedCalibration(2, direction=np.array([0.0, 0.6, 0.8])),
        },
    )


def test_record_round_trip_and_merge(tmp_path):
    record = sample_record()
    write_record(tmp_path / "cal", record)
    back = read_record(tmp_path / "cal")
    assert back.pixel_pitch_mm == record.pixel_pitch_mm and back.image_shape == SHAPE
    assert np.allclose(back.distortion, record.distortion)
    assert np.allclose(back.leds[1].position_mm, [25.0, 0.5, 24.0]) and back.leds[1].gain.dtype == np.float32
    assert back.leds[2].position_mm is None and back.leds[2].gain is None
    later = CalibrationRecord(created_utc="2026-12-13T00:00:00Z", leds={2: LedCalibration(2, relative_intensity=0.9)})
    merged = merge(back, later)
    assert merged.pixel_pitch_mm == 0.0655 and merged.leds[2].relative_intensity == 0.9
    assert np.allclose(merged.leds[2].direction, [0.0, 0.6, 0.8])
    write_record(tmp_path / "cal", merged, replace=True)
    assert read_record(tmp_path / "cal").leds[2].relative_intensity == 0.9
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal"]


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda m, f: m.update(format="other"), "format"),
        (lambda m, f: m["leds"][0].update(position_mm=[1, 2]), "LED 1 position_mm"),
        (lambda m, f: m.update(pixel_pitch_mm=-1), "pixel_pitch_mm must be at least 0.001"),
        (lambda m, f: m["leds"][0].update(gain="../x.npy"), "file name"),
        (lambda m, f: (f / "gain_led1.npy").unlink(), "gain_led1.npy is missing"),
        (lambda m, f: np.save(f / "gain_led1.npy", np.ones((3, 3))), "shape"),
        (lambda m, f: np.save(f / "gain_led1.npy", np.zeros(SHAPE)), "positive"),
    ],
)
def test_damaged_record_is_bad_input(tmp_path, damage, message):
    folder = tmp_path / "cal"
    write_record(folder, sample_record())
    meta = json.loads((folder / "calibration.json").read_text())
    damage(meta, folder)
    (folder / "calibration.json").write_text(json.dumps(meta))
    with pytest.raises(BadInput, match=message):
        read_record(folder)


def test_apply_calibration_to_lights_pitch_and_frames(config):
    record = sample_record()
    lights = apply_calibration(rig_lights(config, [1, 2, 3]), [1, 2, 3], record)
    assert np.allclose(lights.vectors[0], [25.0, 0.5, 24.0])  # near: the triangulated position
    assert np.allclose(lights.vectors[1:], rig_lights(config, [2, 3]).vectors)  # no position: as configured
    assert lights.intensities.tolist() == pytest.approx([1.1, 1.0, 1.0])
    distant = apply_calibration(rig_lights(config.model_copy(update={"rig": config.rig.model_copy(
        update={"light_model": "distant"})}), [2]), [2], record)
    assert np.allclose(distant.vectors[0], [0.0, 0.6, 0.8])
    assert calibrated_pitch_mm(0.064, record) == 0.0655
    assert calibrated_pitch_mm(0.064, CalibrationRecord(created_utc="x")) == 0.064
    frames = np.full((2, *SHAPE), 111, np.uint16)
    corrected = flat_field(frames, gain_stack(record, [1, 3], SHAPE), ambient=np.full(SHAPE, 1, np.uint16))
    assert corrected.dtype == np.float32 and np.allclose(corrected[0], 100.0) and np.allclose(corrected[1], 110.0)
    with pytest.raises(BadInput, match="LED 1"):
        gain_stack(record, [1], (10, 10))


# --- the command --------------------------------------------------------------------------


def test_calibrate_command_simulated_end_to_end(tmp_path, write_config, capsys):
    config_path = write_config({"camera": {"width": 400, "height": 300}, "rig": {"pixel_pitch_mm": 0.05}})
    out = tmp_path / "cal"
    base = ["--config", str(config_path), "calibrate"]
    assert main([*base, "pitch", "--simulate", "--simulate-k1", "-0.08", "--out", str(out)]) == 0
    assert main([*base, "sphere", "--simulate", "--out", str(out)]) == 0
    assert main([*base, "white", "--simulate", "--simulate-vignetting", "0.2", "--out", str(out)]) == 0
    capsys.readouterr()
    record = read_record(out)
    assert record.pixel_pitch_mm == pytest.approx(0.05, rel=0.005)
    truth = LensCalibration(0.05, camera_matrix((300, 400)), np.array([-0.08, 0, 0, 0, 0]), 0.0)
    measured = LensCalibration(record.pixel_pitch_mm, record.camera_matrix, record.distortion, 0.0)
    grid = np.stack(np.meshgrid(np.linspace(50, 350, 7), np.linspace(50, 250, 5)), axis=-1).reshape(-1, 2)
    assert lens_error_mm(measured, truth, grid) < 0.3 * 0.05
    config = AppConfig(**deep_merge(SMALL_RIG, {"camera": {"width": 400, "height": 300}}))
    for number, truth in enumerate(config.rig.leds.positions_mm(), start=1):
        led = record.leds[number]
        assert np.linalg.norm(led.position_mm - truth) < 0.2  # measured 0.03-0.08 mm
        corner, centre = led.gain[:4, :4].mean(), led.gain[148:152, 198:202].mean()
        assert led.gain.shape == (300, 400) and corner / centre == pytest.approx(0.8, abs=0.03)
    # The default folder is the store's calibration/ (the store path of the config file).
    assert main([*base, "pitch", "--simulate"]) == 0
    assert (tmp_path / "store" / "calibration" / "calibration.json").is_file()


@pytest.mark.parametrize("light_model", ["near", "distant"])
def test_calibrate_sphere_from_folders_with_short_exposures(tmp_path, write_config, capsys, light_model):
    """The folder layout the README gives: LED frames, short/ beside them, placement.json.

    The frames are of a rig built off its design, and the command is given the design: the
    positions it finds must be the rig's, not the ones it was told. Real LEDs are near
    whichever model the pipeline uses: a distant-light configuration measured no positions."""
    config = AppConfig(**SMALL_RIG)
    as_built = AppConfig(**deep_merge(SMALL_RIG, AS_BUILT))
    folders = []
    for i, centre in enumerate(PLACEMENTS, start=1):
        frames, short = sphere_frames(as_built, rig_leds(as_built), centre, seed=i)
        folder = tmp_path / f"place{i}"
        (folder / "short").mkdir(parents=True)
        for n, (frame, short_frame) in enumerate(zip(frames, short), start=1):
            cv2.imwrite(str(folder / f"led{n}.png"), frame)
            cv2.imwrite(str(folder / "short" / f"led{n}.png"), short_frame)
        (folder / "placement.json").write_text(json.dumps({"centre_z_mm": centre[2]}))
        folders.append(str(folder))
    out = tmp_path / "cal"
    assert main(["--config", str(write_config({"rig": {"light_model": light_model}})), "calibrate", "sphere", *folders, "--radius-mm", str(RADIUS_MM),
                 "--out", str(out)]) == 0, capsys.readouterr().err
    assert json.loads(capsys.readouterr().out)["short_exposures"] == 3
    record = read_record(out)
    for number, (truth, design) in enumerate(zip(as_built.rig.leds.positions_mm(), config.rig.leds.positions_mm()),
                                             start=1):
        assert np.linalg.norm(np.subtract(truth, design)) > 1.5, number  # so the check below can tell them apart
        assert np.linalg.norm(record.leds[number].position_mm - truth) < 0.3, number
    (tmp_path / "place1" / "short" / "led3.png").unlink()
    assert main(["--config", str(write_config({"rig": {"light_model": light_model}})), "calibrate", "sphere", *folders, "--radius-mm", str(RADIUS_MM),
                 "--out", str(tmp_path / "other")]) == 2
    assert "place1/short: led3.png is missing" in capsys.readouterr().err


def test_a_sphere_that_moves_between_frames_is_bad_input(config):
    leds = rig_leds(config)[:3]
    frames, short = sphere_frames(config, leds, (0.0, 0.0, 0.0))
    # LED 3 saw it 3.1 px to the right: 2.1 px from the three frames' mean.
    frames[2], short[2] = (stack[2] for stack in sphere_frames(config, leds, (0.2, 0.0, 0.0)))
    with pytest.raises(BadInput, match="placement B: the sphere moved by 2.1 px"):
        observe_highlights(frames, led_numbers=[1, 2, 3], radius_mm=RADIUS_MM, highlight_images=short,
                           placement="placement B")


def test_calibrate_command_bad_inputs(tmp_path, write_config, capsys):
    config_path = write_config()
    base = ["--config", str(config_path), "calibrate"]
    assert main([*base, "sphere", "--out", str(tmp_path / "cal")]) == 2
    assert "--simulate" in capsys.readouterr().err
    folder = tmp_path / "spheres"
    folder.mkdir()
    cv2.imwrite(str(folder / "led1.png"), np.zeros(SHAPE, np.uint16))
    assert main([*base, "sphere", str(folder), "--radius-mm", "4", "--out", str(tmp_path / "cal")]) == 2
    assert "led2.png is missing" in capsys.readouterr().err
    for n in range(2, 8):
        cv2.imwrite(str(folder / f"led{n}.png"), np.zeros(SHAPE, np.uint16))
    (folder / "placement.json").write_text(json.dumps({"centre_z_mm": 0.0}))
    assert main([*base, "sphere", str(folder), "--radius-mm", "4", "--out", str(tmp_path / "cal")]) == 2
    assert "LED 1: no sphere found" in capsys.readouterr().err
    assert not (tmp_path / "cal").exists()


# --- calibration pays off in the reconstruction -------------------------------------------


def test_calibrated_led_positions_improve_the_reconstruction():
    as_designed = AppConfig(**deep_merge(SMALL_RIG, {"simulator": {"reflectance": "lambertian"}}))
    as_built = AppConfig(**deep_merge(deep_merge(SMALL_RIG, AS_BUILT), {"simulator": {"reflectance": "lambertian"}}))
    placements = observed_placements(as_built, rig_leds(as_built))
    record = CalibrationRecord(created_utc="x", leds={
        n: LedCalibration(n, position_mm=found.position_mm) for n, found in led_positions(placements).items()
    })
    world = SimulatedWorld.from_config(as_built)
    ambient, frames = render_stack(world)
    truth = world.ground_truth()

    def mean_error_deg(lights) -> float:
        # The appliance's own settings (the residual anchor fits the height): nothing from the truth.
        result = reconstruct(frames, lights, bit_depth=world.bit_depth, ambient=ambient, pixel_pitch_mm=PITCH,
                             settings=ReconstructionSettings())
        return accuracy_figures(result.normals, result.depth, result.mask, truth)["mean_angular_error_deg"]

    designed = rig_lights(as_designed, LED_NUMBERS)
    uncalibrated = mean_error_deg(designed)
    calibrated = mean_error_deg(apply_calibration(designed, LED_NUMBERS, record))
    with_true_positions = mean_error_deg(rig_lights(as_built, LED_NUMBERS))
    # Measured: 4.46 degrees with the design's positions, 0.915 calibrated, 0.918 with the
    # true positions (7.45, 0.914 and 0.915 when the height was held at the truth's median,
    # which the appliance does not know).
    assert calibrated < min(1.2, uncalibrated / 3), (uncalibrated, calibrated)
    assert calibrated < with_true_positions + 0.05, (calibrated, with_true_positions)
