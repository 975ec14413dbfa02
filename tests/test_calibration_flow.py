"""The README's calibration flow keeps the rig working; a calibration that would make captures
fail is never installed, shows in status when it appears anyway, and can be removed."""

from __future__ import annotations

import base64
import io
import json
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from appliance.calibration.record import CalibrationRecord, LedCalibration, read_record, write_record
from appliance.cli import main
from appliance.config import load_config
from appliance.hardware.simulated import rig_leds
from appliance.storage.calibration import CalibrationStore
from tests.conftest import deep_merge
from tests.inprocess_server import build_service, serving
from tests.service_process import wait_for_job

SHAPE = (240, 320)  # the small rig's camera
README_STEPS = (
    ["pitch", "--simulate", "--square-mm", "1.5", "--corners", "10x7"],
    ["sphere", "--simulate", "--radius-mm", "4"],
    ["white", "--simulate", "--height-mm", "0"],
)


def angular_errors_deg(base: list[str], capture: Path, out: Path, capsys) -> tuple[float, float]:
    """Mean and 95th-percentile angular error of a capture's normals, degrees."""
    capsys.readouterr()
    assert main([*base, "reconstruct", str(capture), "--out", str(out)]) == 0, capsys.readouterr().err
    accuracy = json.loads(capsys.readouterr().out)["accuracy"]
    return accuracy["mean_angular_error_deg"], accuracy["p95_angular_error_deg"]


def test_readme_calibration_steps_then_a_capture(tmp_path, write_config, capsys):
    base = ["--config", str(write_config())]
    assert main([*base, "capture", "--out", str(tmp_path / "plain")]) == 0
    for step in README_STEPS:  # each into the default folder, the installed calibration
        assert main([*base, "calibrate", *step]) == 0, capsys.readouterr().err
    record = read_record(tmp_path / "store" / "calibration")
    # The simulator renders no distortion: the board supports no coefficient.
    assert not record.distortion.any()
    assert all(led.gain is not None and led.position_mm is not None for led in record.leds.values())

    assert main([*base, "capture", "--out", str(tmp_path / "calibrated")]) == 0
    assert (tmp_path / "calibrated" / "calibration" / "calibration.json").is_file()
    # Judged with the finger's height held at the configured nominal one (0 mm), not fitted.
    # The default residual anchor fits that height on a cost that is flat over about 0.5 mm,
    # so any change to the frames moves it anywhere in there: a per-pixel gain common to all
    # LEDs (which leaves every normal as it is) of 0.2 % moved the mean error by 0.2 degrees.
    # With the height held, the comparison is about the calibration alone. Both captures are
    # the same frames (the simulator's seed).
    judge = ["--config", str(write_config({"pipeline": {"depth_anchor": "nominal"}}, name="judge.yaml"))]
    calibrated = angular_errors_deg(judge, tmp_path / "calibrated", tmp_path / "res_cal", capsys)
    uncalibrated = angular_errors_deg(judge, tmp_path / "plain", tmp_path / "res_plain", capsys)
    # The simulated rig is built exactly to its design, so calibration has nothing to gain
    # and may lose only its own measuring error (LED positions to about 0.05 mm). Measured:
    # mean 1.611 against 1.619 degrees, 95th percentile 3.017 against 3.029 (the height 0 mm
    # is the finger's median less 0.85 mm, hence more than the 1.0 degree a fitted height
    # gives). The margin of 0.01 degree lets the rest of the pipeline change a little
    # without failing here.
    assert calibrated[0] <= uncalibrated[0] + 0.01, (calibrated, uncalibrated)
    assert calibrated[1] <= uncalibrated[1] + 0.01, (calibrated, uncalibrated)

    assert main([*base, "calibrate", "reset"]) == 0
    assert not (tmp_path / "store" / "calibration").exists()
    assert main([*base, "calibrate", "reset"]) == 0
    assert "no calibration is installed" in capsys.readouterr().out


# LEDs 1 mm off their places (RMS per axis) and 5 % off their brightness (RMS): a rig the
# design does not describe, which the simulated world renders and only calibration finds.
AS_BUILT = {"simulator": {"led_position_error_mm": 1.0, "led_intensity_error": 0.05, "led_error_seed": 4}}


@pytest.mark.parametrize("light_model", ["near", "distant"])
def test_the_readme_steps_measure_a_rig_built_off_its_design(tmp_path, write_config, capsys, light_model):
    config_path = write_config(deep_merge(AS_BUILT, {"rig": {"light_model": light_model}}))
    base = ["--config", str(config_path)]
    for step in README_STEPS:
        assert main([*base, "calibrate", *step]) == 0, capsys.readouterr().err
    record = read_record(tmp_path / "store" / "calibration")
    built = rig_leds(load_config(config_path)[0])
    designed = rig_leds(load_config(write_config({"rig": {"light_model": light_model}}, name="designed.yaml"))[0])
    built_intensities = np.array([led.intensity for led in built])
    # Measured near: positions within 0.09 mm of the built ones (the design is 1.0-2.4 mm
    # off), directions within 0.05 degrees (the design 0.9-3.4), intensities within 0.05 %
    # (built 0.937-1.091 of their mean). A distant model's sphere step measures directions
    # only, where parallel rays fix no point.
    for number, (as_built, as_designed) in enumerate(zip(built, designed), start=1):
        measured = record.led(number)
        assert angle_deg(measured.direction, as_built.direction) < 0.1
        assert angle_deg(as_designed.direction, as_built.direction) > 0.5
        if light_model == "near":
            assert np.linalg.norm(measured.position_mm - np.array(as_built.position_mm)) < 0.15
        else:
            assert measured.position_mm is None
        assert measured.relative_intensity == pytest.approx(built_intensities[number - 1] / built_intensities.mean(),
                                                            abs=0.003)
    assert built_intensities.std() / built_intensities.mean() > 0.04


def test_a_capture_on_a_rig_built_off_its_design_needs_the_calibration(tmp_path, write_config, capsys):
    base = ["--config", str(write_config(AS_BUILT))]
    assert main([*base, "capture", "--out", str(tmp_path / "plain")]) == 0
    for step in README_STEPS:
        assert main([*base, "calibrate", *step]) == 0, capsys.readouterr().err
    assert main([*base, "capture", "--out", str(tmp_path / "calibrated")]) == 0
    # The height held at the nominal one, as in the test above: the calibration alone is judged.
    judge = ["--config", str(write_config(deep_merge(AS_BUILT, {"pipeline": {"depth_anchor": "nominal"}}),
                                          name="judge.yaml"))]
    calibrated = angular_errors_deg(judge, tmp_path / "calibrated", tmp_path / "res_cal", capsys)
    uncalibrated = angular_errors_deg(judge, tmp_path / "plain", tmp_path / "res_plain", capsys)
    # Measured: mean 1.60 degrees calibrated against 3.58 on the design (95th percentile
    # 3.05 against 6.64); the rig as designed gives 1.61 (the test above).
    assert calibrated[0] < 1.8 and calibrated[0] < uncalibrated[0] - 1.0, (calibrated, uncalibrated)


def angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def test_distortion_the_board_supports_is_kept(tmp_path, write_config, capsys):
    base = ["--config", str(write_config()), "calibrate", "pitch", "--simulate", "--out", str(tmp_path / "cal")]
    assert main([*base, "--simulate-k1", "-0.08"]) == 0
    assert json.loads(capsys.readouterr().out)["distortion_terms"] == ["k1"]
    assert read_record(tmp_path / "cal").distortion[0] == pytest.approx(-0.08, abs=0.02)  # k1 trades off against the pitch


def below_the_plane(tmp_path) -> CalibrationRecord:
    """A record whose LED 1 sits under the reference plane: every near-light solve breaks."""
    return CalibrationRecord(created_utc="2026-12-12T10:00:00Z", image_shape=SHAPE,
                             leds={1: LedCalibration(1, position_mm=np.array([20.0, 0.0, -5.0]))})


def test_calibrate_refuses_a_record_that_would_make_captures_fail(tmp_path, write_config, capsys):
    folder = tmp_path / "cal"
    write_record(folder, below_the_plane(tmp_path))
    before = (folder / "calibration.json").read_text()
    assert main(["--config", str(write_config()), "calibrate", "pitch", "--simulate", "--out", str(folder)]) == 2
    assert "would make every capture fail: LED 1 is placed at [20.0, 0.0, -5.0]" in capsys.readouterr().err
    assert (folder / "calibration.json").read_text() == before


def npy_base64(array: np.ndarray) -> str:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return base64.b64encode(buffer.getvalue()).decode()


def wait_for_status(client: httpx.Client, healthy: bool) -> dict:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        state = client.get("/v1/status").json()["calibration"]
        if state["healthy"] is healthy:
            return state
        time.sleep(0.1)
    raise TimeoutError(f"status never showed healthy={healthy}")


def test_api_refuses_reports_and_removes_a_calibration(small_config):
    document = {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z",
                "leds": [{"led": 1, "position_mm": [20.0, 0.0, -5.0]}]}
    with serving(build_service(small_config)) as base, httpx.Client(base_url=base, timeout=30) as client:
        assert client.get("/v1/status").json()["calibration"] == {
            "installed": None, "created_utc": None, "healthy": True, "problem": None}
        refused = client.put("/v1/calibration", json={"document": document})
        assert refused.status_code == 422 and refused.json()["type"].endswith("/invalid_calibration")
        assert "would make every capture fail" in refused.json()["detail"]
        assert client.get("/v1/calibration").status_code == 404

        good = {**document, "leds": [{"led": 1, "gain": "gain_led1.npy"}]}
        body = {"document": good, "gain_maps": {"gain_led1": npy_base64(np.full(SHAPE, 1.1, np.float32))}}
        assert client.put("/v1/calibration", json=body).status_code == 200
        state = client.get("/v1/status").json()["calibration"]
        assert state["healthy"] and state["created_utc"] == "2026-12-12T10:00:00Z" and state["installed"]

        # Written behind the daemon's back, as `appliance calibrate --out` into the store would.
        CalibrationStore(small_config.store.path).remove()
        write_record(small_config.store.path / "calibration", below_the_plane(None))
        state = wait_for_status(client, healthy=False)
        assert "LED 1 is placed at" in state["problem"]
        job = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        assert job["state"] == "failed" and job["error"]["type"] == "calibration_unusable"
        assert "appliance calibrate reset" in job["error"]["detail"]

        assert client.delete("/v1/calibration").status_code == 204
        assert client.delete("/v1/calibration").status_code == 404
        assert wait_for_status(client, healthy=True)["installed"] is None
        job = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        assert job["state"] == "succeeded", job


def _nested(levels: int) -> list:
    value: list = []
    for _ in range(levels):
        value = [value]
    return value


def _gain_base64(kind: str) -> str:
    buffer = io.BytesIO()
    (np.savez if kind == "npz" else np.save)(buffer, np.ones(SHAPE, np.float32))
    return base64.b64encode(buffer.getvalue()).decode()


@pytest.mark.parametrize("change, gain_maps, names", [
    ({"x": _nested(600)}, None, "nests deeper than 16 levels"),
    ({"leds": [{"led": 1, "gain": "gain_led1.npy"}]}, {"gain_led1": "npz"}, "is an .npz archive, not an .npy array"),
    ({"lens": {"camera_matrix": [[0, 0, 0], [0, 0, 0], [0, 0, 0]], "distortion": [0, 0, 0, 0, 0]}}, None,
     "camera matrix is not a camera's"),
    ({"leds": [{"led": 2, "position_mm": [1e308, 1e308, 1e308]}]}, None, "more than 1000 mm"),
    ({"leds": [{"led": 2, "relative_intensity": 1e-320}]}, None, "relative intensity 1e-320 is outside 0.001-1000"),
    ({"created_utc": "yesterday"}, None, "created_utc 'yesterday' is not an ISO 8601 instant"),
    ({"leds": [{"led": 9, "relative_intensity": 1.0}]}, None, "LED 9 is not on this ring of 7"),
    # Accepted as healthy before, and every capture then failed in the solve.
    ({"leds": [{"led": n, "position_mm": [0, 0, 30]} for n in range(1, 8)]}, None,
     "as placed, the LEDs' light directions are degenerate (coplanar)"),
    # The map uploaded under the LED's name, not the file's: it said "gain_led1.npy is missing".
    ({"leds": [{"led": 1, "gain": "gain_led1.npy"}]}, {"led1": "npy"},
     "LED 1: its gain gain_led1.npy is the gain map 'gain_led1', which gain_maps does not hold (it holds 'led1')"),
])
def test_an_impossible_calibration_is_refused_and_nothing_is_installed(small_config, change, gain_maps, names):
    document = {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z",
                "leds": [], **change}
    maps = {name: _gain_base64(kind) for name, kind in gain_maps.items()} if gain_maps else {}
    with serving(build_service(small_config)) as base, httpx.Client(base_url=base, timeout=30) as client:
        refused = client.put("/v1/calibration", json={"document": document, "gain_maps": maps})
        assert refused.status_code == 422 and refused.json()["type"].endswith("/invalid_calibration"), refused.text
        assert names in refused.json()["detail"]
        assert client.get("/v1/calibration").status_code == 404
        assert client.get("/v1/status").json()["calibration"]["healthy"] is True


def test_a_calibration_damaged_in_place_shows_unhealthy_once_a_capture_finds_it(small_config):
    # A gain map truncated in the store changes no version of the calibration: the status
    # said healthy while every capture failed with calibration_unusable, until a restart.
    document = {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z",
                "leds": [{"led": 1, "gain": "gain_led1.npy"}]}
    gain = npy_base64(np.full(SHAPE, 1.1, np.float32))
    with serving(build_service(small_config)) as base, httpx.Client(base_url=base, timeout=30) as client:
        assert client.put("/v1/calibration", json={"document": document, "gain_maps": {"gain_led1": gain}}).status_code == 200
        stored = small_config.store.path / "calibration" / "gain_led1.npy"
        whole = stored.read_bytes()
        stored.write_bytes(whole[:200])
        job = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        assert job["state"] == "failed" and job["error"]["type"] == "calibration_unusable", job
        state = client.get("/v1/status").json()["calibration"]
        assert state["healthy"] is False and state["problem"] == job["error"]["detail"], state
        stored.write_bytes(whole)  # mended where it lies
        job = wait_for_job(client, client.post("/v1/captures", json={}).headers["location"])
        assert job["state"] == "succeeded", job
        assert client.get("/v1/status").json()["calibration"]["healthy"] is True
