"""A trembling finger: the frames' shifts found from the frames, undone, and judged against
the truth where the finger was."""

import cv2
import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.evaluate import accuracy_figures
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct, shifted_columns
from appliance.pipeline import register
from appliance.pipeline.register import mean_pose_mask
from appliance.reconstruction.assess import assess
from appliance.reconstruction.inputs import rig_lights
from appliance.storage.capture_folder import CaptureData

# The default camera (0.3 MP, 0.04 mm pixels): a tremor of 0.02 mm is half a pixel.
TREMOR_MM = 0.02


def capture(tremor_mm: float, **simulator):
    config = AppConfig(rig={"light_model": "distant"}, simulator={"tremor_mm": tremor_mm, **simulator})
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    lights = rig_lights(config, list(range(1, len(world.leds) + 1)))
    return config, world, ambient, frames, lights


def solve(config, world, ambient, frames, lights, *, register: bool):
    return reconstruct(frames, lights, bit_depth=world.bit_depth, ambient=ambient,
                       pixel_pitch_mm=config.rig.pixel_pitch_mm,
                       settings=ReconstructionSettings(register_frames=register))


@pytest.fixture(scope="module")
def trembling():
    return capture(TREMOR_MM, reflectance="lambertian+specular")


def test_the_shifts_found_are_the_fingers_own(trembling):
    _, world, *_ = trembling
    result = solve(*trembling, register=True)
    found = np.array(result.figures["registration"]["frame_shifts_px"])
    true = world.capture_shifts_px()
    true -= true.mean(axis=0)
    assert result.figures["registration"]["applied"] and result.figures["registration"]["converged"]
    assert np.abs(true).max() > 0.5  # a shake the pipeline must notice
    # Measured 0.03 px RMS at 0.3 MP and 1.3 MP, under highlights and clipping too.
    assert np.sqrt(np.mean((found - true) ** 2)) < 0.08, (found, true)


def test_a_finger_that_moved_pixels_is_registered_from_its_shading():
    # 0.12 mm at 0.3 MP: 2.6 px RMS, up to 5 px, beyond the ridges' linearisation (their
    # pass alone ended 2.5 px off, not converged, the normals 7.8 degrees off).
    moved = capture(0.12, reflectance="lambertian")
    result = solve(*moved, register=True)
    registration = result.figures["registration"]
    assert registration["from_shading"] and registration["converged"]
    true = moved[1].capture_shifts_px()
    true -= true.mean(axis=0)
    assert np.sqrt(np.mean(true**2)) > 2
    assert np.sqrt(np.mean((np.array(registration["frame_shifts_px"]) - true) ** 2)) < 0.1
    still = mean_error_deg(capture(0.0, reflectance="lambertian"), register=True)
    assert mean_error_deg(moved, register=True) < still + 0.15


def test_a_finger_too_broken_up_for_the_shading_pass_keeps_its_first_pass():
    # Every third pixel of every third row (the rest clipped, say): no blur of the shading
    # pass is mostly of finger, so it has no grid to work on (it crashed on an empty one).
    rng = np.random.default_rng(3)
    signal = rng.uniform(100, 200, (5, 240, 240)).astype(np.float32)
    pixels = np.zeros((240, 240), bool)
    pixels[::3, ::3] = True
    lights = np.array([[0.5, 0, 0.87], [0, 0.5, 0.87], [-0.5, 0, 0.87], [0, -0.5, 0.87], [0, 0, 1.0]])

    def no_model(values, places):  # every value kept, none predicted: the shifts never settle
        return np.ones(values.shape, bool), np.zeros(values.shape, np.float32)

    found = register.frame_shifts(signal, pixels, lights, no_model)
    assert not found.converged and not found.from_shading
    assert found.shifts.shape == (5, 2) and np.isfinite(found.shifts).all()


def test_frames_left_unaligned_are_retried_as_a_moved_finger(trembling, monkeypatch):
    config, world, ambient, frames, lights = trembling
    monkeypatch.setattr(register, "MAX_ROUNDS", 1)  # a half-pixel shake takes more than one round
    result = solve(*trembling, register=True)
    assert not result.figures["registration"]["converged"]
    leds = list(range(1, len(frames) + 1))
    quality = assess(result, CaptureData(frames=frames, lights=lights, bit_depth=world.bit_depth, led_numbers=leds),
                     config.quality)
    assert quality["frames_aligned"] is False and quality["verdict"] == "retry"
    assert "finger_moved" in [reason["code"] for reason in quality["reasons"]]
    # Converged, the same capture is not held to have moved.
    monkeypatch.undo()
    aligned = assess(solve(*trembling, register=True),
                     CaptureData(frames=frames, lights=lights, bit_depth=world.bit_depth, led_numbers=leds),
                     config.quality)
    assert aligned["frames_aligned"] is True
    assert "finger_moved" not in [reason["code"] for reason in aligned["reasons"]]


def mean_error_deg(captured, *, register: bool) -> float:
    result = solve(*captured, register=register)
    return accuracy_figures(result.normals, result.depth, result.mask, captured[1].ground_truth())["mean_angular_error_deg"]


def test_registered_frames_give_the_still_fingers_accuracy(trembling):
    still = mean_error_deg(capture(0.0, reflectance="lambertian+specular"), register=True)
    unregistered, registered = (mean_error_deg(trembling, register=register) for register in (False, True))
    assert registered < still + 0.1, (registered, still)
    assert unregistered > still + 0.5, (unregistered, still)


def test_a_still_finger_is_read_where_it_is():
    still = capture(0.0, reflectance="lambertian")
    registered, unregistered = (solve(*still, register=register) for register in (True, False))
    registration = registered.figures["registration"]
    assert not registration["applied"]
    assert np.abs(registration["frame_shifts_px"]).max() < 0.05
    np.testing.assert_array_equal(registered.normals, unregistered.normals)
    assert "registration" not in unregistered.figures


def test_the_truth_is_where_the_capture_had_the_finger():
    _, world, *_ = capture(0.05, reflectance="lambertian")
    shifts = world.capture_shifts_px()
    assert shifts.shape == (len(world.leds), 2)  # the LED frames', not the ambient frame's
    truth = world.ground_truth()
    mean_col, mean_row = shifts.mean(axis=0)
    rest = world.surface.mask
    # Across, the outline's centre; along, its edge at the tip (the finger leaves the image
    # at the bottom), each row's first pixel averaged over the columns.
    assert np.nonzero(truth["mask"])[1].mean() - np.nonzero(rest)[1].mean() == pytest.approx(mean_col, abs=0.05)
    columns = truth["mask"].any(axis=0) & rest.any(axis=0)
    tip_rows = [np.argmax(mask[:, columns], axis=0).mean() for mask in (truth["mask"], rest)]
    assert tip_rows[0] - tip_rows[1] == pytest.approx(mean_row, abs=0.2)
    assert np.isnan(truth["normals"][~truth["mask"]]).all()
    np.testing.assert_allclose(np.linalg.norm(truth["normals"][truth["mask"]], axis=-1), 1.0, atol=1e-5)


def test_the_mean_pose_mask_is_the_outline_every_frame_shows():
    rows, cols = np.mgrid[:120, :160]
    disk = lambda dx, dy: (cols - 80 - dx) ** 2 + (rows - 60 - dy) ** 2 <= 40**2  # noqa: E731
    shifts = np.array([[2.0, 0.0], [-2.0, 1.0], [0.0, -1.0]])
    passed_through = disk(*shifts[0]) | disk(*shifts[1]) | disk(*shifts[2])
    kept = mean_pose_mask(passed_through, shifts)
    assert np.count_nonzero(kept ^ disk(0, 0)) < 0.01 * disk(0, 0).sum()
    assert not (kept & ~passed_through).any()


def test_shifted_reads_at_the_frames_edge_repeat_it():
    # The finger runs on past the bottom of the frame: read there, a flat frame stays flat
    # (zeros beyond the edge pulled the last row to 72 % and pushed the next one to 111 %).
    frames = np.full((2, 40, 50), 100, np.uint16)
    mask = np.zeros((40, 50), bool)
    mask[20:, 10:40] = True
    columns = shifted_columns(frames, mask, np.array([[0.3, 0.4], [-0.3, -0.4]]), saturation_level=1000)
    np.testing.assert_allclose(columns, 100, atol=1e-3)


def test_a_value_within_the_bicubics_reach_of_a_clip_counts_as_clipped():
    frames = np.full((1, 40, 50), 100, np.uint16)
    frames[0, 20, 25] = 1023
    mask = np.ones((40, 50), bool)
    columns = shifted_columns(frames, mask, np.array([[0.5, 0.5]]), saturation_level=1000).reshape(40, 50)
    clipped = columns >= 1000
    # Read at (row + 0.5, col + 0.5), the bicubic takes rows and columns -1..+2 about it.
    reach = np.zeros((40, 50), bool)
    reach[18:22, 23:27] = True
    assert (clipped == reach).all()
    np.testing.assert_allclose(columns[~clipped], 100, atol=1e-3)


def test_a_shifted_read_is_opencvs_bicubic_read_everywhere():
    # Fractions in 1/32 pixel, which cv2.remap reads exactly; the window reaches past the
    # frame's edges on every side, where both repeat the edge.
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 1024, (30, 40)).astype(np.uint16)
    window = np.s_[0:30, 0:40]
    for shift in ([0.40625, -0.71875], [-1.5, 2.0], [2.96875, 0.0]):
        values, read = register.shifted_read(frame, window, np.array(shift))
        rows, cols = np.mgrid[window].astype(np.float32)
        expected = cv2.remap(frame.astype(np.float32), cols + np.float32(shift[0]), rows + np.float32(shift[1]),
                             cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        np.testing.assert_allclose(values, expected, rtol=0, atol=0.05)
        assert read.shape == (33, 43)


def test_the_near_light_depth_is_told_from_the_registered_frames():
    # Bench finger 3 (bench.print_match) at 0.3 MP under the as-built near LEDs, trembling
    # by the default 0.01 mm: its near-light depth, told from the frames as taken, came out
    # 1.53 mm too high (0.42 mm still), which flattened its slopes and shortened its
    # print's tip by 7 %. Told again from the registered frames: 0.44 mm.
    from bench.calibrated_rig import pipeline_inputs, simulator_settings
    from bench.print_match import finger_of, pose_of

    config = AppConfig(camera={"backend": "simulated", "width": 640, "height": 480, "bit_depth": 10},
                       rig={"pixel_pitch_mm": 0.04},
                       simulator={**finger_of(3), "seed": 3, **pose_of(3), **simulator_settings("as-built")})
    assert config.rig.light_model == "near" and config.simulator.tremor_mm == 0.01
    world = SimulatedWorld.from_config(config)
    ambient, frames = world.render_sequence()
    inputs = pipeline_inputs(config, "as-built", frames, ambient)
    result = reconstruct(inputs.frames, inputs.lights, bit_depth=10, ambient=inputs.ambient, gains=inputs.gains,
                         pixel_pitch_mm=inputs.pixel_pitch_mm, settings=ReconstructionSettings())
    assert result.figures["registration"]["applied"]
    truth = world.ground_truth()
    common = result.mask & truth["mask"]
    height_error_mm = float(np.median(result.depth[common] - truth["depth"][common]))
    assert abs(height_error_mm) < 0.7, height_error_mm
