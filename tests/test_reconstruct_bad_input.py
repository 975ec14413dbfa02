"""``appliance reconstruct`` on hostile folders and arguments: a message and exit 2, never a
traceback, and never a long run on a folder that asks for one."""

from __future__ import annotations

import json
import pickle
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from appliance.cli import main


@pytest.fixture(scope="module")
def good_capture(tmp_path_factory) -> Path:
    """One simulated capture of the small rig, copied by every case."""
    from tests.conftest import small_rig_config

    folder = tmp_path_factory.mktemp("good")
    config = small_rig_config(folder)
    assert main(["--config", str(config), "capture", "--out", str(folder / "capture")]) == 0
    return folder / "capture"


def edit_json(name: str, change):
    def edit(folder: Path) -> None:
        path = folder / name
        document = json.loads(path.read_text())
        change(document)
        path.write_text(json.dumps(document))
    return edit


def set_key(key, value):
    return edit_json("capture.json", lambda document: document.__setitem__(key, value))


def set_led(key, value, led=0):
    def change(document):
        document["leds"][led].pop("direction", None)
        if key == "direction":
            document["leds"][led].pop("position_mm", None)
        document["leds"][led][key] = value
    return edit_json("capture.json", change)


def write(name: str, data: bytes | str):
    def edit(folder: Path) -> None:
        path = folder / name
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return edit


def save_npy(name: str, array) -> callable:
    def edit(folder: Path) -> None:
        np.save(folder / name, array, allow_pickle=True)
    return edit


def pickled_npy(folder: Path) -> None:
    np.save(folder / "truth" / "normals.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True)


def raw_pickle(folder: Path) -> None:
    (folder / "truth" / "depth.npy").write_bytes(pickle.dumps({"x": 1}))


def many_leds(folder: Path) -> None:
    path = folder / "capture.json"
    document = json.loads(path.read_text())
    document["leds"] = [{**document["leds"][0], "led": n, "image": f"led{n}.png"} for n in range(1, 1001)]
    path.write_text(json.dumps(document))


def deeply_nested(folder: Path) -> None:
    path = folder / "capture.json"
    text = path.read_text()
    path.write_text(text[:-1] + ', "extra": ' + "[" * 100_000 + "]" * 100_000 + "}")


def mask_of_another_size(folder: Path) -> None:
    cv2.imwrite(str(folder / "truth" / "mask.png"), np.zeros((10, 12), np.uint8))


def diligent(folder: Path, names: bytes, directions: str = "0 0 1\n0.5 0 0.87\n0 0.5 0.87\n") -> None:
    for path in list(folder.iterdir()):
        if path.is_dir():
            shutil.rmtree(path)
        elif path.suffix != ".png" or not path.name.startswith("led"):
            path.unlink()
    (folder / "filenames.txt").write_bytes(names)
    (folder / "light_directions.txt").write_text(directions)


def symlink_loop(folder: Path) -> None:
    (folder / "led3.png").unlink()
    (folder / "led3.png").symlink_to("led3.png")


def png_header_only(width: int, height: int) -> bytes:
    """A PNG's signature and header declaring ``width x height``: what a decoder reads first."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)) + chunk(b"IEND", b"")


def partial_truth(folder: Path) -> None:
    (folder / "truth" / "normals.npy").unlink()
    (folder / "truth" / "mask.png").unlink()


def huge_integer_intensity(folder: Path) -> None:
    path = folder / "capture.json"
    document = json.loads(path.read_text())
    document["leds"][0]["intensity"] = 10**400  # JSON integers have no size limit
    path.write_text(json.dumps(document))


def float_frames(first_value: float):
    """Every frame as a float32 TIFF, the first LED's holding ``first_value`` in one corner."""
    def edit(folder: Path) -> None:
        path = folder / "capture.json"
        document = json.loads(path.read_text())
        entries = document["leds"] + [{"image": document[key]} for key in ("ambient", "ambient_after") if document.get(key)]
        for entry in entries:
            image = cv2.imread(str(folder / entry["image"]), cv2.IMREAD_UNCHANGED).astype(np.float32)
            if entry is document["leds"][0]:
                image[:4, :4] = first_value
            name = entry["image"].replace(".png", ".tiff")
            cv2.imwrite(str(folder / name), image)
            entry["image"] = name
        for key in ("ambient", "ambient_after"):
            if document.get(key):
                document[key] = document[key].replace(".png", ".tiff")
        path.write_text(json.dumps(document))
    return edit


HUGE, TINY = 1e300, 1e-300
FOLDER_CASES = {
    "nested-json": (deeply_nested, "nested too deeply"),
    "pitch-huge": (set_key("pixel_pitch_mm", HUGE), "pixel_pitch_mm"),
    "pitch-tiny": (set_key("pixel_pitch_mm", TINY), "pixel_pitch_mm"),
    "position-huge": (set_led("position_mm", [HUGE, 0.0, HUGE]), "position_mm"),
    "position-tiny": (set_led("position_mm", [TINY, 0.0, TINY]), "position_mm"),
    "direction-zero": (set_led("direction", [0.0, 0.0, 0.0]), "zero length"),
    "direction-below": (set_led("direction", [1.0, 0.0, -0.2]), "direction"),
    "intensity-huge": (edit_json("capture.json", lambda d: d["leds"][0].update(intensity=HUGE)), "intensity"),
    "intensity-tiny": (edit_json("capture.json", lambda d: d["leds"][0].update(intensity=TINY)), "intensity"),
    "anisotropy-huge": (edit_json("capture.json", lambda d: d["leds"][0].update(anisotropy=HUGE)), "anisotropy"),
    "too-many-leds": (many_leds, "at most"),
    "truth-corrupt": (write("truth/normals.npy", b"\x93NUMPY garbage"), "truth/normals.npy"),
    "truth-pickled-npy": (pickled_npy, "truth/normals.npy"),
    "truth-raw-pickle": (raw_pickle, "truth/depth.npy"),
    "truth-wrong-shape": (save_npy("truth/normals.npy", np.zeros((4, 4, 3), np.float32)), "truth/normals.npy"),
    "truth-wrong-dtype": (save_npy("truth/depth.npy", np.array(["a"] * 4)), "truth/depth.npy"),
    "truth-mask-size": (mask_of_another_size, "truth/mask.png"),
    "truth-mask-corrupt": (write("truth/mask.png", b"\x89PNG broken"), "mask.png"),
    "image-symlink-loop": (symlink_loop, "cannot be followed"),
    "image-name-nul": (edit_json("capture.json", lambda d: d["leds"][0].update(image="a\u0000b")), "NUL"),
    "image-declared-huge": (write("led2.png", png_header_only(9000, 9000)), "led2.png is 9000x9000 pixels"),
    "image-declared-enormous": (write("led2.png", png_header_only(16000, 16000)), "led2.png is larger than Pillow"),
    "intensity-integer-overflow": (huge_integer_intensity, "intensity"),
    "truth-partial": (partial_truth, "truth/ holds depth.npy without normals.npy, mask.png"),
    "frame-negative-float": (float_frames(-1e30), "holds non-finite values or values below -1023"),
    "frame-infinite-float": (float_frames(float("inf")), "holds non-finite values"),
    "frame-pixel-types-differ": (lambda f: cv2.imwrite(str(f / "led2.png"), np.zeros((240, 320), np.uint8)),
                                 "is uint16, led2.png is uint8"),
    "image-is-a-folder": (lambda f: ((f / "led2.png").unlink(), (f / "led2.png").mkdir()), "led2.png is not a regular file"),
    "diligent-mask-is-a-folder": (lambda f: (diligent(f, b"led1.png\nled2.png\nled3.png\n"), (f / "mask.png").mkdir()),
                                  "mask.png is not a regular file"),
    "diligent-not-utf8": (lambda f: diligent(f, b"led1.png\nled2.png\n\xff\xfe.png\n"), "filenames.txt"),
    "diligent-direction-below": (lambda f: diligent(f, b"led1.png\nled2.png\nled3.png\n",
                                                    "0 0 1\n1 0 -1e-300\n0 0.5 0.87\n"), "light_directions.txt"),
    "diligent-too-many": (lambda f: diligent(f, b"led1.png\n" * 65), "at most 64"),
}


@pytest.mark.parametrize("damage,message", FOLDER_CASES.values(), ids=FOLDER_CASES.keys())
def test_a_hostile_folder_is_bad_input(good_capture, tmp_path, write_config, capsys, damage, message):
    folder = tmp_path / "capture"
    shutil.copytree(good_capture, folder)
    damage(folder)
    code = main(["--config", str(write_config()), "reconstruct", str(folder), "--out", str(tmp_path / "res")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "res").exists()


def regular_file(tmp_path: Path) -> str:
    (tmp_path / "a-file").write_text("x")
    return str(tmp_path / "a-file" / "res")


ARGUMENT_CASES = {
    "pitch-inf": (["--pitch-mm", "inf"], None, "--pitch-mm"),
    "pitch-huge": (["--pitch-mm", "1e300"], None, "--pitch-mm"),
    "pitch-nan": (["--pitch-mm", "nan"], None, "--pitch-mm"),
    "out-in-proc": ([], lambda tmp: "/proc/appliance-results", "--out"),
    "out-in-sys": ([], lambda tmp: "/sys/appliance-results", "--out"),
    "out-under-a-file": ([], regular_file, "--out"),
}


@pytest.mark.parametrize("extra,out,message", ARGUMENT_CASES.values(), ids=ARGUMENT_CASES.keys())
def test_a_bad_argument_is_bad_input(good_capture, tmp_path, write_config, capsys, extra, out, message):
    target = out(tmp_path) if out else str(tmp_path / "res")
    code = main(["--config", str(write_config()), "reconstruct", str(good_capture), "--out", target, *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err


def test_reconstruct_reports_progress_on_stderr(good_capture, tmp_path, write_config, capsys):
    assert main(["--config", str(write_config()), "reconstruct", str(good_capture), "--out", str(tmp_path / "res")]) == 0
    output = capsys.readouterr()
    json.loads(output.out)  # stdout stays the JSON report
    stages = [line.split(" (")[0] for line in output.err.splitlines() if line.startswith("reconstruct: ")]
    assert stages == [f"reconstruct: reading {good_capture}", "reconstruct: reconstructing 7 frames of 320x240",
                      f"reconstruct: assessing the print and writing results into {tmp_path / 'res'}"]
