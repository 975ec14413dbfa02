"""Reconstruct a capture and write its results folder."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from appliance import __version__
from appliance.pipeline.evaluate import accuracy_figures
from appliance.pipeline.reconstruct import Reconstruction, ReconstructionSettings, reconstruct
from appliance.reconstruction.inputs import calibrated_inputs
from appliance.storage.capture_folder import CaptureData, write_truth
from appliance.storage.results import write_result_files, write_summary


def run_pipeline(data: CaptureData, settings: ReconstructionSettings) -> Reconstruction:
    """Reconstruct a capture, flat-fielded and undistorted by its calibration if it has one."""
    frames, ambient, gains = calibrated_inputs(data)
    result = reconstruct(
        frames,
        data.lights,
        bit_depth=data.bit_depth,
        ambient=ambient,
        pixel_pitch_mm=data.pixel_pitch_mm,
        mask=data.mask,
        gains=gains,
        settings=settings,
    )
    if data.truth and "normals" in data.truth and "mask" in data.truth:
        result.figures["accuracy"] = accuracy_figures(
            result.normals, result.depth, result.mask, data.truth, solved=result.confidence > 0
        )
    return result


def write_result_folder(
    folder: Path,
    data: CaptureData,
    result: Reconstruction,
    settings: ReconstructionSettings,
    *,
    quality: Callable[[], dict[str, Any] | None] = lambda: None,
) -> dict[str, Any]:
    """Write the results folder, with the capture's ``truth/`` beside it when it has one.

    ``quality`` returns the verdict (``reconstruction.assess``); it is called once every
    other file is written, so that NFIQ 2 can score the print meanwhile. The capture's
    ``finger`` and ``subject`` (from its capture.json) are written beside it.
    """
    depth_png = write_result_files(folder, result)
    if data.truth:
        write_truth(folder / "truth", data.truth)
    description = {
        "software": f"fingerprint-appliance {__version__}",
        "method": "lambertian",
        "light_model": "near" if data.lights.any_near else "distant",
        "leds": data.led_numbers,
        "parameters": dataclasses.asdict(settings),
        "finger": data.metadata.get("finger", 0),
        "subject": data.metadata.get("subject"),
        "quality": quality(),
    }
    return write_summary(folder, result, pixel_pitch_mm=data.pixel_pitch_mm, depth_png=depth_png,
                         description=description)
