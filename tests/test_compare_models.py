"""``appliance compare-models``: HK against Lambertian on a simulated HK-skin capture."""

from __future__ import annotations

import json

import numpy as np
import pytest

from appliance.cli import main
from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.pipeline.hk import PARAMETER_SET_A
from appliance.pipeline.hk_comparison import compare_models_on_frames
from appliance.pipeline.reconstruct import ReconstructionSettings
from appliance.processing import rig_lights
from appliance.storage.capture_folder import CaptureData, write_capture_folder
from tests.conftest import SMALL_RIG, deep_merge, render_stack

# Small and coarse so that the HK fits stay quick; nearly noise-free so that HK, which
# rendered the frames, must explain them better than Lambertian.
TINY_HK_RIG = {
    "camera": {"width": 160, "height": 120},
    "rig": {"pixel_pitch_mm": 0.128, "light_model": "distant"},
    "simulator": {"reflectance": "hk", "hk_sigma_q": 50.0, "cast_shadows": False, "subsurface_blur_mm": 0.0,
                  "ambient_level": 0.0, "full_well_electrons": 1e9, "read_noise_electrons": 0.0},
}


@pytest.fixture(scope="module")
def hk_capture():
    config = AppConfig(**deep_merge(SMALL_RIG, TINY_HK_RIG))
    world = SimulatedWorld.from_config(config)
    ambient, frames = render_stack(world)
    led_numbers = list(range(1, len(world.leds) + 1))
    data = CaptureData(frames=frames, lights=rig_lights(config, led_numbers), bit_depth=world.bit_depth,
                       led_numbers=led_numbers, ambient=ambient, pixel_pitch_mm=config.rig.pixel_pitch_mm,
                       truth=world.ground_truth())
    return config, data


def test_hk_explains_hk_skin_better_than_lambertian(hk_capture):
    config, data = hk_capture
    truth = data.truth
    comparison = compare_models_on_frames(
        data.frames, data.lights, bit_depth=data.bit_depth, params=PARAMETER_SET_A, ambient=data.ambient,
        pixel_pitch_mm=data.pixel_pitch_mm, truth_normals=truth["normals"],
        settings=ReconstructionSettings(nominal_height_mm=float(np.median(truth["depth"][truth["mask"]]))),
    )
    figures, maps = comparison.figures, comparison.maps
    assert figures["compared_pixels"] > 0.9 * figures["mask_pixels"] > 1000
    assert figures["hk_model_1"]["energy_total"] < 0.1 * figures["lambertian"]["energy_total"]
    assert figures["hk_model_1"]["fitted_pixels"] > 0.95 * figures["compared_pixels"]
    errors = figures["angular_error_deg"]
    assert errors["hk_model_1"]["median"] < 0.5 * errors["lambertian"]["median"]
    # sigma_q comes back in fractions of full scale: the scene's 50 times the exposure gain
    fitted = maps["hk_model_1_status"] == 0
    assert np.median(maps["hk_model_1_sigma_q"][fitted]) == pytest.approx(50.0 * 0.8, rel=0.1)
    assert maps["hk_model_2_normals"].shape == truth["normals"].shape
    assert np.isnan(maps["lambertian_albedo"][~comparison.mask]).all()


def test_compare_models_command_writes_its_folder(hk_capture, tmp_path, write_config, capsys):
    config, data = hk_capture
    capture = tmp_path / "capture"
    capture.mkdir()
    write_capture_folder(capture, data)
    config_path = write_config(TINY_HK_RIG)
    out = tmp_path / "comparison"
    code = main(["--config", str(config_path), "compare-models", str(capture), "--out", str(out),
                 "--leds", "1,2,3,4,6", "--blur", "0.7", "--parameter-set", "B", "--fresnel", "physical"])
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(printed["energy_total"]) == {"lambertian", "hk_model_1", "hk_model_2"}
    summary = json.loads((out / "comparison.json").read_text())
    assert summary["leds"] == [1, 2, 3, 4, 6] and summary["blur_sigma_px"] == 0.7
    assert summary["parameter_set"] == "B" and summary["figures"]["model_2_fresnel"] == "physical"
    assert summary["figures"]["hk_parameters"]["thickness_mm"] == 0.325
    assert summary["figures"]["sigma_q_thresholds"] == [1.0, 100.0]
    assert "angular_error_deg" in summary["figures"]
    for name in ("lambertian_normals", "hk_model_1_normals", "hk_model_1_sigma_q", "hk_model_2_incident_radiance",
                 "hk_model_1_status", "hk_model_2_energy"):
        assert np.load(out / f"{name}.npy").shape[:2] == data.frames.shape[1:]


@pytest.mark.parametrize("arguments, message", [
    (["--leds", "1,2,3"], "at least 4 LEDs"),
    (["--blur", "-1"], "--blur"),
    (["--sigma-q-thresholds", "1,x"], "thresholds"),
])
def test_compare_models_refuses_bad_arguments(hk_capture, tmp_path, write_config, capsys, arguments, message):
    config, data = hk_capture
    capture = tmp_path / "capture"
    capture.mkdir()
    write_capture_folder(capture, data)
    try:  # argparse's own errors leave by SystemExit, ours by the return value
        code = main(["--config", str(write_config(TINY_HK_RIG)), "compare-models", str(capture),
                     "--out", str(tmp_path / "out"), *arguments])
    except SystemExit as exit:
        code = exit.code
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
