"""What the pipeline is given: captured frames and the rig's configuration as a
``CaptureData``, the installed calibration (checked to be usable), the pipeline's
settings, and the frames and gain maps corrected by the capture's calibration."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from appliance.calibration.apply import apply_calibration, calibrated_gains, calibrated_pitch_mm, undistort_frames
from appliance.calibration.record import CalibrationRecord, read_record_if_present
from appliance.config import AppConfig, PipelineConfig
from appliance.errors import BadInput, CalibrationUnusable, InvalidCalibration
from appliance.pipeline.lights import LightSet, check_not_degenerate
from appliance.pipeline.reconstruct import ReconstructionSettings
from appliance.storage.capture_folder import CaptureData

if TYPE_CHECKING:  # the sequencer's module (and its acceptance checks) only for captures taken here
    from appliance.capture.sequencer import CapturedFrames

# The installed calibration's folder inside the state directory.
CALIBRATION_FOLDER = "calibration"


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


def calibration_problems(record: CalibrationRecord, config: AppConfig) -> list[str]:
    """What in ``record`` would make captures with this rig fail; empty when it is usable.

    The same corrections a capture gets, applied to every configured LED: the gain maps
    on the undistorted grid must be finite and positive, the calibrated lights must lie
    above the reference plane, and the record must be made for the camera's image size.
    """
    shape = (config.camera.height, config.camera.width)
    if record.image_shape is not None and tuple(record.image_shape) != shape:
        return [f"it was made at {record.image_shape[1]}x{record.image_shape[0]} pixels, "
                f"the camera gives {shape[1]}x{shape[0]}"]
    led_numbers = list(range(1, config.rig.leds.count + 1))
    problems = _record_problems(record)
    if problems:  # what follows applies the record, which these would break
        return problems
    try:
        gains = calibrated_gains(record, led_numbers, shape)
    except BadInput as exc:
        return [exc.detail]
    for number, gain in zip(led_numbers, gains):
        bad = ~(np.isfinite(gain) & (gain > 0))
        if bad.any():
            problems.append(f"LED {number}'s gain map is zero, negative or not finite at {bad.mean():.1%} of "
                            "the pixels once undistorted")
    lights = apply_calibration(rig_lights(config, led_numbers), led_numbers, record)
    for number, vector, intensity in zip(led_numbers, lights.vectors, lights.intensities):
        if not (np.all(np.isfinite(vector)) and vector[2] > 0):
            problems.append(f"LED {number} is placed at {np.round(vector, 3).tolist()}, not above the reference plane")
        if not (np.isfinite(intensity) and intensity > 0):
            problems.append(f"LED {number}'s intensity is {intensity}")
    if not problems:
        # LEDs placed at one point (or on one line through the finger) light it from one
        # direction: every capture would fail in the solve.
        try:
            check_not_degenerate(lights)
        except BadInput as exc:
            problems.append(f"as placed, the LEDs' {exc.detail.removeprefix('the ')}")
    return problems


# Past these an LED is not where a fingerprint rig's ring can be, or no longer a light.
MAX_LED_DISTANCE_MM = 1000.0
RELATIVE_INTENSITY_RANGE = (1e-3, 1e3)


def _record_problems(record: CalibrationRecord) -> list[str]:
    """What in the record would break every capture before its lights are even applied:
    LEDs out of reach or without light, a lens matrix that is no camera's."""
    problems = []
    for number, led in sorted(record.leds.items()):
        with np.errstate(over="ignore"):
            distance_mm = None if led.position_mm is None else float(np.linalg.norm(led.position_mm))
        if distance_mm is not None and not distance_mm <= MAX_LED_DISTANCE_MM:
            problems.append(f"LED {number} is placed {distance_mm:.3g} mm from the camera, "
                            f"more than {MAX_LED_DISTANCE_MM:g} mm")
        low, high = RELATIVE_INTENSITY_RANGE
        if led.relative_intensity is not None and not low <= led.relative_intensity <= high:
            problems.append(f"LED {number}'s relative intensity {led.relative_intensity:.3g} is outside {low:g}-{high:g}")
    if record.camera_matrix is not None:
        matrix = np.asarray(record.camera_matrix, dtype=float)
        focal = matrix[0, 0], matrix[1, 1]
        if not (min(focal) > 0 and matrix[1, 0] == matrix[2, 0] == matrix[2, 1] == 0 and matrix[2, 2] == 1):
            problems.append("the lens' camera matrix is not a camera's ([[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                            "with fx and fy above 0)")
    return problems


def check_calibration(record: CalibrationRecord, config: AppConfig) -> None:
    """Refuse to install a calibration that would make captures fail, or that was not made
    for this ring or says nothing true of when (``InvalidCalibration``). The last two are
    checked only here: an installed calibration with them still serves every capture."""
    problems = calibration_problems(record, config)
    if problems:
        raise InvalidCalibration("this calibration would make every capture fail: " + "; ".join(problems))
    led_count = config.rig.leds.count
    foreign = [number for number in sorted(record.leds) if not 1 <= number <= led_count]
    if foreign:
        problems.append(f"LED {', '.join(map(str, foreign))} {'is' if len(foreign) == 1 else 'are'} not on "
                        f"this ring of {led_count}")
    try:
        dt.datetime.fromisoformat(record.created_utc.replace("Z", "+00:00"))
    except (AttributeError, ValueError):
        problems.append(f"created_utc {record.created_utc!r:.40} is not an ISO 8601 instant")
    if problems:
        raise InvalidCalibration("this calibration is not one of this rig: " + "; ".join(problems))


def installed_calibration(config: AppConfig) -> CalibrationRecord | None:
    """The calibration record in the state directory (``calibration/``), if one is installed.

    Raises
    ------
    CalibrationUnusable
        When it cannot be read or would make the capture fail; the message says how to
        remove it.
    """
    folder = Path(config.store.path) / CALIBRATION_FOLDER
    try:
        record = read_record_if_present(folder)
        problems = [] if record is None else calibration_problems(record, config)
    except BadInput as exc:
        problems = [exc.detail]
    if problems:
        raise CalibrationUnusable(f"the calibration installed in {folder} is unusable: {'; '.join(problems)}; "
                                  "remove it (appliance calibrate reset, DELETE /v1/calibration) or install another")
    return record


def capture_data(
    captured: CapturedFrames, config: AppConfig, calibration: CalibrationRecord | None = None
) -> CaptureData:
    """The capture as the pipeline sees it: the design's LED geometry and pitch, or the
    calibrated ones where a calibration is given."""
    truth = captured.ground_truth
    lights, pitch = calibrated_rig(config, captured.leds, calibration)
    return CaptureData(
        frames=captured.frames,
        lights=lights,
        bit_depth=captured.bit_depth,
        led_numbers=captured.leds,
        ambient=captured.ambient,
        ambient_after=captured.ambient_after,
        pixel_pitch_mm=pitch,
        calibration=calibration,
        truth={k: truth[k] for k in ("normals", "depth", "mask")} if truth else None,
        metadata={
            "timings_s": captured.timings_s,
            "frame_timestamps": captured.frame_timestamps(),
            "acceptance": captured.acceptance,
        },
    )


def calibrated_rig(config: AppConfig, led_numbers: list[int],
                   calibration: CalibrationRecord | None) -> tuple[LightSet, float | None]:
    """The lights of the given LEDs and the pixel pitch (mm) the pipeline takes: the
    design's, or the calibrated ones where a calibration is given."""
    lights = rig_lights(config, led_numbers)
    if calibration is None:
        return lights, config.rig.pixel_pitch_mm
    return (apply_calibration(lights, led_numbers, calibration),
            calibrated_pitch_mm(config.rig.pixel_pitch_mm, calibration))


def reconstruction_settings(pipeline: PipelineConfig) -> ReconstructionSettings:
    return ReconstructionSettings(
        shadow_fraction=pipeline.shadow_fraction,
        saturation_fraction=pipeline.saturation_fraction,
        specular_rejection=pipeline.specular_rejection,
        specular_cone_deg=pipeline.specular_cone_deg,
        specular_lobe=pipeline.specular_lobe,
        near_light_iterations=pipeline.near_light_iterations,
        nominal_height_mm=pipeline.nominal_height_mm,
        depth_anchor=pipeline.depth_anchor,
        integration=pipeline.integration,
        threads=pipeline.threads,
        register_frames=pipeline.register_frames,
    )


def calibrated_inputs(data: CaptureData) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Frames, ambient and gain maps of a capture as the pipeline takes them.

    With a calibration the frames are undistorted, and so are the gain maps, since both
    live on the sensor's grid; the pipeline divides by the gains after judging saturation
    on the raw values. Without one, the frames as stored and no gains.
    """
    return calibrated_frames(data.frames, data.ambient, data.led_numbers, data.calibration)


def calibrated_frames(frames: np.ndarray, ambient: np.ndarray | None, led_numbers: list[int],
                      calibration: CalibrationRecord | None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``calibrated_inputs`` of frames ``(K, H, W)`` of the given LEDs and their ambient ``(H, W)``."""
    if calibration is None:
        return frames, ambient, None
    gains = calibrated_gains(calibration, led_numbers, frames.shape[1:])
    frames = undistort_frames(frames, calibration)
    ambient = None if ambient is None else undistort_frames(ambient[None], calibration)[0]
    return frames, ambient, gains
