"""The results folder is written before the verdict is asked for, so NFIQ 2 scores meanwhile."""

import json

import numpy as np

from appliance.pipeline.lights import LightSet
from appliance.pipeline.reconstruct import Reconstruction, ReconstructionSettings
from appliance.reconstruction.run import write_result_folder
from appliance.storage.capture_folder import CaptureData

EVERY_OTHER_FILE = ("normals.npy", "depth.npy", "albedo.npy", "confidence.npy", "mask.png", "normals.png",
                    "albedo.png", "confidence.png", "depth.png", "ridges.png", "fingerprint.png", "truth/depth.npy")


def small_result(shape=(24, 32)) -> tuple[CaptureData, Reconstruction]:
    mask = np.zeros(shape, bool)
    mask[4:20, 6:26] = True
    normals = np.where(mask[..., None], np.float32([0.0, 0.0, 1.0]), np.nan).astype(np.float32)
    depth = np.where(mask, np.float32(1.5), np.nan).astype(np.float32)
    result = Reconstruction(mask=mask, normals=normals, albedo=depth.copy(), depth=depth, confidence=depth / 2,
                            lights_used=mask.astype(np.uint8) * 7, ridges=np.full(shape, 128, np.uint8),
                            fingerprint=np.full((40, 30), 200, np.uint8), timings_s={"mask": 0.1},
                            figures={"mask_pixels": int(mask.sum())})
    directions = np.array([[0.5, 0.0, 0.87], [-0.25, 0.43, 0.87], [-0.25, -0.43, 0.87]])
    data = CaptureData(frames=np.zeros((3, *shape), np.uint8), lights=LightSet(directions, np.zeros(3, bool),
                       np.ones(3), np.zeros(3)), bit_depth=8, led_numbers=[1, 2, 3], pixel_pitch_mm=0.05,
                       truth={"depth": depth, "normals": normals, "mask": mask})
    return data, result


def test_the_verdict_is_asked_for_once_every_other_file_is_written(tmp_path):
    data, result = small_result()
    asked = []

    def quality() -> dict:
        asked.append(sorted(name for name in EVERY_OTHER_FILE if not (tmp_path / name).is_file()))
        return {"verdict": "accept", "nfiq2": 61}

    summary = write_result_folder(tmp_path, data, result, ReconstructionSettings(), quality=quality)
    assert asked == [[]]  # asked once, with nothing missing
    written = json.loads((tmp_path / "result.json").read_text())
    assert written == summary and written["quality"] == {"verdict": "accept", "nfiq2": 61}
