"""From frames to stored files: the glue the service and the CLI share.

It turns captured frames and the rig's configuration into a ``CaptureData``, runs the
pipeline on it and writes capture and results folders.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from appliance import __version__
from appliance.capture.sequencer import CapturedFrames
from appliance.config import AppConfig, PipelineConfig
from appliance.pipeline.evaluate import accuracy_figures
from appliance.pipeline.lights import LightSet
from appliance.pipeline.reconstruct import Reconstruction, ReconstructionSettings, reconstruct
from appliance.storage.capture_folder import CaptureData, write_truth
from appliance.storage.results import write_results


def rig_lights(config: AppConfig, led_numbers: list[int]) -> LightSet:
    """The configured ring as the pipeline's lights, for the given 1-based LEDs."""
    ring = config.rig.leds
    positions = np.array(ring.positions_mm())[np.asarray(led_numbers) - 1]
    count = len(led_numbers)
    near = config.rig.light_model == "near"
    vectors = positions if near else positions / np.linalg.norm(positions, axis=1, keepdims=True)
    return LightSet(
        vectors=vectors,
        near=np.full(count, near),
        intensities=np.full(count, ring.intensity),
        anisotropy=np.full(count, ring.anisotropy if near else 0.0),
    )


def capture_data(captured: CapturedFrames, config: AppConfig) -> CaptureData:
    truth = captured.ground_truth
    return CaptureData(
        frames=captured.frames,
        lights=rig_lights(config, captured.leds),
        bit_depth=captured.bit_depth,
        led_numbers=captured.leds,
        ambient=captured.ambient,
        ambient_after=captured.ambient_after,
        pixel_pitch_mm=config.rig.pixel_pitch_mm,
        truth={k: truth[k] for k in ("normals", "depth", "mask")} if truth else None,
        metadata={
            "timings_s": captured.timings_s,
            "frame_timestamps": captured.frame_timestamps(),
            "acceptance": captured.acceptance,
        },
    )


def reconstruction_settings(pipeline: PipelineConfig) -> ReconstructionSettings:
    return ReconstructionSettings(
        shadow_fraction=pipeline.shadow_fraction,
        saturation_fraction=pipeline.saturation_fraction,
        specular_rejection=pipeline.specular_rejection,
        specular_cone_deg=pipeline.specular_cone_deg,
        near_light_iterations=pipeline.near_light_iterations,
        nominal_height_mm=pipeline.nominal_height_mm,
        depth_anchor=pipeline.depth_anchor,
        integration=pipeline.integration,
    )


def run_pipeline(data: CaptureData, settings: ReconstructionSettings) -> Reconstruction:
    result = reconstruct(
        data.frames,
        data.lights,
        bit_depth=data.bit_depth,
        ambient=data.ambient,
        pixel_pitch_mm=data.pixel_pitch_mm,
        mask=data.mask,
        settings=settings,
    )
    if data.truth and "normals" in data.truth and "mask" in data.truth:
        result.figures["accuracy"] = accuracy_figures(result.normals, result.depth, result.mask, data.truth)
    return result


def write_result_folder(
    folder: Path, data: CaptureData, result: Reconstruction, settings: ReconstructionSettings
) -> dict[str, Any]:
    """Write the results folder, with the capture's ``truth/`` beside it when it has one."""
    description = {
        "software": f"fingerprint-appliance {__version__}",
        "method": "lambertian",
        "light_model": "near" if data.lights.any_near else "distant",
        "leds": data.led_numbers,
        "parameters": dataclasses.asdict(settings),
    }
    summary = write_results(folder, result, pixel_pitch_mm=data.pixel_pitch_mm, description=description)
    if data.truth:
        write_truth(folder / "truth", data.truth)
    return summary
