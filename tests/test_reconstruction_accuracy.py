"""The reconstruction against the simulator's ground truth."""

import numpy as np
import pytest

from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.evaluate import MODERATE_SLOPE_DEG, accuracy_figures, slope_deg
from appliance.pipeline.reconstruct import ReconstructionSettings, reconstruct
from appliance.reconstruction.inputs import rig_lights
from tests.conftest import SMALL_RIG, render_stack

SMALL = {**SMALL_RIG, "simulator": {**SMALL_RIG["simulator"]}}


def run(config: AppConfig):
    # The pipeline's own settings: nothing from the truth (not its height either).
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    truth = world.ground_truth()
    lights = rig_lights(config, list(range(1, len(world.leds) + 1)))
    result = reconstruct(frames, lights, bit_depth=world.bit_depth, ambient=ambient,
                         pixel_pitch_mm=config.rig.pixel_pitch_mm, settings=ReconstructionSettings())
    return result, accuracy_figures(result.normals, result.depth, result.mask, truth), truth


@pytest.mark.parametrize("light_model, reflectance", [
    ("distant", "lambertian"), ("near", "lambertian"),
    ("near", "lambertian+specular"),  # the default skin: an oil film's highlights to reject
])
def test_mean_angular_error_below_1_5_degrees(light_model, reflectance):
    # Measured 0.98, 0.98 and 1.17 degrees; nearly all the finger is evaluated (99 %).
    # Without the specular cone the default skin gives 2.10 degrees, without any specular
    # rejection 3.99.
    config = AppConfig(rig={"light_model": light_model}, simulator={"reflectance": reflectance})
    result, figures, truth = run(config)
    assert figures["evaluated_pixels"] > 0.9 * truth["mask"].sum()
    assert figures["mean_angular_error_deg"] < 1.5, figures
    assert np.isnan(result.depth[~result.mask]).all()
    assert np.isfinite(result.depth[result.mask]).all()


def test_depth_in_mm_matches_truth_shape():
    config = AppConfig(rig={"light_model": "distant"}, simulator={"reflectance": "lambertian"})
    _, figures, _ = run(config)
    # Depth spans millimetres of finger curvature; the error is tens of micrometres.
    assert figures["depth_rms_error"] < 0.05, figures


@pytest.mark.parametrize("leds", [[1, 3, 5, 7], [1, 2, 4, 5, 7]])
def test_led_subsets_solve_what_they_light_and_mark_the_rest(leds):
    config = AppConfig(**{**SMALL, "simulator": {**SMALL["simulator"], "reflectance": "lambertian"}})
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    truth = world.ground_truth()
    index = [n - 1 for n in leds]
    # The residual anchor needs redundant values: with 4 or 5 LEDs it yields to the nominal
    # height, the appliance's configured one (0 mm), not the truth's (the near lights'
    # directions start from it: given the truth's median height, the mean errors were 1.02
    # and 1.24°, against 1.41 and 1.62° from the appliance's own setting).
    result = reconstruct(frames[index], rig_lights(config, leds), bit_depth=world.bit_depth, ambient=ambient,
                         pixel_pitch_mm=config.rig.pixel_pitch_mm, settings=ReconstructionSettings())
    # Judged on the skin sloping under 60°, all of which the mask holds: between 4 or 5
    # LEDs the steep sides are lit by fewer than three and stay unsolved, and how much of
    # them the mask holds is the mask's business (tests/test_segmentation_and_print.py).
    moderate = dict(truth, mask=truth["mask"] & (slope_deg(world.surface.smooth_normals) < MODERATE_SLOPE_DEG))
    figures = accuracy_figures(result.normals, result.depth, result.mask, moderate, solved=result.confidence > 0)
    assert figures["solved_share"] > 0.8
    assert figures["mean_angular_error_deg"] < 3.0, figures
    # The unsolved pixels' filled normals are far off (measured 7.6 and 3.8 degrees over all
    # the moderate skin, against 1.39 and 1.61 solved): reported beside, never hidden.
    assert figures["mask_mean_angular_error_deg"] > figures["mean_angular_error_deg"] + 1.0, figures
    unsolved = result.mask & (result.confidence == 0)
    assert np.isfinite(result.normals[unsolved]).all()  # filled from neighbours, not NaN
    assert (result.lights_used[unsolved] == 0).all()


def test_unsolved_pixels_are_filled_as_from_the_whole_frame():
    # normal_map inpaints within the holes' box only; holes at the frame's corner and edge
    # and inside get what Telea's inpainting of the whole frame gives them.
    import cv2

    from appliance.pipeline.integrate import gradients_from_normals
    from appliance.pipeline.lambertian import PixelSolution
    from appliance.pipeline.reconstruct import normal_map

    rows, cols = np.mgrid[0:120, 0:160]
    mask = np.ones((120, 160), dtype=bool)
    mask[100:, 150:] = False
    surface = np.stack([np.sin(cols / 17.0) * 0.4, np.cos(rows / 23.0) * 0.3, np.ones(rows.shape)], axis=-1)
    surface /= np.linalg.norm(surface, axis=-1, keepdims=True)
    unsolved = np.zeros(mask.shape, dtype=bool)
    unsolved[:3, :4] = unsolved[60:64, 158:] = unsolved[40:45, 70:72] = True
    solved = ~unsolved[mask]
    scaled = (surface[mask] * 0.5 * solved[:, None]).astype(np.float32)
    solution = PixelSolution(scaled, np.ones((7, mask.sum()), dtype=bool), solved, np.zeros(mask.sum(), np.float32))
    filled = normal_map(solution, mask)
    whole = np.full(mask.shape + (3,), np.nan, dtype=np.float32)
    whole[mask] = solution.normals
    p, q = gradients_from_normals(whole)
    p, q = (cv2.inpaint(np.where(mask, g, 0).astype(np.float32), unsolved.astype(np.uint8), 3, cv2.INPAINT_TELEA)
            for g in (p, q))
    reference = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    reference /= np.linalg.norm(reference, axis=-1, keepdims=True)
    whole[unsolved] = reference[unsolved]
    np.testing.assert_array_equal(np.isnan(filled), np.isnan(whole))
    np.testing.assert_array_equal(filled[mask], whole[mask])
