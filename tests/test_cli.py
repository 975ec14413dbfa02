"""``appliance capture`` then ``appliance reconstruct`` from the shell on the default config."""

import json
import subprocess
import sys

import numpy as np

from tests.conftest import subprocess_env


def appliance(*args, cwd):
    return subprocess.run([sys.executable, "-m", "appliance", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=subprocess_env())


def test_capture_then_reconstruct_default_config(tmp_path):
    # The packaged default config (cwd has no config.yaml).
    done = appliance("capture", "--out", "cap", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    meta = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert len(meta["leds"]) == 7 and "position_mm" in meta["leds"][0]
    assert (tmp_path / "cap" / "truth" / "normals.npy").is_file()

    done = appliance("reconstruct", "cap", "--out", "res", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    results = tmp_path / "res"
    for name in ("normals.npy", "depth.npy", "albedo.npy", "confidence.npy", "mask.png", "normals.png",
                 "albedo.png", "depth.png", "ridges.png", "fingerprint.png", "result.json", "truth/normals.npy"):
        assert (results / name).is_file(), name
    normals = np.load(results / "normals.npy")
    assert normals.shape == (480, 640, 3) and normals.dtype == np.float32
    summary = json.loads((results / "result.json").read_text())
    assert summary["method"] == "lambertian" and summary["depth_unit"] == "mm"
    assert summary["figures"]["accuracy"]["evaluated_pixels"] > 0

    again = appliance("reconstruct", "cap", "--out", "res", cwd=tmp_path)
    assert again.returncode == 2 and "exists already" in again.stderr


def test_reconstruct_led_subset_and_pitch(tmp_path):
    assert appliance("capture", "--out", "cap", "--leds", "1,3,5,7", cwd=tmp_path).returncode == 0
    done = appliance("reconstruct", "cap", "--out", "res", "--leds", "1,3,7", "--pitch-mm", "0.05", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "res" / "result.json").read_text())
    assert summary["leds"] == [1, 3, 7] and summary["pixel_pitch_mm"] == 0.05
    bad = appliance("reconstruct", "cap", "--out", "res2", "--leds", "1,2,3", cwd=tmp_path)
    assert bad.returncode == 2 and "LED 2 is not in this capture" in bad.stderr


def test_bad_arguments_exit_2(tmp_path):
    done = appliance("reconstruct", "nowhere", "--out", "x", "--leds", "1,0,3", cwd=tmp_path)
    assert done.returncode == 2 and "numbered from 1" in done.stderr
