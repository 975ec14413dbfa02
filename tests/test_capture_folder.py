"""Reading capture and DiLiGenT folders: every bad input is a clear BadInput."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from tests.conftest import subprocess_env

from appliance.errors import BadInput
from appliance.storage.capture_folder import read_capture_folder, read_diligent_folder, read_input_folder

DIRECTIONS = [[0.5, 0.0, 0.866], [-0.25, 0.433, 0.866], [-0.25, -0.433, 0.866], [0.0, 0.5, 0.866]]


def make_folder(path, *, leds=None, shape=(40, 50), bit_depth=8, **meta_overrides):
    path.mkdir(parents=True, exist_ok=True)
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    entries = []
    for k, direction in enumerate(DIRECTIONS, start=1):
        cv2.imwrite(str(path / f"led{k}.png"), np.full(shape, 50 + 10 * k, dtype))
        entries.append({"image": f"led{k}.png", "direction": direction})
    meta = {"format": "fingerprint-capture", "version": 1, "bit_depth": bit_depth, "leds": leds or entries,
            "pixel_pitch_mm": 0.05, "exposure_us": 4000}
    meta.update(meta_overrides)
    (path / "capture.json").write_text(json.dumps(meta))
    return path


def test_reads_a_valid_folder_and_keeps_extra_keys(tmp_path):
    data = read_capture_folder(make_folder(tmp_path / "c"))
    assert data.frames.shape == (4, 40, 50)
    assert np.allclose(np.linalg.norm(data.lights.vectors, axis=1), 1.0)
    assert data.metadata["exposure_us"] == 4000
    assert data.pixel_pitch_mm == 0.05


def test_directions_are_normalised(tmp_path):
    leds = [{"image": f"led{k}.png", "direction": [2 * v for v in d]} for k, d in enumerate(DIRECTIONS, 1)]
    data = read_capture_folder(make_folder(tmp_path / "c", leds=leds))
    assert np.allclose(data.lights.vectors, np.array(DIRECTIONS) / np.linalg.norm(DIRECTIONS, axis=1)[:, None])


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda p: (p / "led2.png").unlink(), "led2.png is missing"),
        (lambda p: (p / "led3.png").write_bytes(b"not a png"), "led3.png is not a readable image"),
        (lambda p: cv2.imwrite(str(p / "led4.png"), np.zeros((41, 50), np.uint8)), "differ in size"),
        (lambda p: (p / "capture.json").unlink(), "no capture.json"),
        (lambda p: (p / "capture.json").write_text("{not json"), "not valid JSON"),
    ],
)
def test_bad_files(tmp_path, mutate, message):
    folder = make_folder(tmp_path / "c")
    mutate(folder)
    with pytest.raises(BadInput, match=message):
        read_capture_folder(folder)


@pytest.mark.parametrize("key", ["format", "version", "bit_depth", "leds"])
def test_missing_required_key(tmp_path, key):
    folder = make_folder(tmp_path / "c")
    meta = json.loads((folder / "capture.json").read_text())
    del meta[key]
    (folder / "capture.json").write_text(json.dumps(meta))
    with pytest.raises(BadInput, match=f"required key '{key}'"):
        read_capture_folder(folder)


@pytest.mark.parametrize(
    "leds, message",
    [
        ([{"image": "led1.png", "direction": [0, 0, 1]}, {"image": "led2.png", "direction": [1, 0, 1]}],
         "at least 3 LEDs"),
        ([{"image": f"led{k}.png", "direction": [0, 0, 0] if k == 2 else d} for k, d in enumerate(DIRECTIONS, 1)],
         "LED 2 direction has zero length"),
        ([{"image": f"led{k}.png", "direction": d, "position_mm": [1, 1, 1]} for k, d in enumerate(DIRECTIONS, 1)],
         "exactly one of"),
        ([{"image": f"led{k}.png"} for k in range(1, 5)], "exactly one of"),
        ([{"image": f"led{k}.png", "direction": [1, "a", 1]} for k in range(1, 5)], "3 numbers"),
        ([{"image": "../../etc/passwd", "direction": d} for d in DIRECTIONS], "outside the capture folder"),
        ([{"image": f"led{k}.png", "position_mm": [1, 1, -3]} for k in range(1, 5)], "above the reference plane"),
    ],
)
def test_bad_led_entries(tmp_path, leds, message):
    with pytest.raises(BadInput, match=message):
        read_capture_folder(make_folder(tmp_path / "c", leds=leds))


def test_bit_depth_must_match_images(tmp_path):
    folder = make_folder(tmp_path / "c", bit_depth=8)
    meta = json.loads((folder / "capture.json").read_text())
    (folder / "capture.json").write_text(json.dumps({**meta, "bit_depth": 12}))
    with pytest.raises(BadInput, match="images are 8-bit"):
        read_capture_folder(folder)
    folder = make_folder(tmp_path / "d", bit_depth=10)
    cv2.imwrite(str(folder / "led1.png"), np.full((40, 50), 2000, np.uint16))
    with pytest.raises(BadInput, match="above the 10-bit maximum"):
        read_capture_folder(folder)


def test_diligent_layout(tmp_path):
    folder = tmp_path / "dil"
    folder.mkdir()
    names = []
    for k in range(4):
        cv2.imwrite(str(folder / f"{k:03d}.png"), np.full((30, 20, 3), 1000 * (k + 1), np.uint16))
        names.append(f"{k:03d}.png")
    (folder / "filenames.txt").write_text("\n".join(names) + "\n")
    np.savetxt(folder / "light_directions.txt", np.array(DIRECTIONS) * 3)
    np.savetxt(folder / "light_intensities.txt", np.ones((4, 3)) * 2)
    cv2.imwrite(str(folder / "mask.png"), np.full((30, 20), 255, np.uint8))
    data = read_input_folder(folder)
    assert data.frames.shape == (4, 30, 20) and data.pixel_pitch_mm is None
    assert np.allclose(data.lights.intensities, 2.0)
    assert data.mask.all()
    np.savetxt(folder / "light_intensities.txt", np.array([1.0, 2.0, 3.0, 4.0]))  # one column, one per image
    assert np.allclose(read_input_folder(folder).lights.intensities, [1.0, 2.0, 3.0, 4.0])
    np.savetxt(folder / "light_directions.txt", np.array(DIRECTIONS[:3]))
    with pytest.raises(BadInput, match="4 images in filenames.txt but 3 light directions"):
        read_diligent_folder(folder)


def test_neither_layout(tmp_path):
    with pytest.raises(BadInput, match="neither a capture folder"):
        read_input_folder(tmp_path)


def test_cli_reconstruct_bad_folder_exits_2_without_traceback(tmp_path):
    folder = make_folder(tmp_path / "c")
    (folder / "led2.png").unlink()
    done = subprocess.run([sys.executable, "-m", "appliance", "reconstruct", str(folder), "--out", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=60, env=subprocess_env())
    assert done.returncode == 2, done.stderr
    assert "led2.png is missing" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("value, message", [("one", "counted from 1"), (0, "counted from 1"), (True, "counted from 1")])
def test_led_numbers_must_count_from_one(tmp_path, value, message):
    leds = [{"image": f"led{k}.png", "direction": d, "led": value if k == 2 else k} for k, d in enumerate(DIRECTIONS, 1)]
    with pytest.raises(BadInput, match=message):
        read_capture_folder(make_folder(tmp_path / "c", leds=leds))


def test_an_led_listed_twice_is_refused(tmp_path):
    leds = [{"image": f"led{k}.png", "direction": d, "led": 1 if k == 3 else k} for k, d in enumerate(DIRECTIONS, 1)]
    with pytest.raises(BadInput, match="LED 1 appears twice"):
        read_capture_folder(make_folder(tmp_path / "c", leds=leds))


def test_one_image_for_two_leds_is_refused(tmp_path):
    # Read as two LEDs' frames, one image gave a capture verdict 'accept'.
    leds = [{"image": "led1.png" if k == 2 else f"led{k}.png", "direction": d} for k, d in enumerate(DIRECTIONS, 1)]
    with pytest.raises(BadInput, match="LED 2: its image led1.png is also LED 1's; each LED needs its own frame"):
        read_capture_folder(make_folder(tmp_path / "c", leds=leds))
    with pytest.raises(BadInput, match="ambient image led3.png is also LED 3's"):
        read_capture_folder(make_folder(tmp_path / "d", ambient="led3.png"))


def test_a_colour_frame_among_grey_ones_is_read_as_grey_at_their_depth(tmp_path):
    # A 16-bit colour frame was averaged to float32 and refused: "led1.png is uint16,
    # led3.png is float32".
    folder = make_folder(tmp_path / "c", bit_depth=16)
    colour = np.dstack([np.full((40, 50), value, np.uint16) for value in (70, 80, 91)])
    cv2.imwrite(str(folder / "led3.png"), colour)
    data = read_capture_folder(folder)
    assert data.frames.dtype == np.uint16 and int(data.frames[2, 0, 0]) == 80
