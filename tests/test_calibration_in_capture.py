"""An installed calibration reaches the capture folder and the pipeline."""

import numpy as np

from appliance.calibration.record import CalibrationRecord, LedCalibration, write_record
from appliance.capture.sequencer import run_capture
from appliance.config import AppConfig
from appliance.hardware.simulated import SimulatedCamera, SimulatedLedController, SimulatedWorld
from appliance.reconstruction.inputs import capture_data, installed_calibration, reconstruction_settings
from appliance.reconstruction.run import run_pipeline
from appliance.storage.capture_folder import read_capture_folder, write_capture_folder
from tests.conftest import SMALL_RIG, deep_merge

LEDS = list(range(1, 8))


def configs(tmp_path):
    store = {"store": {"path": str(tmp_path / "store")}, "simulator": {"reflectance": "lambertian"}}
    designed = AppConfig(**deep_merge(SMALL_RIG, store))
    built = AppConfig(**deep_merge(SMALL_RIG, deep_merge(store, {
        "rig": {"leds": {"distance_mm": 39.0, "elevation_deg": 51.0, "azimuth_offset_deg": 6.0}},
    })))
    return designed, built


def capture(config_of_world: AppConfig):
    world = SimulatedWorld.from_config(config_of_world)
    leds, camera = SimulatedLedController(world), SimulatedCamera(world)
    return run_capture(leds, camera, led_numbers=LEDS, led_positions_mm=config_of_world.rig.leds.positions_mm(),
                       settings=config_of_world.capture)


def test_installed_calibration_travels_with_the_capture_and_corrects_it(tmp_path):
    designed, built = configs(tmp_path)
    assert installed_calibration(designed) is None
    record = CalibrationRecord(created_utc="2026-12-12T00:00:00Z", leds={
        n: LedCalibration(n, position_mm=np.array(p)) for n, p in enumerate(built.rig.leds.positions_mm(), start=1)
    })
    write_record(tmp_path / "store" / "calibration", record)
    installed = installed_calibration(designed)
    captured = capture(built)  # the rig as built, while the config says the design

    data = capture_data(captured, designed, installed)
    np.testing.assert_allclose(data.lights.vectors, np.array(built.rig.leds.positions_mm()))
    (tmp_path / "cap").mkdir()
    write_capture_folder(tmp_path / "cap", data)
    again = read_capture_folder(tmp_path / "cap")
    assert again.metadata["calibration"] == "calibration/" and again.calibration is not None
    np.testing.assert_allclose(again.lights.vectors, data.lights.vectors)

    settings = reconstruction_settings(designed.pipeline)
    calibrated = run_pipeline(again, settings).figures["accuracy"]["mean_angular_error_deg"]
    uncalibrated = run_pipeline(capture_data(captured, designed), settings).figures["accuracy"][
        "mean_angular_error_deg"]
    assert calibrated < min(1.5, uncalibrated / 2), (calibrated, uncalibrated)


def test_gain_maps_divide_the_frames(tmp_path):
    designed, _ = configs(tmp_path)
    captured = capture(designed)
    shape = captured.frames.shape[1:]
    record = CalibrationRecord(created_utc="2026-12-12T00:00:00Z", leds={
        n: LedCalibration(n, gain=np.full(shape, 2.0, np.float32)) for n in LEDS
    })
    settings = reconstruction_settings(designed.pipeline)
    plain = run_pipeline(capture_data(captured, designed), settings)
    flat = run_pipeline(capture_data(captured, designed, record), settings)
    # Solved in both: skin lit by fewer than three LEDs (a few pixels of the steep rim)
    # has no albedo of its own (0).
    both = plain.mask & flat.mask & (plain.confidence > 0) & (flat.confidence > 0)
    ratio = np.median(flat.albedo[both] / plain.albedo[both])
    assert abs(ratio - 0.5) < 0.01
