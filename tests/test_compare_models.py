"""``appliance compare-models``: HK against Lambertian on a simulated HK-skin capture."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from appliance.cli import main
from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedWorld
from appliance.hk_study import PARAMETER_SET_A
from appliance.hk_study.frame_comparison import compare_models_on_frames
from appliance.pipeline.evaluate import depth_error
from appliance.pipeline.reconstruct import integration_part
from appliance.reconstruction.inputs import rig_lights
from appliance.storage.capture_folder import CaptureData, write_capture_folder
from tests.conftest import SMALL_RIG, deep_merge, render_stack

# Small and coarse so that the HK fits stay quick; nearly noise-free so that HK, which
# rendered the frames, must explain them better than Lambertian.
TINY_HK_RIG = {
    "camera": {"width": 160, "height": 120},
    "rig": {"pixel_pitch_mm": 0.128, "light_model": "distant"},
    "simulator": {"reflectance": "hk", "hk_sigma_q": 50.0, "cast_shadows": False, "subsurface_blur_mm": 0.0,
                  "camera_blur_px": 0.0, "tremor_mm": 0.0,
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


def rows_by_model(figures: dict, region: str = "all") -> dict:
    return {row["model"]: row for row in figures["regions"][region]}


def test_hk_explains_hk_skin_better_than_lambertian(hk_capture):
    config, data = hk_capture
    truth = data.truth
    comparison = compare_models_on_frames(
        data.frames, data.lights, bit_depth=data.bit_depth, parameter_sets={"A": PARAMETER_SET_A},
        ambient=data.ambient, pixel_pitch_mm=data.pixel_pitch_mm, truth=truth,
    )
    figures, maps = comparison.figures, comparison.maps
    rows = rows_by_model(figures)
    assert list(rows) == ["lambertian", "hk_model_1_A", "hk_model_2_A"]
    assert figures["compared_pixels"] > 0.9 * figures["mask_pixels"] > 1000
    assert rows["hk_model_1_A"]["energy_total"] < 0.1 * rows["lambertian"]["energy_total"]
    assert rows["lambertian"]["energy_total"] == pytest.approx(
        figures["parameter_sets"]["A"]["lambertian"]["energy_total"], rel=1e-5)
    assert figures["parameter_sets"]["A"]["hk_model_1"]["fitted_pixels"] > 0.95 * figures["compared_pixels"]
    assert rows["hk_model_1_A"]["angular_error_deg"]["median"] < 0.5 * rows["lambertian"]["angular_error_deg"]["median"]
    # sigma_q comes back in fractions of full scale: the scene's 50 times the exposure gain
    fitted = maps["hk_model_1_A_status"] == 0
    assert np.median(maps["hk_model_1_A_sigma_q"][fitted]) == pytest.approx(50.0 * 0.8, rel=0.1)
    assert rows["hk_model_1_A"]["sigma_q_above"]["1.0"] > 0.8 * figures["compared_pixels"]
    assert maps["hk_model_2_A_normals"].shape == truth["normals"].shape
    assert np.isnan(maps["lambertian_albedo"][~comparison.mask]).all()
    # Each model's depth, on the finger, near the truth where the integration weighs the
    # normals. The mask's outermost ring (0.13 mm at this pitch, sloping past 80°) takes its
    # depth carried out from there, 0.6 mm off: its normals are blurred with the background.
    solved = integration_part(comparison.mask) & truth["mask"]
    for model in rows:
        depth = maps[f"depth_{model}"]
        assert np.isfinite(depth[comparison.mask]).all() and np.isnan(depth[~comparison.mask]).all()
        assert np.sqrt(np.mean(depth_error(depth, truth["depth"], solved) ** 2)) < 0.11
        assert rows[model]["depth_rms_error"] < 0.2


def test_compare_models_command_writes_its_report(hk_capture, tmp_path, write_config, capsys):
    config, data = hk_capture
    capture = tmp_path / "capture"
    capture.mkdir()
    write_capture_folder(capture, data)
    config_path = write_config(TINY_HK_RIG)
    out = tmp_path / "comparison"
    code = main(["--config", str(config_path), "compare-models", str(capture), "--out", str(out),
                 "--leds", "1,2,3,4,6", "--blur", "0.7", "--fresnel", "physical"])
    assert code == 0
    models = ["lambertian", "hk_model_1_A", "hk_model_2_A", "hk_model_1_B", "hk_model_2_B"]
    output = capsys.readouterr()
    printed = json.loads(output.out)
    assert list(printed["models"]) == models
    # Progress on stderr while it works: each stage, the fits of each parameter set.
    stages = [line for line in output.err.splitlines() if line.startswith("compare-models: ")]
    assert any("Lambertian pipeline" in line for line in stages)
    assert [line for line in stages if "fitting HK models" in line and "set A" in line]
    assert [line for line in stages if "fitting HK models" in line and "set B" in line]
    assert stages[-1].startswith("compare-models: writing the report")
    summary = json.loads((out / "comparison.json").read_text())
    figures = summary["figures"]
    assert summary["leds"] == [1, 2, 3, 4, 6] and summary["blur_sigma_px"] == 0.7
    assert summary["parameter_sets"] == ["A", "B"] and figures["model_2_fresnel"] == "physical"
    assert figures["parameter_sets"]["B"]["hk_parameters"]["thickness_mm"] == 0.325
    assert figures["sigma_q_thresholds"] == [1.0, 100.0]
    for region in ("all", "shadowed"):
        rows = rows_by_model(figures, region)
        assert list(rows) == models
        assert rows["hk_model_1_B"]["angular_error_deg"]["median"] > 0
        assert set(rows["hk_model_2_A"]["sigma_q_above_share"]) == {"1.0", "100.0"}
    assert all(row["fit_time_s"] > 0 for row in figures["regions"]["all"])
    shadowed = np.load(out / "shadowed.npy")
    assert figures["shadowed_pixels"] == shadowed.sum() == rows_by_model(figures, "shadowed")["lambertian"]["pixels"]
    for name in ("lambertian_normals", "hk_model_1_A_normals", "hk_model_1_B_sigma_q", "hk_model_2_A_sigma_q",
                 "hk_model_2_B_incident_radiance", "hk_model_1_A_status", "hk_model_2_B_energy",
                 *(f"depth_{model}" for model in models)):
        assert np.load(out / f"{name}.npy").shape[:2] == data.frames.shape[1:]
    markdown = (out / "summary.md").read_text()
    assert markdown.count("| model | set | pixels | total energy | sigma_q > 1 (share) | sigma_q > 100 (share) |") == 2
    assert "## Shadowed pixels" in markdown and "| hk_model_2 | B |" in markdown
    histogram = cv2.imread(str(out / "rho_histogram.png"))
    assert histogram.shape == (480, 960, 3) and histogram.std() > 0
    picture = cv2.imread(str(out / "side_by_side.png"))
    height, width = data.frames.shape[1:]
    assert picture.shape == (2 * height, 5 * width, 3)  # normals and errors of five models


def test_compare_models_fits_one_parameter_set_on_request(hk_capture, tmp_path, write_config, capsys):
    config, data = hk_capture
    capture = tmp_path / "capture"
    capture.mkdir()
    write_capture_folder(capture, dataclasses.replace(data, truth=None))
    out = tmp_path / "comparison"
    code = main(["--config", str(write_config(TINY_HK_RIG)), "compare-models", str(capture), "--out", str(out),
                 "--leds", "1,3,5,7", "--parameter-set", "B"])
    assert code == 0
    figures = json.loads((out / "comparison.json").read_text())["figures"]
    assert list(rows_by_model(figures)) == ["lambertian", "hk_model_1_B", "hk_model_2_B"]
    assert rows_by_model(figures)["lambertian"]["angular_error_deg"] is None
    assert cv2.imread(str(out / "side_by_side.png")).shape[:2] == (data.frames.shape[1], 3 * data.frames.shape[2])
    assert "| lambertian | - |" in (out / "summary.md").read_text()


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
