"""The benches' rig: built with errors, as a real one is, and measured by the product's own
calibration procedure before any finger is reconstructed.

A real ring's LEDs sit off their drawing and differ in brightness; the pipeline knows them
only through the calibration (``appliance calibrate pitch``, ``sphere`` and ``white``).
Handing the pipeline the renderer's own LEDs would measure a rig nobody can build. So the
benches render with the simulator's as-built errors (``AS_BUILT``), run those three steps
with ``--simulate`` on the same rig, and reconstruct with the record they wrote, through
the same functions a capture goes through. ``--rig as-designed`` gives the old way: no
errors, the design handed over.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import io
import json
import tempfile
from pathlib import Path

import numpy as np
import yaml

from appliance.calibration.record import CalibrationRecord, read_record_if_present
from appliance.cli import main as appliance_main
from appliance.config import AppConfig
from appliance.pipeline.lights import LightSet
from appliance.reconstruction.inputs import calibrated_frames, calibrated_rig

# LEDs 0.5 mm off their place (RMS per axis) and 5 % off their brightness (RMS): a ring
# assembled by hand; 1 mm and 5 % calibrated as well (0.88 and 1.06 degrees either way).
AS_BUILT = {"led_position_error_mm": 0.5, "led_intensity_error": 0.05, "led_error_seed": 7}
CALIBRATION_STEPS = ("pitch", "sphere", "white")
RIGS = ("as-built", "as-designed")


def add_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rig", choices=RIGS, default="as-built",
                        help="as-built: LEDs off their design, calibrated by `appliance calibrate --simulate` "
                             "(default); as-designed: the renderer's LEDs handed to the pipeline")


def simulator_settings(rig: str) -> dict:
    """What the simulator section takes for ``rig``."""
    return dict(AS_BUILT) if rig == "as-built" else {}


@dataclasses.dataclass(frozen=True)
class PipelineInputs:
    """A capture's frames as the pipeline takes them, with its lights, gains and pitch."""

    frames: np.ndarray
    ambient: np.ndarray | None
    lights: LightSet
    gains: np.ndarray | None
    pixel_pitch_mm: float | None


def pipeline_inputs(config: AppConfig, rig: str, frames: np.ndarray, ambient: np.ndarray) -> PipelineInputs:
    """Frames ``(K, H, W)`` of LEDs 1..K and their ambient, calibrated as a capture is."""
    led_numbers = list(range(1, len(frames) + 1))
    record = calibration(_rig_of(config)) if rig == "as-built" else None
    lights, pitch = calibrated_rig(config, led_numbers, record)
    frames, ambient, gains = calibrated_frames(frames, ambient, led_numbers, record)
    return PipelineInputs(frames, ambient, lights, gains, pitch)


def _rig_of(config: AppConfig) -> str:
    """What the calibration depends on (camera, rig, the simulator's sensor and LED errors),
    as a key: every finger and pose of one rig shares one calibration, made once (its
    sensor noise has the simulator's default seed, not each finger's)."""
    scene = config.simulator.model_dump(include={"led_position_error_mm", "led_intensity_error", "led_error_seed",
                                                 "exposure_gain", "full_well_electrons", "read_noise_electrons",
                                                 "ambient_level"})
    return json.dumps({"camera": config.camera.model_dump(), "rig": config.rig.model_dump(), "simulator": scene},
                      sort_keys=True)


@functools.lru_cache(maxsize=None)
def calibration(rig_key: str) -> CalibrationRecord:
    """The record of ``appliance calibrate pitch|sphere|white --simulate`` on that rig."""
    with tempfile.TemporaryDirectory() as folder:
        config_file = Path(folder) / "config.yaml"
        config_file.write_text(yaml.safe_dump({**json.loads(rig_key), "store": {"path": str(Path(folder) / "store")}}))
        for step in CALIBRATION_STEPS:
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = appliance_main(["--config", str(config_file), "calibrate", step, "--simulate",
                                       "--out", str(Path(folder) / "calibration")])
            if code != 0:  # the command says why on stderr
                raise RuntimeError(f"calibrate {step} --simulate failed ({code}): {err.getvalue()}{out.getvalue()}")
        return read_record_if_present(Path(folder) / "calibration")
