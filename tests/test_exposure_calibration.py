"""Exposure calibration on the simulated rig: ~80 % of full scale on the finger, no clipping."""

import json
import subprocess
import sys

import pytest

from appliance.capture.exposure import calibrate_exposure
from appliance.config import AppConfig
from appliance.errors import ExposureUnsupported
from appliance.hardware.registry import build_rig
from tests.conftest import SMALL_RIG, deep_merge, subprocess_env


def rig(extra=None):
    config = AppConfig(**deep_merge(SMALL_RIG, extra or {}))
    return config, *build_rig(config)


@pytest.mark.parametrize("start_us", [400.0, 4000.0, 40000.0])  # far too dark, as configured, clipping
def test_settles_near_the_target_from_any_start(start_us):
    config, leds, camera = rig({"simulator": {"specular_strength": 0.0}})
    with leds, camera:
        result = calibrate_exposure(leds, camera, led_numbers=list(range(1, 8)), settings=config.capture,
                                    start_us=start_us)
        assert not leds.world.levels.any()  # LEDs off afterwards
    assert abs(result.brightest_fraction - 0.8) <= 0.05 and result.clipped_fraction < 0.001
    assert camera.exposure_s * 1e6 == pytest.approx(result.exposure_us)
    if start_us == 40000.0:
        assert result.rounds[0]["clipped_fraction"] > 0.01 and len(result.rounds) >= 2


def test_a_camera_without_exposure_control_is_refused():
    config, leds, camera = rig({"camera": {"exposure_control": False}})
    with pytest.raises(ExposureUnsupported):
        calibrate_exposure(leds, camera, led_numbers=[1, 2, 3], settings=config.capture, start_us=4000.0)


def test_command_prints_the_exposure(write_config):
    path = write_config({"simulator": {"specular_strength": 0.0}})
    done = subprocess.run([sys.executable, "-m", "appliance", "--config", str(path), "exposure"],
                          capture_output=True, text=True, timeout=120, env=subprocess_env())
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert abs(report["brightest_fraction"] - 0.8) <= 0.05 and report["exposure_us"] > 0
